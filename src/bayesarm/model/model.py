"""The one model interface every engine takes: an arm and the kinds of measurement it is seen by.

A :class:`Model` is static (no data) and equal by value, so compiled functions are cached by it
and shared by every equal model. Its parameters are named blocks (:mod:`bayesarm.model.layout`):
the arm's free deviations (``deviation``), then for each kind its placement blocks (``base`` for
points) and its noise level (``lambda``, ``lambda_points``). Data are passed as ``{kind: data}``
(:meth:`bayesarm.measurements.dataset.Dataset.measurements`), as optimistix passes ``args``::

    model = model_for(dataset)                      # lengths, points, or both
    data = dataset.measurements("calibration")
    model.log_likelihood(x, data)                   # JAX: the one every engine derives from
    model.simulate(rng_key, x, data)                # new observed values at the same design
    model.initial_point(data)                       # where fits start (NumPy)

Engines (regression, MLE, FSBM, Laplace, NUTS), bounds and validation see only this interface.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping

import jax.numpy as jnp
import numpy as np

from bayesarm.arms.serial import SerialArm
from bayesarm.errors import DataError, as_float64, expect, require_x64
from bayesarm.model import derivatives
from bayesarm.model.compiled import CompiledModel, compiled
from bayesarm.model.layout import Block, Layout
from bayesarm.model.likelihood import NORMALISATIONS, split_key
from bayesarm.model.term import Term

__all__ = [
    "CompiledModel",
    "Model",
    "check_model",
]


@dataclasses.dataclass(frozen=True)
class Model:
    """An arm seen through one or more kinds of measurement, with a likelihood normalisation.

    Parameters
    ----------
    arm : SerialArm
    terms : tuple of Term
        The kinds, each with its noise model, e.g. ``(Term(Lengths()),)`` or ``(Term(Lengths()),
        Term(Points()))`` or ``(Term(Lengths(), Seating()),)``; each has its own noise levels.
    normalisation : {"gaussian", "paper"}
        See :mod:`bayesarm.model.likelihood`.
    """

    arm: SerialArm
    terms: tuple[Term, ...]
    normalisation: str = "gaussian"

    def __post_init__(self):
        require_x64()
        if not isinstance(self.arm, SerialArm):
            raise DataError(
                f"model: arm must be a bayesarm.Arm or UrdfArm, got {type(self.arm).__name__}"
            )
        if isinstance(self.terms, str) or not isinstance(self.terms, tuple | list):
            raise DataError(f"model: terms must be a list of Term, got {self.terms!r}")
        terms = tuple(self.terms)
        if not terms or not all(isinstance(t, Term) for t in terms):
            raise DataError("model: needs one or more measurement kinds (Term instances)")
        keys = [t.key for t in terms]
        if len(set(keys)) != len(keys):
            raise DataError(f"model: a kind of measurement is listed twice: {keys}")
        if self.normalisation not in NORMALISATIONS:
            raise DataError(
                f"unknown likelihood normalisation {self.normalisation!r}: expected one of "
                f"{', '.join(NORMALISATIONS)}"
            )
        for t in terms:
            if self.normalisation not in t.noise_model.normalisations:
                raise DataError(
                    f"the {t.error_model} error model of {t.key} has no {self.normalisation!r} "
                    f"normalisation (it has {', '.join(t.noise_model.normalisations)})"
                )
        object.__setattr__(self, "terms", terms)

    # --- the parameter vector ----------------------------------------------------------------

    @functools.cached_property
    def layout(self) -> Layout:
        blocks = [Block("deviation", self.arm.free, "kinematic", self.arm.units)]
        for term in self.terms:
            for b in term.kind.placement_blocks(self.arm):
                if b.name not in {x.name for x in blocks}:
                    blocks.append(b)
            blocks.append(term.noise_block())
        return Layout(tuple(blocks))

    @property
    def names(self) -> tuple[str, ...]:
        return self.layout.names

    @property
    def num_params(self) -> int:
        return self.layout.size

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(t.key for t in self.terms)

    @functools.cached_property
    def lower_bounds(self) -> np.ndarray:
        """(p,) the value of every parameter below which the likelihood no longer changes with
        it (a noise level under its floor: :meth:`NoiseModel.lower_bounds`), ``-inf`` for the
        others: where a fit stops and a boundary maximum is recognised."""
        bounds = np.full(self.num_params, -np.inf)
        for term in self.terms:
            bounds[self.layout.slice(term.noise)] = term.lower_bounds()
        return bounds

    @functools.cached_property
    def held_by_fits(self) -> np.ndarray:
        """(p,) bool: the random effects (blocks of kind ``random``: sessions,
        :mod:`bayesarm.model.sessions`), which fits from data alone (regression, MLE) hold at
        their prior mean, zero: the data cannot tell them from what they add to."""
        held = np.zeros(self.num_params, bool)
        held[self.layout.kind_indices("random")] = True
        return held

    def term(self, key: str) -> Term:
        for t in self.terms:
            if t.key == key:
                return t
        raise DataError(f"the model has no {key!r} measurements (it has {', '.join(self.keys)})")

    def split(self, x) -> dict:
        """``{block: values}`` of a parameter vector (NumPy or JAX)."""
        return self.layout.split(x)

    def reads(self, term: Term) -> tuple[str, ...]:
        """Names of the parameters a kind's predictions depend on (deviations, placements)."""
        return tuple(
            n for name, _ in term.kind.read_sizes(self.arm) for n in self.layout.block(name).names
        )

    @property
    def closed_form_profile(self) -> bool:
        """Whether the MLE of everything but the noise is one least-squares problem (eq. (B2)):
        one kind, whose noise model profiles its one level in closed form."""
        return len(self.terms) == 1 and self.terms[0].closed_form_profile

    @property
    def rounds(self) -> int:
        """Rounds of (least squares, noise profile) of the MLE: one where the profile is in
        closed form, else the most any noise model asks (:attr:`NoiseModel.rounds`)."""
        if self.closed_form_profile:
            return 1
        return max(t.noise_model.rounds for t in self.terms)

    @property
    def error_models(self) -> dict[str, str]:
        """``{kind: error model name}``."""
        return {t.key: t.error_model for t in self.terms}

    # --- data ------------------------------------------------------------------------------

    def check_data(self, data, where: str = "data") -> dict:
        """``{kind: data}`` for this model: the kinds it needs, checked against the arm. A single
        kind's data may be given bare (e.g. a LengthData for a lengths model)."""
        if not isinstance(data, Mapping):
            matches = [t for t in self.terms if isinstance(data, t.kind.data_type)]
            if len(self.terms) != 1 or not matches:
                raise DataError(
                    f"{where}: expected {{kind: data}} for kinds {', '.join(self.keys)}, got "
                    f"{type(data).__name__}"
                )
            data = {matches[0].key: data}
        missing = [k for k in self.keys if data.get(k) is None]
        if missing:
            raise DataError(f"{where}: no {', '.join(missing)} measurements given")
        extra = sorted(set(data) - set(self.keys))
        if extra:
            raise DataError(f"{where}: the model has no kind(s) {extra} (it has {self.keys})")
        for t in self.terms:
            try:
                t.kind.check(self.arm, data[t.key])
            except DataError as err:
                raise DataError(f"{where}: {err}") from None
        return {t.key: t.prepare(data[t.key]) for t in self.terms}

    def check_enough(self, data, where: str = "data") -> None:
        """Raise DataError unless ``data`` (checked) can determine the parameters without a
        prior: more measured values than fitted (non-noise) parameters, and every kind more
        values than the placement parameters only it reads (a noise level needs residuals).
        What a fit from data alone (regression, MLE, FSBM at the MLE) needs; NUTS and the prior
        do not."""
        counts = self.num_values(data)
        fitted = self.layout.of_kind("kinematic", "placement")
        p = sum(len(b.names) for b in fitted)
        n = sum(counts.values())
        what = ", ".join(f"{counts[t.key]} {t.kind.quantity} values" for t in self.terms)
        if n <= p:
            raise DataError(
                f"{where}: {what} for {p} fitted parameters; a fit needs more than {p} values "
                f"(and several per parameter for honest bounds): measure more, or free fewer "
                "parameters"
            )
        for t in self.terms:
            own = sum(
                len(b.names) for b in t.kind.placement_blocks(self.arm) if b.kind == "placement"
            )
            if own and counts[t.key] <= own:
                raise DataError(
                    f"{where}: {counts[t.key]} {t.kind.quantity} values cannot fix the {own} "
                    f"parameters of its placement and leave residuals for its noise level "
                    f"({t.noise}); more than {own} are needed"
                )

    def observed(self, data) -> dict:
        return {t.key: t.kind.observed(data[t.key]) for t in self.terms}

    def with_observed(self, data, observed: Mapping) -> dict:
        return {t.key: t.kind.with_observed(data[t.key], observed[t.key]) for t in self.terms}

    def num_values(self, data) -> dict[str, int]:
        return {t.key: t.kind.num_values(data[t.key]) for t in self.terms}

    # --- the likelihood and what derives from it (JAX, traceable) ----------------------------

    def log_likelihood(self, x, data):
        """The log-likelihood of every kind's data at ``x``: the sum of the kinds' terms."""
        assert x.shape == (self.num_params,), (x.shape, self.num_params)
        return self.noise_log_likelihood(self.residuals(x, data), x, data)

    def noise_log_likelihood(self, residuals: Mapping, x, data):
        """The log-likelihood as a function of every kind's ``residuals`` (per component) at
        ``x``'s noise levels: :meth:`log_likelihood` is this at :meth:`residuals`."""
        params = self.split(x)
        return sum(
            t.noise_model.log_likelihood(
                t.kind, residuals[t.key], params[t.noise], data[t.key], self.normalisation
            )
            for t in self.terms
        )

    def noise_grad_hessian(self, x, data):
        """The gradient and Hessian of :meth:`log_likelihood` in the noise levels only, the
        other parameters held (zero elsewhere): :func:`bayesarm.model.derivatives.
        noise_grad_hessian`."""
        return derivatives.noise_grad_hessian(self, x, data)

    def grad_hessian(self, x, data):
        """The exact gradient and Hessian of :meth:`log_likelihood` at ``x``
        (:func:`bayesarm.model.derivatives.grad_hessian`)."""
        return derivatives.grad_hessian(self, x, data)

    def pointwise_log_likelihood(self, x, data) -> dict:
        """``{kind: per-component log-likelihood of every value}``: what sums to
        :meth:`log_likelihood`."""
        params = self.split(x)
        return {
            t.key: t.pointwise_log_likelihood(self.arm, params, data[t.key], self.normalisation)
            for t in self.terms
        }

    def predict(self, x, data) -> dict:
        """``{kind: per-component predicted values}``."""
        params = self.split(x)
        return {t.key: t.predict(self.arm, params, data[t.key]) for t in self.terms}

    def residuals(self, x, data) -> dict:
        """``{kind: per-component observed minus predicted values}`` (m)."""
        params = self.split(x)
        return {t.key: t.residuals(self.arm, params, data[t.key]) for t in self.terms}

    def whitening(self, x, data, reweight: bool = False) -> dict:
        """``{kind: (mean, whitener)}`` of the errors at ``x``'s noise levels
        (:meth:`Term.whitening`): computed once where the noise levels stay fixed; with
        ``reweight``, each measurement weighed by its residual at ``x`` where the noise model
        does so (a least-squares start)."""
        params = self.split(x)
        out = {}
        for t in self.terms:
            at = t.residuals(self.arm, params, data[t.key]) if reweight else None
            out[t.key] = t.whitening(params, data[t.key], at)
        return out

    def whitened_residuals(self, x, data, whitening=None) -> dict:
        """Residuals divided by their noise sd at ``x``: the least-squares form of the
        log-likelihood with the noise levels held fixed (at ``whitening``'s, a
        :meth:`whitening` computed before, where given)."""
        params = self.split(x)
        w = whitening or {}
        return {
            t.key: t.whitened_residuals(self.arm, params, data[t.key], w.get(t.key))
            for t in self.terms
        }

    def whiten(self, residuals: Mapping, x, data) -> dict:
        """``{kind: residual-shaped values whitened at x's noise levels}``: linear in
        ``residuals`` (:meth:`Term.whiten`)."""
        params = self.split(x)
        return {t.key: t.whiten(residuals[t.key], params, data[t.key]) for t in self.terms}

    def noise_sd(self, x, data) -> dict:
        """``{kind: per-component marginal sd of every value's noise}`` (m)."""
        params = self.split(x)
        return {t.key: t.noise_sd(params, data[t.key]) for t in self.terms}

    def noise_covariance(self, x, data) -> dict:
        """``{kind: covariance of the noise of its values}`` (m^2, components stacked)."""
        params = self.split(x)
        return {t.key: t.noise_covariance(params, data[t.key]) for t in self.terms}

    def profile_noise(self, x, data, normalisation: str | None = None):
        """``x`` with every noise level at its maximum given the other parameters."""
        norm = normalisation or self.normalisation
        params = self.split(x)
        for t in self.terms:
            level = t.profile_noise(self.arm, params, data[t.key], norm)
            params[t.noise] = jnp.maximum(level, jnp.asarray(t.lower_bounds()))
        return self.layout.join(params, jnp)

    def simulate(self, rng_key, x, data) -> dict:
        """``data`` (the design) with observed values drawn from the model at ``x``."""
        params = self.split(x)
        keys = split_key(rng_key, len(self.terms))
        return {
            t.key: t.simulate(k, self.arm, params, data[t.key])
            for t, k in zip(self.terms, keys, strict=True)
        }

    # --- starting points (NumPy) -------------------------------------------------------------

    def initial_point(self, data, *, near=None, deviation=None) -> np.ndarray:
        """Where fits start: ``deviation`` (zeros: the nominal arm), each placement fitted to
        its data (the representation nearest ``near``, e.g. the prior mean) with a free tool
        point registered with it (:meth:`~bayesarm.model.kind.Kind.place`), noise levels at
        their profile values there."""
        data = self.check_data(data)
        layout = self.layout
        dev = np.zeros(self.arm.num_free) if deviation is None else np.asarray(deviation)
        near_blocks = {} if near is None else layout.split(np.asarray(near))
        blocks = {b.name: np.zeros(len(b.names)) for b in layout.blocks}
        blocks["deviation"] = dev
        for t in self.terms:  # a kind may also start the tool point (a registration)
            blocks.update(t.kind.place(self.arm, data[t.key], blocks["deviation"], near_blocks))
        x = layout.join(blocks)
        return np.array(compiled(self).profile_noise(jnp.asarray(x), data))

    def starting_point(self, data, init=None) -> np.ndarray:
        """``init`` (a belief over this model's parameters, or a vector) as a start, or the
        :meth:`initial_point`."""
        if init is None:
            return self.initial_point(data)
        if hasattr(init, "names") and hasattr(init, "mean"):
            if tuple(init.names) != self.names:
                raise DataError(f"init is over {tuple(init.names)}, the model's are {self.names}")
            init = init.mean
        x0 = as_float64(init, "init (a belief, or the model's parameters)")
        if x0.shape != (self.num_params,):
            raise DataError(f"init has shape {x0.shape}; the model's parameters: {self.names}")
        return x0

    # --- variants ----------------------------------------------------------------------------

    def with_arm(self, arm: SerialArm) -> Model:
        return dataclasses.replace(self, arm=arm)

    def unrolled(self) -> Model:
        """The same model, its kinematics compiled unrolled (the default: faster gradients)."""
        return self.with_arm(self.arm.unrolled())

    def rolled(self) -> Model:
        """The same model, its joint loop a ``lax.scan`` (one compiled link): what programs
        called a few times per fit are compiled with (:mod:`bayesarm.compilation`)."""
        return self.with_arm(self.arm.rolled())

    def describe(self) -> dict:
        return {
            "kinds": list(self.keys),
            "normalisation": self.normalisation,
            "blocks": {b.name: list(b.names) for b in self.layout.blocks},
        }


def check_model(model, what: str) -> Model:
    """``model`` if it is a :class:`Model`, else a DataError saying ``what`` takes one."""
    return expect(model, Model, f"{what}: model", "bayesarm.model_for(dataset)")
