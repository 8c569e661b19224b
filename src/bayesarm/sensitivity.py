"""Sensitivity of the FSBM update to the prior (paper sec. 7, Tables V and VI).

Table V varies the prior correlation ``rho`` within the length block and within the angle block;
Table VI varies the prior central length sd ``sigma_mm`` (2, 4, 6 mm). The MLE does not depend
on the prior and is fitted once.
"""

from __future__ import annotations

from collections.abc import Sequence

from bayesarm.data import SPLITS, Dataset
from bayesarm.datasets import paper_dataset
from bayesarm.errors import DataError
from bayesarm.pipeline import calibrate

__all__ = ["check_dataset", "sensitivity"]


def check_dataset(dataset: Dataset) -> None:
    """Raise DataError unless the dataset has lengths (the study varies the length prior)."""
    if not dataset.has_lengths:
        raise DataError(
            f"{dataset.source}: the sensitivity study (Tables V-VI) varies the prior of the "
            "length model; this dataset has points only"
        )


def sensitivity(
    dataset: Dataset | None = None,
    *,
    normalisation: str = "gaussian",
    rhos: Sequence[float] = (0.0, 0.2, 0.5),
    sigmas_mm: Sequence[float] = (2.0, 4.0, 6.0),
    k: float = 2.0,
) -> list[dict]:
    """Rerun the update over ``rhos`` (at the dataset's sigma) and ``sigmas_mm`` (at its rho).

    Returns
    -------
    list of dict
        One row per setting: ``{"vary": "rho"|"sigma_mm", "value": v, "prior"|"fsbm": {split:
        {"rms_mm", "s1", "s2", "s3", "coverage"}}}``, sds in mm as in the paper's tables.
    """
    dataset = paper_dataset() if dataset is None else dataset
    check_dataset(dataset)
    settings = [("rho", r) for r in rhos] + [("sigma_mm", s) for s in sigmas_mm]
    rows, mle = [], None
    for vary, value in settings:
        cal = calibrate(dataset, normalisation=normalisation, k=k, mle=mle, **{vary: value})
        mle = cal.mle
        row = {"vary": vary, "value": float(value)}
        for belief in ("prior", "fsbm"):
            row[belief] = {}
            for split in SPLITS:
                pred = cal.predictions[belief][split]
                s = pred.summary_mm()
                row[belief][split] = {
                    "rms_mm": pred.rms_error() * 1e3,
                    "s1": s["s1"],
                    "s2": s["s2"],
                    "s3": s["s3"],
                    "coverage": pred.coverage(),
                }
        rows.append(row)
    return rows
