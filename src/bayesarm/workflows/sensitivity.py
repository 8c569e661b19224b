"""Sensitivity of the FSBM update to the prior (paper sec. 7, Tables V and VI), for any model.

Table V varies the prior correlation ``rho`` within the length block and within the angle block
of the deviations; Table VI varies the prior central sd of a length, ``sigma_mm`` (2, 4, 6 mm,
its half-range kept at 1.5 mm). Here every kind's noise level is varied the same way: its
central sd times each of ``sigma_factors`` (0.5, 1, 1.5: the paper's 2, 4, 6 mm), its half-range
kept; a factor that would put the central sd at or below the half-range is skipped and said so.
The MLE does not depend on the prior and is fitted once.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from bayesarm.errors import DataError, expect, is_number, positive
from bayesarm.measurements.dataset import SPLITS, Dataset
from bayesarm.model.registry import model_for
from bayesarm.workflows.calibration import calibrate

__all__ = ["sensitivity"]


def _settings(dataset: Dataset, sigma_factors) -> list[tuple[str, float]]:
    model = model_for(dataset)
    out = []
    for term in model.terms:
        sigma_key, half_key = list(term.prior_defaults)[:2]
        sigma = dataset.prior_settings.get(sigma_key, term.prior_defaults[sigma_key])
        half = dataset.prior_settings.get(half_key, term.prior_defaults[half_key])
        out += [(sigma_key, f * sigma, half) for f in sigma_factors]
    return out


def _numbers(values, what: str) -> list[float]:
    if isinstance(values, str | bytes) or not isinstance(values, Sequence | np.ndarray):
        raise DataError(f"sensitivity: {what} must be a sequence of numbers, got {values!r}")
    if not all(is_number(v) for v in values):
        raise DataError(f"sensitivity: {what} must be numbers, got {list(values)!r}")
    return [float(v) for v in values]


def sensitivity(
    dataset: Dataset | None = None,
    *,
    normalisation: str = "gaussian",
    rhos: Sequence[float] = (0.0, 0.2, 0.5),
    sigma_factors: Sequence[float] = (0.5, 1.0, 1.5),
    k: float = 2.0,
) -> list[dict]:
    """Rerun the update over ``rhos`` (at the dataset's noise priors) and over each kind's
    central noise sd times ``sigma_factors`` (at the dataset's rho).

    Returns
    -------
    list of dict
        One row per setting: ``{"vary": "rho"|"sigma_mm"|"sigma_points_mm"|..., "value": v,
        "prior"|"fsbm": {kind: {split: {"rms_mm", "s1", "s2", "s3", "coverage"}}}}``, sds in
        mm as in the paper's tables (the prior: the kinds it predicts); a skipped setting has
        ``"skipped"`` (why) instead.
    """
    if dataset is None:
        from bayesarm.datasets import paper_dataset

        dataset = paper_dataset()
    expect(dataset, Dataset, "sensitivity: dataset", "bayesarm.load_dataset(path)")
    rhos, sigma_factors = _numbers(rhos, "rhos"), _numbers(sigma_factors, "sigma_factors")
    for f in sigma_factors:
        positive(f, "sensitivity: each of sigma_factors")
    settings = [("rho", r, None) for r in rhos] + _settings(dataset, sigma_factors)
    rows, mle = [], None
    for vary, value, half in settings:
        if half is not None and not value > half:
            rows.append(
                {
                    "vary": vary,
                    "value": float(value),
                    "skipped": f"{vary} = {value:g} is not above its half-range {half:g} mm",
                }
            )
            continue
        cal = calibrate(dataset, normalisation=normalisation, k=k, mle=mle, **{vary: value})
        mle = cal.mle
        row = {"vary": vary, "value": float(value)}
        for belief in ("prior", "fsbm"):
            row[belief] = {}
            for kind, preds in cal.predictions[belief].items():
                row[belief][kind] = {}
                for split in SPLITS:
                    pred = preds[split]
                    s = pred.summary_mm()
                    row[belief][kind][split] = {
                        "rms_mm": pred.rms_error() * 1e3,
                        "s1": s["s1"],
                        "s2": s["s2"],
                        "s3": s["s3"],
                        "coverage": pred.coverage(),
                    }
        rows.append(row)
    return rows
