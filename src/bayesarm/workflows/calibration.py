"""The paper's pipeline end to end, for any dataset and model: regression, MLE, prior, FSBM,
bounds on both splits (the comparison of FSBM with NUTS: :mod:`bayesarm.workflows.comparison`;
which belief to hand the user: :mod:`bayesarm.workflows.recommendation`).

``calibrate(dataset)`` is what ``bayesarm calibrate`` runs and what reports are made from. A
model with several kinds of measurement (lengths and points) has no regression step: their
residuals have different noise levels, which the MLE weighs (:mod:`bayesarm.inference.regression`).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from bayesarm.analysis.prediction import Prediction, predict
from bayesarm.errors import DataError, NumericalError, expect, one_of, positive, typed_fields
from bayesarm.inference.between_sessions import estimate_between_session_sds, measured_sessions
from bayesarm.inference.expansion import (
    FEW_RESIDUALS_FACTOR,
    choose_expansion,
    values_and_parameters,
)
from bayesarm.inference.fsbm import EXPANSIONS, check_prior, fit_fsbm
from bayesarm.inference.mle import fit_mle
from bayesarm.inference.regression import fit_regression
from bayesarm.measurements.dataset import SPLITS, Dataset
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior, prior_for, unused_settings
from bayesarm.model.registry import joint_model_notes, model_for

__all__ = ["Calibration", "calibrate", "nominal_belief"]


def nominal_belief(model: Model, data, prior: Prior) -> Posterior:
    """The nominal arm as well placed as it can be: zero deviations but a free tool point, each
    placement fitted to its data (Kabsch; with the tool point, a registration), noise levels at
    their prior means. A point estimate (``engine="nominal"``),
    what calibration improves on."""
    x = model.initial_point(data, near=prior.mean)
    noise = model.layout.kind_indices("noise")
    x[noise] = prior.mean[noise]
    return Posterior(names=model.names, mean=x, engine="nominal", layout=model.layout)


def _predicts(belief: str, model: Model, key: str) -> bool:
    """The prior predicts no kind that reads a placement: it does not know where the
    instrument stands (every other belief places it from the data)."""
    if belief != "prior":
        return True
    term = model.term(key)
    return not term.kind.placement_blocks(model.arm)


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """Everything one calibration run produced; beliefs are :class:`Posterior` objects.

    ``data`` are the calibration measurements (``{kind: data}``); ``nominal`` the nominal arm as
    a point estimate (:func:`nominal_belief`); ``regression`` None for a model with several
    kinds. ``warnings`` are sentences about results that stand but need care (e.g. a free set
    the data cannot identify). ``nuts`` (draws of the exact posterior) and ``recommendation``
    (which belief to use, and why) are set by
    :func:`bayesarm.workflows.recommendation.recommend`.
    """

    dataset: Dataset
    model: Model
    data: dict
    prior: Prior
    nominal: Posterior
    regression: Posterior | None
    mle: Posterior
    fsbm: Posterior
    k: float
    warnings: tuple[str, ...] = ()
    nuts: Posterior | None = None
    recommendation: dict | None = None

    def __post_init__(self):
        typed_fields(self)

    @property
    def beliefs(self) -> dict[str, Posterior]:
        beliefs = {
            "nominal": self.nominal,
            "regression": self.regression,
            "prior": self.prior.to_posterior(),
            "mle": self.mle,
            "fsbm": self.fsbm,
            "nuts": self.nuts,
        }
        return {name: b for name, b in beliefs.items() if b is not None}

    @property
    def recommended(self) -> Posterior:
        """The belief to use: NUTS's where :attr:`recommendation` names it, else FSBM's."""
        named = (self.recommendation or {}).get("recommended")
        return self.nuts if named == "nuts" else self.fsbm

    def predict(self, belief: Posterior, name: str | None = None) -> dict:
        """``{kind: {split: Prediction}}`` of the dataset's measurements under ``belief``
        (``name``: its role, e.g. "prior", which predicts no placed kind). Both splits are
        predicted at once (one compiled program), then split."""
        ds, out = self.dataset, {}
        for key in self.model.keys:
            if name is not None and not _predicts(name, self.model, key):
                continue
            every = predict(self.model, belief, {key: ds.measurements("all")[key]}, k=self.k)
            out[key] = {
                s: every[key].subset(ds.split_index(key, s), ds.measurements(s)[key])
                for s in SPLITS
            }
        return out

    @functools.cached_property
    def predictions(self) -> dict[str, dict[str, dict[str, Prediction]]]:
        """``{belief: {kind: {split: Prediction}}}`` for every belief (the prior: the kinds it
        can predict) and both splits."""
        return {name: self.predict(b, name) for name, b in self.beliefs.items()}

    def predict_given(self, belief: Posterior) -> dict[str, Prediction]:
        """``{kind: Prediction}`` of the verification measurements conditional on the
        calibration ones (:func:`~bayesarm.analysis.prediction.predict` with ``given``): for
        verification values measured in calibrated placements, whose errors they share (a
        seating, a configuration's scale error). Only the kinds whose errors are correlated
        and whose verification values share some with calibration values."""
        out = {}
        for term in self.model.terms:
            if term.noise_model.independent:
                continue
            new = self.dataset.measurements("verification")[term.key]
            if term.kind.num_measurements(new) == 0:
                continue
            pred = predict(
                self.model, belief, {term.key: new}, k=self.k, given={term.key: self.data[term.key]}
            )[term.key]
            if pred.given:
                out[term.key] = pred
        return out

    def exact_posterior(self, rng_key, **nuts_options) -> tuple[Posterior, dict]:
        """NUTS on this calibration's posterior (its likelihood and prior), whitened by and
        started at FSBM's Gaussian (:func:`~bayesarm.inference.nuts.fit_nuts`), and the run's
        diagnostics (:func:`~bayesarm.inference.diagnostics.mcmc_diagnostics`)."""
        from bayesarm.inference.diagnostics import mcmc_diagnostics
        from bayesarm.inference.nuts import fit_nuts

        run = fit_nuts(rng_key, self.model, self.data, self.prior, fsbm=self.fsbm, **nuts_options)
        return run, mcmc_diagnostics(run)

    def outliers(self, belief: Posterior) -> dict:
        """``{kind: {split: Outliers}}`` of the kinds whose noise model weighs measurements
        (:mod:`bayesarm.analysis.outliers`), at ``belief``'s mean; empty for the others."""
        from bayesarm.analysis.outliers import outliers

        every = outliers(self.model, belief.mean, self.dataset.measurements("all"))
        return {
            key: {s: found.subset(self.dataset.split_index(key, s)) for s in SPLITS}
            for key, found in every.items()
        }

    @functools.cached_property
    def conditional_predictions(self) -> dict[str, dict[str, Prediction]]:
        """``{"fsbm"|"nuts": {kind: Prediction}}``: :meth:`predict_given` of the FSBM
        posterior (and of NUTS's, where there is one)."""
        out = {"fsbm": self.predict_given(self.fsbm)}
        if self.nuts is not None:
            out["nuts"] = self.predict_given(self.nuts)
        return out


def _fsbm(model: Model, data, prior: Prior, mle: Posterior, expansion: str):
    """``(prior, fsbm, notes)``: FSBM at ``expansion``, with the between-session sds estimated
    from the calibration sessions where there are two or more (the prior then carries them)."""
    fsbm = fit_fsbm(model, data, prior, mle=mle, expansion=expansion)
    if measured_sessions(model, data).size < 2:
        return prior, fsbm, []
    prior, fsbm, between = estimate_between_session_sds(
        model, data, prior, mle, expansion=expansion
    )  # their spread measures a new day's
    fsbm = dataclasses.replace(
        fsbm, diagnostics={**fsbm.diagnostics, "between_session_sd": between}
    )
    return prior, fsbm, [_between_note(between)]


def _between_note(between: dict) -> str:
    parts = ", ".join(  # a setting's name says what and in which unit: session_offset_sd_mrad
        f"{key.removeprefix('session_').rsplit('_sd_', 1)[0].replace('_', ' ')} "
        f"{v['estimated']:.3g} {key.rsplit('_', 1)[1]} (stated {v['stated']:.3g})"
        for key, v in between.items()
        if isinstance(v, dict)
    )
    return (
        f"between-session sds estimated from the {between['sessions']} calibration sessions "
        f"(empirical Bayes, the stated sds counting as one session): {parts}; with few "
        "sessions these are rough: a new session's bounds rest on them"
    )


def _few_residuals(model: Model, data) -> list[str]:
    """A warning per kind whose ``n`` values fit ``p`` parameters that move them with ``p / n``
    large enough that the MLE's noise level, which FSBM expands at, is low by more than ~5 %
    (``E sigma_mle^2 = (n - p) / n sigma^2``): every FSBM sd is then too narrow by at least as
    much (measured by `bayesarm validate`: benchmarks/bench_validation.py)."""
    notes = []
    for term in model.terms:
        n, p = values_and_parameters(model, data)[term.key]
        factor = math.sqrt(max(n - p, 0) / n)
        if factor < FEW_RESIDUALS_FACTOR:
            notes.append(
                f"{n} {term.kind.quantity} values ({term.key}) for {p} parameters that move them: "
                f"the MLE noise level FSBM expands at is expected low by "
                f"~{100 * (1 - factor):.0f} % (sqrt((n - p) / n)), and FSBM's sds with it "
                "(`bayesarm validate` on the design measures how far); use --expansion marginal "
                "(noise levels that account for the fitted parameters), check with `bayesarm "
                "compare` (NUTS), or measure more"
            )
    return notes


#: Beyond these many prior sds from the prior mean a result is flagged: a deviation's FSBM mean
#: (the paper's own gamma2 lies 9.7 prior sds out: eq. (31)'s 3.14 mrad is tight), a noise
#: level's MLE (the paper's lambda: 5.0 sds below the prior's 4 mm; mm declared as m: ~35).
FAR_DEVIATION_SD, FAR_NOISE_SD = 20.0, 8.0


def _far_from_prior(model: Model, prior: Prior, mle: Posterior, fsbm: Posterior) -> list[str]:
    """Warnings for results that land implausibly far from the prior: wrong units, a wrong free
    set or a prior that does not describe the arm."""
    notes = []
    sd = np.sqrt(np.diag(prior.cov))
    kin = model.layout.kind_indices("kinematic")
    z = (np.asarray(fsbm.mean)[kin] - prior.mean[kin]) / sd[kin]
    far = [(model.names[i], v) for i, v in zip(kin, z, strict=True) if abs(v) > FAR_DEVIATION_SD]
    if far:
        listed = ", ".join(f"{n} {v:+.0f}" for n, v in far)
        notes.append(
            f"FSBM puts {listed} prior sds from their prior means (beyond "
            f"{FAR_DEVIATION_SD:g}): check the units of the arm table and the readings, the "
            "prior sds, and whether the free set can be identified (`bayesarm identify`)"
        )
    # with random effects the MLE holds them at zero and its noise levels take their share:
    # FSBM's (at the effects' mode) are the estimates to judge
    est, label = (fsbm, "FSBM") if model.held_by_fits.any() else (mle, "MLE")
    for term in model.terms:
        for i in np.arange(model.num_params)[model.layout.slice(term.noise)]:
            if model.names[i] in mle.diagnostics.get("at_lower_bound", []):
                continue  # not an estimate but an upper limit: calibrate says so
            zi = (float(est.mean[i]) - prior.mean[i]) / sd[i]
            if abs(zi) > FAR_NOISE_SD:
                notes.append(
                    f"the {label} noise level {model.names[i]} is "
                    f"{math.exp(est.mean[i]) * 1e3:.4g} "
                    f"mm, {zi:+.0f} prior sds from the prior's {math.exp(prior.mean[i]) * 1e3:.4g}"
                    f" mm ({term.key}): check the units of the measurements (mm declared as m?), "
                    "outliers, and the [prior] noise settings"
                )
    return notes


def calibrate(
    dataset: Dataset | None = None,
    *,
    normalisation: str = "gaussian",
    k: float = 2.0,
    prior: Prior | None = None,
    mle: Posterior | None = None,
    expansion: str = "auto",
    **prior_overrides,
) -> Calibration:
    """Regression (one kind of measurement), MLE and the FSBM update on the calibration split.

    Parameters
    ----------
    dataset : Dataset, optional
        The bundled paper data by default.
    normalisation : {"gaussian", "paper"}
        Likelihood normalisation (see :mod:`bayesarm.model.likelihood`).
    k : float
        Half-width of the bounds in sds.
    prior : Prior, optional
        Overrides the dataset's prior; otherwise :func:`bayesarm.model.priors.prior_for` with
        ``prior_overrides`` (``rho``, ``sigma_mm``, ``length_sd_mm``, ...).
    mle : Posterior, optional
        A previous MLE of the same model, to skip refitting (the MLE does not depend on the
        prior).
    expansion : {"auto", "mle", "marginal"}
        Where FSBM expands the log-likelihood: the MLE (the paper's) or where the noise levels
        account for the fitted parameters (:func:`bayesarm.fit_fsbm`); ``"auto"`` (the default):
        the marginal one for correlated errors or few values per parameter, else the MLE
        (:func:`bayesarm.inference.expansion.choose_expansion`), the MLE's with a warning where
        the marginal one's maximum is not found. ``fsbm.diagnostics["expansion"]`` says which
        and why.

    Raises
    ------
    DataError, NumericalError
        On bad input or a failed fit; nothing is returned half-done.
    """
    if dataset is None:
        from bayesarm.datasets import paper_dataset

        dataset = paper_dataset()
    expect(dataset, Dataset, "calibrate: dataset", "bayesarm.load_dataset(path)")
    positive(k, "k (the bounds' number of sds)")
    one_of(expansion, (*EXPANSIONS, "auto"), "calibrate: expansion")
    if prior is not None:
        expect(prior, Prior, "calibrate: prior", "bayesarm.make_prior(model, ...)")
    if mle is not None:
        expect(mle, Posterior, "calibrate: mle", "a previous bayesarm.fit_mle result")
    model = model_for(dataset, normalisation)
    data = model.check_data(dataset.measurements("calibration"), f"{dataset.source}: calibration")
    prior = prior_for(dataset, model, **prior_overrides) if prior is None else prior
    check_prior(model, prior)
    regression = None
    if model.closed_form_profile:
        regression = fit_regression(model, data, init=mle)
    if mle is None:
        mle = fit_mle(model, data, init=regression)
    elif mle.names != model.names:
        raise DataError(f"the MLE given is over {mle.names}, the model's are {model.names}")
    used, why = choose_expansion(model, data) if expansion == "auto" else (expansion, "asked for")
    try:
        prior, fsbm, notes = _fsbm(model, data, prior, mle, used)
    except NumericalError as err:
        if expansion != "auto" or used == "mle":
            raise
        fallback = (
            f"the marginal expansion ({why}) failed: {err}; FSBM is expanded at the MLE "
            "instead, whose noise levels are biased low there: check with `bayesarm compare` "
            "(NUTS) or --exact always"
        )
        used, why = "mle", "the marginal expansion failed"
        prior, fsbm, notes = _fsbm(model, data, prior, mle, used)
        notes.insert(0, fallback)
    choice = {"asked": expansion, "used": used, "why": why}
    fsbm = dataclasses.replace(fsbm, diagnostics={**fsbm.diagnostics, "expansion": choice})
    notes = (
        dataset.plausibility()
        + joint_model_notes(dataset)
        + _far_from_prior(model, prior, mle, fsbm)
        + notes
    )
    notes += _few_residuals(model, data) if used == "mle" else []
    bounded = mle.diagnostics.get("at_lower_bound", [])
    moved = fsbm.diagnostics.get("expanded_at_conditional_mode", [])
    if bounded:
        at = {n: model.names.index(n) for n in bounded}
        levels = ", ".join(  # an sd (log m) in mm, a fraction of a length (log) in mm/m
            f"{n} = {fsbm.mean[i]:.3g} ({math.exp(fsbm.mean[i]) * 1e3:.3g} "
            f"{'mm' if model.layout.units[i] == 'log m' else 'mm/m'})"
            for n, i in at.items()
        )
        notes.append(
            f"the likelihood is largest, and flat, with {', '.join(bounded)} at its lower bound "
            "(at or below its floor: the data cannot tell it from zero); FSBM expands it at its "
            f"posterior mode given the other parameters ({levels}), where the likelihood starts "
            "to fall, not at the bound (that would return its prior)"
        )
    for i in model.layout.kind_indices("noise"):
        if model.names[i] in moved:
            continue
        if fsbm.sd[i] > 0.95 * prior.sd[i]:
            notes.append(
                f"the likelihood is flat in {model.names[i]} at FSBM's expansion point (a noise "
                f"level at its floor or unidentified there): FSBM's {model.names[i]} is about its "
                "prior, not the posterior's; `bayesarm compare` (NUTS) or fit_laplace_map (the "
                "posterior mode) give the posterior's"
            )
    unused = unused_settings(model, dataset.prior_settings)
    if unused:
        notes.append(
            f"{dataset.source}: [prior] {', '.join(unused)} belong to another error model and "
            f"are not used under {'/'.join(sorted(set(model.error_models.values())))} errors "
            "(its own settings, or their defaults, are)"
        )
    moving = len(model.layout.kind_indices("kinematic", "placement"))
    if regression is not None and regression.diagnostics["jacobian_rank"] < moving:
        rank = regression.diagnostics["jacobian_rank"]
        notes.append(
            f"the calibration {model.keys[0]} identify only {rank} of the {moving} free "
            "parameters (rank of the residual Jacobian): regression and MLE are not unique, and "
            "FSBM's mean along the unidentified directions rests on the prior and the expansion "
            "point; `bayesarm identify` shows which parameters to fix"
        )
    elif regression is None and mle.cov is None and not bounded:
        notes.append(
            f"the information matrix at the MLE is {mle.diagnostics['information']}: FSBM's "
            "mean along the unidentified directions rests on the prior; `bayesarm identify` "
            "shows which parameters to fix"
        )
    return Calibration(
        dataset=dataset,
        model=model,
        data=data,
        prior=prior,
        nominal=nominal_belief(model, data, prior),
        regression=regression,
        mle=mle,
        fsbm=fsbm,
        k=float(k),
        warnings=tuple(notes),
    )
