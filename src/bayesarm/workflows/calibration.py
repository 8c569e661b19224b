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

from bayesarm.analysis.prediction import Prediction, predict
from bayesarm.errors import DataError, NumericalError, expect, one_of, positive, typed_fields
from bayesarm.inference.between_sessions import estimate_between_session_sds, measured_sessions
from bayesarm.inference.expansion import choose_expansion
from bayesarm.inference.fsbm import EXPANSIONS, check_prior, fit_fsbm
from bayesarm.inference.mle import fit_mle
from bayesarm.inference.regression import fit_regression
from bayesarm.measurements.dataset import SPLITS, Dataset
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior, prior_for
from bayesarm.model.registry import model_for
from bayesarm.workflows.calibration_warnings import between_note, calibration_warnings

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
        expect(belief, Posterior, "Calibration.predict: belief", "e.g. Calibration.fsbm")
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
        expect(belief, Posterior, "Calibration.predict_given: belief", "e.g. Calibration.fsbm")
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

        expect(belief, Posterior, "Calibration.outliers: belief", "e.g. Calibration.fsbm")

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
    return prior, fsbm, [between_note(between)]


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
    notes = calibration_warnings(dataset, model, data, prior, regression, mle, fsbm, notes)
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
