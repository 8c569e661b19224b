"""The pipelines end to end: the paper's (regression, MLE, prior, FSBM, bounds on both splits),
and the comparison of FSBM with NUTS on the same likelihood.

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

__all__ = ["Calibration", "Comparison", "calibrate", "compare", "prior_for"]


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """Everything one calibration run produced; beliefs are :class:`Posterior` objects.

    ``nominal`` is the nominal arm as a point estimate (zero deviations, prior lambda).
    ``warnings`` are sentences about results that stand but need care (e.g. a free set the data
    cannot identify).
    """

    dataset: Dataset
    model: LengthModel
    prior: Prior
    nominal: Posterior
    regression: Posterior
    mle: Posterior
    fsbm: Posterior
    k: float
    warnings: tuple[str, ...] = ()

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
    notes = []
    rank, p = regression.diagnostics["jacobian_rank"], dataset.arm.num_free
    if rank < p:
        notes.append(
            f"the calibration lengths identify only {rank} of the {p} free parameters (rank of "
            "the residual Jacobian): regression and MLE are not unique, and FSBM's mean along "
            "the unidentified directions rests on the prior and the expansion point; "
            "`bayesarm identify` shows which parameters to fix"
        )
    return Calibration(
        dataset, model, prior, nominal, regression, mle, fsbm, float(k), tuple(notes)
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Comparison:
    """FSBM (and the prior) against NUTS on the same likelihood, with a NUTS-vs-NUTS noise floor.

    ``metrics`` compares FSBM with ``nuts``; ``floor`` compares ``nuts_repeat`` (another seed)
    with ``nuts`` in the same way, so every metric has its Monte Carlo noise level beside it;
    ``prior_metrics`` compares the prior with ``nuts`` (how far the data moved the belief).
    """

    calibration: Calibration
    nuts: Posterior
    nuts_repeat: Posterior
    diagnostics: dict
    metrics: dict
    floor: dict
    prior_metrics: dict
    agreement: dict

    @functools.cached_property
    def predictions(self) -> dict[str, dict[str, LengthPrediction]]:
        """``{"fsbm"|"nuts": {split: LengthPrediction}}``; NUTS's from its posterior predictive."""
        ds, k = self.calibration.dataset, self.calibration.k
        return {
            "fsbm": self.calibration.predictions["fsbm"],
            "nuts": {s: predict(ds.arm, self.nuts, ds.lengths(s), k=k) for s in SPLITS},
        }


def compare(
    dataset: Dataset | None = None,
    *,
    normalisation: str = "gaussian",
    k: float = 2.0,
    seed: int = 0,
    num_chains: int = 4,
    num_warmup: int = 1000,
    num_samples: int = 1000,
    dense_mass: bool = True,
    num_khat_draws: int = 4000,
    **prior_overrides,
) -> Comparison:
    """Calibrate (FSBM), then sample the exact posterior twice with NUTS (seeds ``seed`` and
    ``seed + 1``) and compare. See :mod:`bayesarm.comparison` for the metrics."""
    import jax

    from bayesarm.comparison import agreement, gaussian_metrics, psis_khat
    from bayesarm.diagnostics import mcmc_diagnostics
    from bayesarm.nuts import fit_nuts, posterior_log_density_fn

    cal = calibrate(dataset, normalisation=normalisation, k=k, **prior_overrides)
    keys = jax.random.split(jax.random.PRNGKey(seed), 4)
    options = dict(
        num_chains=num_chains,
        num_warmup=num_warmup,
        num_samples=num_samples,
        dense_mass=dense_mass,
    )
    runs = [fit_nuts(key, cal.model, cal.prior, fsbm=cal.fsbm, **options) for key in keys[:2]]
    log_density = posterior_log_density_fn(cal.model, cal.prior)
    data = cal.model.data

    def density(x):
        return log_density(x, data)

    metrics = gaussian_metrics(cal.fsbm, runs[0])
    floor = gaussian_metrics(runs[1], runs[0])
    metrics["psis_khat"] = psis_khat(keys[2], density, cal.fsbm, num_draws=num_khat_draws)
    floor["psis_khat"] = psis_khat(keys[3], density, cal.fsbm, num_draws=num_khat_draws)
    prior_metrics = gaussian_metrics(cal.prior.to_posterior(), runs[0])
    return Comparison(
        calibration=cal,
        nuts=runs[0],
        nuts_repeat=runs[1],
        diagnostics=mcmc_diagnostics(runs[0]),
        metrics=metrics,
        floor=floor,
        prior_metrics=prior_metrics,
        agreement=agreement(metrics, floor),
    )
