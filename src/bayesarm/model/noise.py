"""Noise models: how a kind's observed values scatter about its predicted ones.

A noise model owns the parameters of its errors (a block named after the kind's noise level:
``lambda``, ``lambda_points``) and everything that follows from them: the log-density of the
residuals and its pointwise units, the whitening that makes them standard normal, the mean and
covariance of the errors, their profile maximum, simulation, and the priors of its levels. It
composes with any kind it :meth:`~NoiseModel.fits` (a :class:`~bayesarm.model.term.Term`);
engines see neither, only the model (:class:`~bayesarm.model.model.Model`).

:class:`Iid` is independent normal errors of one sd per value, ``exp(lambda)``: the paper's
model, for every kind. :class:`~bayesarm.model.seating.Seating` (artifact lengths) and
:class:`~bayesarm.model.student.StudentT` (heavy tails, every kind) are others.
Adding one is a subclass and an entry in :data:`bayesarm.model.registry.NOISE_MODELS`
(``docs/models.md`` shows how, with the seating model as the example).

Methods take the kind, the residuals ``observed - predicted`` (a tuple of arrays, one per
component), the noise block's values ``noise`` (a (k,) array, log m) and the kind's data.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.errors import refuse_interface
from bayesarm.model.kind import Kind
from bayesarm.model.layout import Block
from bayesarm.model.likelihood import (
    NORMALISATIONS,
    gaussian_log_likelihood,
    gaussian_pointwise_log_likelihood,
    lambda_prior,
    profile_lambda,
    split_key,
)
from bayesarm.model.linalg import solve_pd

__all__ = ["Iid", "NoiseModel", "maximise_levels", "one_level_prior"]


class NoiseModel:
    """The errors of one kind's values. A subclass is a frozen dataclass (its fields are the
    model's options, e.g. a floor), equal and hashable by value, and sets :attr:`name`."""

    def __new__(cls, *args, **kwargs):
        refuse_interface(
            cls, NoiseModel, "use Iid(), Seating(), StudentT() ..., or subclass it (docs/models.md)"
        )
        return super().__new__(cls)

    #: The name users give ("iid", "seating": ``[errors] model``, ``--error-model``).
    name: ClassVar[str]
    #: Likelihood normalisations it has (:mod:`bayesarm.model.likelihood`).
    normalisations: ClassVar[tuple[str, ...]] = ("gaussian",)
    #: Whether :meth:`profile` is in closed form with one level: the residuals then form one
    #: least-squares problem whose solution is the MLE of everything else (eq. (B2)).
    closed_form_profile: ClassVar[bool] = False
    #: Whether every value's error is independent of the others' (the pointwise units of the
    #: log-likelihood are then the values).
    independent: ClassVar[bool] = False
    #: Rounds of (least squares, noise profile) the MLE takes where the profile is not in closed
    #: form (:func:`bayesarm.inference.mle.mle_fn`): more for a model whose least squares is
    #: reweighted by the residuals (:meth:`whitener`), whose rounds are EM iterations.
    rounds: ClassVar[int] = 3

    def fits(self, kind: Kind) -> bool:
        """Whether this noise model applies to ``kind``'s measurements."""
        return True

    def parameter_names(self, kind: Kind) -> tuple[str, ...]:
        """Names of the noise block's parameters (log m); the first is ``kind.noise``."""
        return (kind.noise,)

    def block(self, kind: Kind) -> Block:
        names = self.parameter_names(kind)
        return Block(kind.noise, names, "noise", self.units(kind))

    def units(self, kind: Kind) -> tuple[str, ...]:
        """The unit of every level: ``"log m"`` (the log of an sd in m), or ``"log"`` for a
        level that is a fraction (of a length)."""
        return ("log m",) * len(self.parameter_names(kind))

    def lower_bounds(self, kind: Kind) -> tuple[float, ...]:
        """Per parameter of the noise block, the value below which it no longer changes the
        likelihood (a variance component under a floor), or ``-inf``. The likelihood is flat
        below such a bound, so a maximum there is a boundary maximum: the MLE stops at the bound
        (:func:`bayesarm.inference.mle.newton_polish`) and FSBM expands that level at its
        conditional posterior mode instead (:func:`bayesarm.inference.fsbm.fit_fsbm`)."""
        return (-math.inf,) * len(self.parameter_names(kind))

    def prior_defaults(self, kind: Kind) -> Mapping[str, float]:
        """Its prior settings and their defaults (mm), central values before half-ranges."""
        raise NotImplementedError

    def prior(self, kind: Kind, settings: Mapping) -> tuple[np.ndarray, np.ndarray]:
        """Means and sds of the noise block's parameters from the prior settings."""
        raise NotImplementedError

    def missing(self, dataset) -> str | None:
        """What ``dataset`` (a :class:`~bayesarm.measurements.dataset.Dataset`) lacks that this
        model needs (a message naming the setting to give), or None."""
        return None

    def prepare(self, kind: Kind, data):
        """``data`` with what the model precomputes from the design attached (NumPy)."""
        return data

    def mean(self, kind: Kind, noise, data) -> tuple | None:
        """The errors' mean per component, or None where it is zero."""
        return None

    def log_likelihood(self, kind: Kind, residuals: tuple, noise, data, normalisation: str):
        return sum(
            jnp.sum(v)
            for v in self.pointwise_log_likelihood(kind, residuals, noise, data, normalisation)
        )

    def pointwise_log_likelihood(
        self, kind: Kind, residuals: tuple, noise, data, normalisation: str
    ) -> tuple:
        """The log-likelihood of every independent unit (:meth:`pointwise_units`): what sums to
        :meth:`log_likelihood`, and what PSIS-LOO needs per observation."""
        raise NotImplementedError

    def whiten(self, kind: Kind, residuals: tuple, noise, data) -> tuple:
        """The residuals (or any vector of their shape, the mean not taken off) mapped linearly
        so that, at ``noise``, residuals less :meth:`mean` are independent standard normal."""
        raise NotImplementedError

    def level_derivatives(self, kind: Kind, residuals: tuple, noise, data, normalisation: str):
        """The log-likelihood of ``residuals`` and its gradient and Hessian in the noise block
        (the other parameters held): by automatic differentiation unless a model has them in
        closed form (what its profile and the boundary modes iterate on)."""

        def f(v):
            return self.log_likelihood(kind, residuals, v, data, normalisation)

        return f(noise), jax.grad(f)(noise), jax.hessian(f)(noise)

    def whitener(self, kind: Kind, noise, data, residuals=None):
        """What :meth:`whiten` needs at ``noise``, computed once (a pytree) for many
        whitenings at fixed noise levels (a least-squares solve): by default the noise block
        itself; a model with correlated errors returns its factors. ``residuals``: those at a
        least-squares solve's start, for a model that reweighs each measurement by them (a
        scale mixture: :class:`~bayesarm.model.student.StudentT`); the others ignore them."""
        return noise

    def whiten_with(self, kind: Kind, whitener, residuals: tuple, data) -> tuple:
        """:meth:`whiten` by a :meth:`whitener` computed before."""
        return self.whiten(kind, residuals, whitener, data)

    def profile(self, kind: Kind, residuals: tuple, data, normalisation: str):
        """The noise block maximising the likelihood of ``residuals``, (k,)."""
        raise NotImplementedError

    def sd(self, kind: Kind, noise, data) -> tuple:
        """The marginal sd of every value's noise, per component (m)."""
        raise NotImplementedError

    def covariance(self, kind: Kind, noise, data):
        """Covariance of the noise of the values (m^2), components stacked (every x, then y,
        ...): what :func:`bayesarm.analysis.prediction.predictive_covariance` adds to the
        arm's part."""
        raise NotImplementedError

    def simulate(self, rng_key, kind: Kind, predicted: tuple, noise, data) -> tuple:
        """Observed values drawn about ``predicted`` (per component)."""
        raise NotImplementedError

    def pointwise_units(self, kind: Kind, data) -> tuple[str, list[str]] | None:
        """``(dimension, names)`` of the units of :meth:`pointwise_log_likelihood` in
        InferenceData files, or None where they are the values (the kind's own dimension)."""
        return None

    def weights(self, kind: Kind, residuals: tuple, noise, data):
        """Every measurement's weight in the fit, (n,): its expected precision given its
        residual relative to the scale's (a scale mixture's ``E[w | e]``), what an outlier has
        little of; None where every measurement weighs alike."""
        return None

    def describe_levels(self, values) -> dict[str, float]:
        """The noise levels at ``values`` (the block's, log m) in mm, for reports:
        ``sigma_mm``, the sd of one value, then the model's own levels."""
        raise NotImplementedError

    def options(self) -> dict:
        """Its options (the dataclass fields), for reports and results."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclasses.dataclass(frozen=True)
class Iid(NoiseModel):
    """Independent normal errors of one sd ``exp(lambda)`` per value (eqs. (9)-(10), (A1)-(A3)),
    for any kind; with either likelihood normalisation."""

    name = "iid"
    normalisations = NORMALISATIONS
    closed_form_profile = True
    independent = True

    def prior_defaults(self, kind):
        return kind.noise_defaults

    def prior(self, kind, settings):
        return one_level_prior(kind, settings, f"a {kind.quantity}")

    def log_likelihood(self, kind, residuals, noise, data, normalisation):
        return gaussian_log_likelihood(residuals, noise[0], normalisation)

    def pointwise_log_likelihood(self, kind, residuals, noise, data, normalisation):
        return gaussian_pointwise_log_likelihood(residuals, noise[0], normalisation)

    def whiten(self, kind, residuals, noise, data):
        scale = jnp.exp(-noise[0])
        return tuple(r * scale for r in residuals)

    def profile(self, kind, residuals, data, normalisation):
        return jnp.reshape(profile_lambda(residuals, normalisation), (1,))

    def sd(self, kind, noise, data):
        n = kind.num_measurements(data)
        return tuple(jnp.full((n,), jnp.exp(noise[0])) for _ in kind.components)

    def covariance(self, kind, noise, data):
        return jnp.diag(jnp.concatenate(self.sd(kind, noise, data)) ** 2)

    def simulate(self, rng_key, kind, predicted, noise, data):
        keys = split_key(rng_key, len(predicted))
        sd = jnp.exp(noise[0])
        return tuple(
            p + sd * jax.random.normal(k, p.shape) for p, k in zip(predicted, keys, strict=True)
        )

    def describe_levels(self, values):
        return {"sigma_mm": math.exp(float(values[0])) * 1e3}


def one_level_prior(kind: Kind, settings: Mapping, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Mean and sd of a one-level noise block from the kind's iid settings (its central sd and
    half-range, :attr:`Kind.noise_defaults`): the iid model's prior, and any model whose one
    level is such an sd (``what``: that level, for the message)."""
    sigma, half = list(kind.noise_defaults)
    mean, sd = lambda_prior(settings[sigma], settings[half], what, (sigma, half))
    return np.array([mean]), np.array([sd])


#: The fractions of a Newton step :func:`maximise_levels` tries: 1 ... 1/32.
_FRACTIONS = 0.5 ** np.arange(6.0)


def maximise_levels(f, start, lower, *, derivatives=None, max_steps: int = 50, gtol: float = 1e-7):
    """The maximum of ``f`` over a noise block (a few log sds ``v``, each above its lower
    bound): the profile of noise models without a closed form. Traceable and vmappable.

    Damped Newton steps (Levenberg-Marquardt; a gradient step scaled by the curvature where the
    damped system is not positive definite) in two coordinates at once, from one gradient and
    Hessian: the log sds ``v`` and the variances above their bounds ``u = exp(2 v) -
    exp(2 lower) >= 0``. Near an interior maximum the likelihood is close to quadratic in
    ``v``; on a level's flat tail under a floor it changes as ``exp(2 v)``, where a Newton step
    in ``v`` has a constant length (half a unit) but ``u`` has a finite slope and reaches its
    bound ``u = 0`` at once. The best of both steps' fractions 1, 1/2, ... 1/32 (projected onto
    the bounds) is kept if ``f`` does not fall (to rounding); the damping shrinks after a kept
    step and grows after a refused one. It stops when every free level's gradient times its
    curvature sd is below ``gtol`` (the MLE's Newton polish finishes the whole vector). A
    level at its bound whose gradient points down is held there (the Karush-Kuhn-Tucker
    condition, as :func:`bayesarm.inference.mle.newton_polish`): an unconstrained quasi-Newton
    method (BFGS) walks on down the flat tail to its step limit. optimistix has no bounded
    minimiser.

    ``derivatives``: ``v -> (f, gradient, Hessian)`` where the noise model has them in closed
    form (by default automatic differentiation of ``f``).
    """
    lower = jnp.asarray(lower, dtype=jnp.float64)
    base = jnp.exp(2.0 * lower)  # 0 for an unbounded level
    eye = jnp.eye(start.shape[0])

    def grad_hessian(v):
        if derivatives is None:
            return jax.grad(f)(v), jax.hessian(f)(v)
        return derivatives(v)[1:]

    def measure(v, g, h):
        active = (v <= lower) & (g <= 0.0)
        curv = -jnp.diagonal(h)
        scale = jnp.where(curv > 0, 1.0 / jnp.sqrt(jnp.where(curv > 0, curv, 1.0)), 1.0)
        gmax = jnp.max(jnp.where(active, 0.0, jnp.abs(g) * scale))
        return active, jnp.where(jnp.isfinite(gmax), gmax, jnp.inf)

    def newton_step(g, h, active, damping):
        held = active[:, None] | active[None, :]
        size = jnp.abs(jnp.diagonal(h)) + 1e-300
        system = jnp.where(held, 0.0, -h) + eye * active * size + damping * jnp.diag(size)
        free_g = jnp.where(active, 0.0, g)
        step = solve_pd(system, free_g)
        step = jnp.where(jnp.all(jnp.isfinite(step)), step, free_g / ((1.0 + damping) * size))
        return jnp.where(jnp.isfinite(step), step, 0.0)

    def cond(state):
        _, _, _, _, damping, steps, gmax = state
        return (gmax > gtol) & (steps < max_steps) & (damping < 1e12)

    def body(state):
        v, fv, g, h, damping, steps, _ = state
        active, _ = measure(v, g, h)
        # the same derivatives in u (chain rule): dv/du = 1 / 2(u + base) = exp(-2 v) / 2
        u = jnp.maximum(jnp.exp(2.0 * v) - base, 0.0)
        dv = 0.5 * jnp.exp(-2.0 * v)
        g_u = g * dv
        h_u = h * jnp.outer(dv, dv) - jnp.diag(g * 2.0 * dv**2)
        step_v = newton_step(g, h, active, damping)
        step_u = newton_step(g_u, h_u, active, damping)
        u_trials = jnp.maximum(u + _FRACTIONS[:, None] * step_u, 0.0)
        trials = jnp.concatenate([v + _FRACTIONS[:, None] * step_v, 0.5 * jnp.log(u_trials + base)])
        trials = jnp.maximum(trials, lower)
        values = jax.vmap(f)(trials)
        values = jnp.where(jnp.isfinite(values), values, -jnp.inf)
        best = jnp.argmax(values)
        better = values[best] >= fv - 1e-12 * jnp.abs(fv)
        v = jnp.where(better, trials[best], v)
        fv = jnp.where(better, values[best], fv)
        g, h = grad_hessian(v)
        damping = jnp.where(better, jnp.maximum(damping * 0.25, 1e-8), damping * 10.0)
        return v, fv, g, h, damping, steps + 1, measure(v, g, h)[1]

    v = jnp.maximum(start, lower)
    g, h = grad_hessian(v)
    state = (v, f(v), g, h, jnp.asarray(1e-3), jnp.asarray(0), measure(v, g, h)[1])
    return jax.lax.while_loop(cond, body, state)[0]
