"""The pipelines end to end: the paper's (regression, MLE, prior, FSBM, bounds on both splits),
and the comparison of FSBM with NUTS on the same likelihood.

``calibrate(dataset)`` is what ``bayesarm calibrate`` runs and what reports are made from. A
dataset with points (alone or with lengths) goes through the same steps on a
:class:`bayesarm.points.PointModel` (base transform estimated jointly); it has no regression
step (the unweighted least squares of the paper would mix lengths and points).
"""

from __future__ import annotations

import dataclasses
import functools
import math

from bayesarm.bounds import LengthPrediction, predict
from bayesarm.data import SPLITS, Dataset
from bayesarm.datasets import paper_dataset
from bayesarm.errors import DataError
from bayesarm.fsbm import fit_fsbm
from bayesarm.likelihood import LengthModel
from bayesarm.mle import fit_mle
from bayesarm.points import (
    PointModel,
    PointPrediction,
    fit_points,
    make_point_prior,
    nominal_points_fit,
    point_names,
    predict_points,
)
from bayesarm.posterior import Posterior
from bayesarm.priors import Prior, make_prior
from bayesarm.regression import fit_regression

__all__ = ["Calibration", "Comparison", "calibrate", "compare", "prior_for"]


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """Everything one calibration run produced; beliefs are :class:`Posterior` objects.

    ``nominal`` is the nominal arm as a point estimate (zero deviations, prior lambda; with
    points, the base placed by a Kabsch fit). ``regression`` is None for a dataset with points.
    ``warnings`` are sentences about results that stand but need care (e.g. a free set the data
    cannot identify).
    """

    dataset: Dataset
    model: LengthModel | PointModel
    prior: Prior
    nominal: Posterior
    regression: Posterior | None
    mle: Posterior
    fsbm: Posterior
    k: float
    warnings: tuple[str, ...] = ()

    @property
    def beliefs(self) -> dict[str, Posterior]:
        beliefs = {
            "nominal": self.nominal,
            "regression": self.regression,
            "prior": self.prior.to_posterior(),
            "mle": self.mle,
            "fsbm": self.fsbm,
        }
        return {name: b for name, b in beliefs.items() if b is not None}

    def predict_lengths(self, belief: Posterior) -> dict[str, LengthPrediction]:
        """``{split: LengthPrediction}`` of the dataset's lengths under ``belief`` (over the
        model's parameters, or only the length block); empty without lengths."""
        if not self.dataset.has_lengths:
            return {}
        arm = self.dataset.arm
        block = belief.marginal((*arm.free, "lambda"))
        return {s: predict(arm, block, self.dataset.lengths(s), k=self.k) for s in SPLITS}

    def predict_points(self, belief: Posterior) -> dict[str, PointPrediction]:
        """``{split: PointPrediction}`` of the dataset's points under ``belief``; empty without
        points."""
        if not self.dataset.has_points:
            return {}
        arm = self.dataset.arm
        block = belief.marginal(point_names(arm))
        return {s: predict_points(arm, block, self.dataset.point_data(s), k=self.k) for s in SPLITS}

    @functools.cached_property
    def predictions(self) -> dict[str, dict[str, LengthPrediction]]:
        """``{belief: {split: LengthPrediction}}`` for every belief and both splits (empty for a
        points-only dataset)."""
        if not self.dataset.has_lengths:
            return {}
        return {name: self.predict_lengths(b) for name, b in self.beliefs.items()}

    @functools.cached_property
    def point_predictions(self) -> dict[str, dict[str, PointPrediction]]:
        """``{belief: {split: PointPrediction}}`` for every belief that places the base (not the
        prior: its base is unknown) and both splits; empty without points."""
        if not self.dataset.has_points:
            return {}
        return {name: self.predict_points(b) for name, b in self.beliefs.items() if name != "prior"}


def prior_for(dataset: Dataset, **overrides) -> Prior:
    """The prior declared with the dataset, with keyword overrides (None = keep); with points,
    :func:`bayesarm.points.make_point_prior` (the base and the point noise level too)."""
    settings = dict(dataset.prior_settings)
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if not dataset.has_lengths and "sigma_mm" in overrides:
        raise DataError(
            f"{dataset.source}: the prior sigma of a length was given, but the dataset has no "
            "lengths (set sigma_points_mm in [prior] for the point noise)"
        )
    settings.update(overrides)
    if dataset.has_points:
        return make_point_prior(dataset.arm, with_lengths=dataset.has_lengths, **settings)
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
    if prior is None:
        prior = prior_for(dataset, **prior_overrides)
    if dataset.has_points:
        return _calibrate_points(dataset, normalisation, k, prior, mle)
    model = LengthModel(dataset.arm, dataset.lengths("calibration"), normalisation)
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
    notes = _few_residuals("lengths", model.data.num_lengths, dataset.arm.num_free)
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


def _few_residuals(what: str, n: int, p: int) -> list[str]:
    """A warning when ``n`` residuals fit ``p`` parameters that move them with ``p / n`` large
    enough that the MLE's noise level, which FSBM expands at, is low by more than ~5 %
    (``E sigma_mle^2 = (n - p) / n sigma^2``): every FSBM sd is then too narrow by at least as
    much (see benchmarks/bench_points.py)."""
    factor = math.sqrt(max(n - p, 0) / n)
    if factor >= 0.95:
        return []
    return [
        f"{n} {what} for {p} parameters that move them: the MLE noise level FSBM expands at is "
        f"expected low by ~{100 * (1 - factor):.0f} % (sqrt((n - p) / n)), and FSBM's sds with "
        "it (benchmarks/bench_points.py measures how far); check with `bayesarm compare` "
        "(NUTS) or measure more"
    ]


def _calibrate_points(
    dataset: Dataset, normalisation: str, k: float, prior: Prior, mle: Posterior | None
) -> Calibration:
    """MLE and FSBM of a dataset with points (and perhaps lengths), see :func:`fit_points`."""
    lengths = dataset.lengths("calibration") if dataset.has_lengths else None
    model = PointModel(dataset.arm, dataset.point_data("calibration"), lengths, normalisation)
    mle, fsbm = fit_points(model, prior, mle=mle)
    nominal = nominal_points_fit(model, prior)
    p = dataset.arm.num_free
    notes = _few_residuals("point coordinates", 3 * model.points.num_points, p + 6)
    if lengths is not None:
        notes += _few_residuals("lengths", lengths.num_lengths, p)
    if mle.cov is None:
        notes.append(
            f"the information matrix at the MLE is {mle.diagnostics['information']}: FSBM's "
            "mean along the unidentified directions rests on the prior; `bayesarm identify` "
            "shows which parameters to fix"
        )
    return Calibration(dataset, model, prior, nominal, None, mle, fsbm, float(k), tuple(notes))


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
        """``{"fsbm"|"nuts": {split: LengthPrediction}}``; NUTS's from its posterior predictive
        (empty for a points-only dataset)."""
        cal = self.calibration
        if not cal.dataset.has_lengths:
            return {}
        return {"fsbm": cal.predictions["fsbm"], "nuts": cal.predict_lengths(self.nuts)}

    @functools.cached_property
    def point_predictions(self) -> dict[str, dict[str, PointPrediction]]:
        """As :attr:`predictions`, for the points (empty without points)."""
        cal = self.calibration
        if not cal.dataset.has_points:
            return {}
        return {"fsbm": cal.point_predictions["fsbm"], "nuts": cal.predict_points(self.nuts)}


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
