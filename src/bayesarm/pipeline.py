"""The paper's pipeline end to end: regression, MLE, prior, FSBM, bounds on both splits.

``calibrate(dataset)`` is what ``bayesarm calibrate`` runs and what reports are made from.
"""

from __future__ import annotations

import dataclasses
import functools

from bayesarm.bounds import LengthPrediction, predict
from bayesarm.data import SPLITS, Dataset
from bayesarm.datasets import paper_dataset
from bayesarm.errors import DataError
from bayesarm.fsbm import fit_fsbm
from bayesarm.likelihood import LengthModel
from bayesarm.mle import fit_mle
from bayesarm.posterior import Posterior
from bayesarm.priors import Prior, make_prior
from bayesarm.regression import fit_regression

__all__ = ["Calibration", "calibrate", "prior_for"]


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """Everything one calibration run produced; beliefs are :class:`Posterior` objects.

    ``nominal`` is the nominal arm as a point estimate (zero deviations, prior lambda).
    """

    dataset: Dataset
    model: LengthModel
    prior: Prior
    nominal: Posterior
    regression: Posterior
    mle: Posterior
    fsbm: Posterior
    k: float

    @property
    def beliefs(self) -> dict[str, Posterior]:
        return {
            "nominal": self.nominal,
            "regression": self.regression,
            "prior": self.prior.to_posterior(),
            "mle": self.mle,
            "fsbm": self.fsbm,
        }

    @functools.cached_property
    def predictions(self) -> dict[str, dict[str, LengthPrediction]]:
        """``{belief: {split: LengthPrediction}}`` for every belief and both splits."""
        arm = self.dataset.arm
        data = {split: self.dataset.lengths(split) for split in SPLITS}
        return {
            name: {split: predict(arm, belief, data[split], k=self.k) for split in SPLITS}
            for name, belief in self.beliefs.items()
        }


def prior_for(dataset: Dataset, **overrides) -> Prior:
    """The prior declared with the dataset, with keyword overrides (None = keep)."""
    settings = dict(dataset.prior_settings)
    settings.update({k: v for k, v in overrides.items() if v is not None})
    return make_prior(dataset.arm, **settings)


def calibrate(
    dataset: Dataset | None = None,
    *,
    normalisation: str = "gaussian",
    k: float = 2.0,
    prior: Prior | None = None,
    mle: Posterior | None = None,
    **prior_overrides,
) -> Calibration:
    """Run regression, MLE and the FSBM update on the calibration lengths of ``dataset``.

    Parameters
    ----------
    dataset : Dataset, optional
        The bundled paper data by default.
    normalisation : {"gaussian", "paper"}
        Likelihood normalisation (see :mod:`bayesarm.likelihood`).
    k : float
        Half-width of the bounds in sds.
    prior : Prior, optional
        Overrides the dataset's prior; otherwise :func:`prior_for` with ``prior_overrides``
        (``rho``, ``sigma_mm``, ``length_sd_mm``, ...).
    mle : Posterior, optional
        A previous MLE for the same model, to skip refitting (the MLE does not depend on the prior).

    Raises
    ------
    DataError, NumericalError
        On bad input or a failed fit; nothing is returned half-done.
    """
    dataset = paper_dataset() if dataset is None else dataset
    model = LengthModel(dataset.arm, dataset.lengths("calibration"), normalisation)
    if prior is None:
        prior = prior_for(dataset, **prior_overrides)
    if prior.names != model.names:
        raise DataError(
            f"the prior is over {prior.names}, the model's parameters are {model.names}"
        )
    if mle is None:
        regression = fit_regression(model, scale=prior.sd[:-1])
        mle = fit_mle(model, init=regression)
    else:
        regression = fit_regression(model, init=mle.deviation, scale=prior.sd[:-1])
    fsbm = fit_fsbm(model, prior, mle=mle)
    nominal = Posterior(names=model.names, mean=prior.mean, engine="nominal")
    return Calibration(dataset, model, prior, nominal, regression, mle, fsbm, float(k))
