"""Maximum-likelihood estimate of every parameter of a model, appendix A, eq. (A4).

For one kind of measurement, the kinematic (and placement) part of the MLE is the regression
solution and each noise level its profile value (eq. (B2)): :func:`mle_fn` is
:func:`bayesarm.inference.regression.least_squares_fn` followed by the profile. With several kinds,
each
weighed by its own noise level, it alternates least squares on the residuals whitened by the
current noise levels with their profile (three rounds). Then :func:`newton_polish` takes exact
Newton steps on the full log-likelihood, each kept only if it lowers the scaled gradient: very
precise data (um noise on metre-sized positions) resolve the least-squares objective only to
~1e-12 relative, so the solver can stop a few 1e-6 sd short, while the exact gradient is
resolved far better (and with several kinds, the noise weights converge only linearly).

Both paths run the same two functions: for one dataset (:func:`fit_mle`) and for many at once
(the validation suite: ``vmap``, and a batched gradient/Hessian). :func:`accept` is the one
acceptance test: finite values and a gradient below ``gtol`` in units of each parameter's
curvature sd.

**Noise levels at their floor.** A variance component under a floor (the seating model's
per-length noise on quantised encoders, its seating error on an artifact held without play) has
no interior maximum: the likelihood rises to a plateau as the level falls and stays there. Each
noise model states where its levels become inert (:attr:`Model.lower_bounds`); the noise profile
and the Newton steps stop there, and the acceptance test is the boundary's (Karush-Kuhn-Tucker):
a level at its bound whose gradient points out of the feasible set is a maximum in that
direction and its gradient is not tested (:func:`at_bound`). Without this the test could never
be met: the scaled gradient of a flat direction stays ~1e-5 however long the solver runs.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from bayesarm.compilation import model_program
from bayesarm.errors import NumericalError, count, positive
from bayesarm.inference.regression import least_squares_fn, least_squares_program
from bayesarm.model.model import Model, check_model, compiled
from bayesarm.model.posterior import Posterior

__all__ = [
    "Polished",
    "accept",
    "at_bound",
    "climb",
    "curvature_scale",
    "fit_mle",
    "information_cov",
    "mle_fn",
    "newton_polish",
]

#: Newton steps at most in :func:`newton_polish`.
POLISH_STEPS = 10


def curvature_scale(h):
    """About one sd per parameter: ``1 / sqrt(-H_ii)`` where the curvature is negative, else 1;
    for one Hessian (p, p) or a batch (..., p, p), NumPy or JAX."""
    xp = jnp if isinstance(h, jax.Array) else np
    curv = -xp.diagonal(h, axis1=-2, axis2=-1)
    return xp.where(curv > 0, 1.0 / xp.sqrt(xp.where(curv > 0, curv, 1.0)), 1.0)


def accept(g, h, gtol: float, active=None):
    """``(ok, gmax)``: every value finite and the largest gradient entry times its curvature
    sd below ``gtol`` (the estimate is within ~gtol sd of the maximum); per batch row.
    ``active`` (same shape as ``g``): parameters held at a lower bound whose gradient points out
    of the feasible set (:func:`at_bound`), whose gradient is not tested (the KKT condition)."""
    xp = jnp if isinstance(h, jax.Array) else np
    scaled = xp.abs(g * curvature_scale(h))
    if active is not None:
        scaled = xp.where(active, 0.0, scaled)
    gmax = xp.max(scaled, axis=-1)
    finite = xp.all(xp.isfinite(g), axis=-1) & xp.all(xp.isfinite(h), axis=(-2, -1))
    gmax = xp.where(finite, gmax, xp.inf)
    return finite & (gmax <= gtol), gmax


def at_bound(x, g, h, lower, gtol: float):
    """Which parameters sit at their lower bound (:attr:`Model.lower_bounds`), or within one
    curvature sd of it, with a gradient that does not point into the feasible set (within
    ``gtol`` curvature sds): a boundary maximum in those directions. A level that close to its
    bound lies on the likelihood's flat tail (a variance component a few percent of its
    floor's): the data cannot tell it from the bound, where the maximum is, and the steps that
    would take it there gain nothing (a log-likelihood ~ g^2 / |h| of 1e-10) while its scaled
    gradient stays above any tolerance. NumPy, one estimate or a batch."""
    lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), np.shape(x))
    sd = curvature_scale(np.asarray(h))
    near = np.isfinite(lower) & (np.asarray(x) <= lower + sd + 1e-9)
    return near & (np.asarray(g) * sd <= gtol)


def mle_fn(model: Model, *, max_steps: int = 200):
    """The least-squares stage of the MLE as a JAX function ``(data, x0) -> (x, ok,
    num_steps)``: traceable, vmappable, not jitted. ``ok`` is the solvers' own success (for
    diagnostics); :func:`newton_polish` finishes and :func:`accept` judges the result."""
    lsq = least_squares_fn(model, max_steps=max_steps)
    num = model.rounds

    def fit(data, x0):
        def one(carry, _):
            x, ok, steps = carry
            x, ok_lsq, n = lsq(data, x)
            return (model.profile_noise(x, data), ok & ok_lsq, steps + n), None

        start = (model.profile_noise(x0, data), jnp.array(True), jnp.array(0))
        return lax.scan(one, start, None, length=num)[0]

    return fit


def _solve(h, g) -> np.ndarray:
    """``H^-1 g`` for one or a batch of systems; NaN where a Hessian is singular."""
    with np.errstate(all="ignore"):
        try:
            return np.linalg.solve(h, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            if h.ndim == 2:
                return np.full_like(g, np.nan)
            return np.stack([_solve(hi, gi) for hi, gi in zip(h, g, strict=True)])


#: Fractions of the eigen-modified ascent step tried where a Newton step does not improve.
_FRACTIONS = (1.0, 0.5, 0.25, 0.125)


def _ascent_step(h, g) -> np.ndarray:
    """A step up ``g`` along the eigenvectors of ``h``, each component divided by its
    eigenvalue's magnitude (floored at 1e-8 of the largest): the Newton step where ``h`` is
    negative definite, and where it is not (a near-flat or non-concave region, e.g. a noise
    level traded against another) a step that does not head for a saddle."""
    with np.errstate(all="ignore"):
        w, v = np.linalg.eigh(h)
        floor = 1e-8 * np.max(np.abs(w), axis=-1, keepdims=True)
        scale = 1.0 / np.maximum(np.abs(w), floor)
        return np.einsum("...ij,...j->...i", v, scale * np.einsum("...ji,...j->...i", v, g))


class Polished(NamedTuple):
    """What :func:`newton_polish` returns (NumPy; one estimate or a batch): the estimate, the
    gradient and Hessian there, whether it is accepted, its scaled gradient, the Newton steps
    taken, and which parameters it holds at their lower bound (:func:`at_bound`)."""

    x: np.ndarray
    g: np.ndarray
    h: np.ndarray
    ok: np.ndarray
    gmax: np.ndarray
    steps: int
    active: np.ndarray


def newton_polish(
    grad_hessian,
    x,
    data,
    *,
    gtol: float,
    max_steps: int = POLISH_STEPS,
    lower=None,
    held=None,
) -> Polished:
    """Exact Newton steps from ``x`` (one estimate (p,), or a batch (n, p) with a batched
    ``grad_hessian``), each kept only if it lowers the scaled gradient, until :func:`accept`
    holds; where a Newton step does not, the eigen-modified ascent step (:func:`_ascent_step`)
    at full length, then halved up to three times. With ``lower`` (p,) bounds
    (:attr:`Model.lower_bounds`) the steps are projected onto them and a parameter at its bound
    whose gradient points out is held there (the likelihood's maximum in that direction is the
    bound). ``held`` (p,) bool: parameters that do not move (random effects, which a fit from
    data alone holds at their prior mean: :meth:`Model.held_by_fits`), their gradient not
    tested."""
    lower = np.full(np.shape(x)[-1], -np.inf) if lower is None else np.asarray(lower)
    fixed = np.zeros(np.shape(x)[-1], bool) if held is None else np.asarray(held, bool)

    def bound(x, g, h):
        return at_bound(x, g, h, lower, gtol) | fixed

    x = np.maximum(np.array(x, dtype=np.float64), lower)
    g, h = (np.asarray(v) for v in grad_hessian(jnp.asarray(x), data))
    active = bound(x, g, h)
    ok, gmax = accept(g, h, gtol, active)
    steps = 0
    for _ in range(max_steps):
        if np.all(ok):
            break
        # the Newton system of the free parameters; the held ones do not move
        held = active[..., :, None] | active[..., None, :]
        h_free = np.where(held, 0.0, h) - np.eye(h.shape[-1]) * active[..., None, :]
        step = -_solve(h_free, np.where(active, 0.0, g))
        trial = np.maximum(np.where(np.isfinite(step), x + step, x), lower)
        g2, h2 = (np.asarray(v) for v in grad_hessian(jnp.asarray(trial), data))
        active2 = bound(trial, g2, h2)
        ok2, gmax2 = accept(g2, h2, gtol, active2)
        better = (gmax2 < gmax) & ~ok
        retry = ~ok & ~better
        if np.any(retry):  # where the Newton step does not improve: shorter ascent steps
            ascent = _ascent_step(h_free, np.where(active, 0.0, g))
            for fraction in _FRACTIONS:
                t = np.maximum(np.where(np.isfinite(ascent), x + fraction * ascent, x), lower)
                g3, h3 = (np.asarray(v) for v in grad_hessian(jnp.asarray(t), data))
                active3 = bound(t, g3, h3)
                ok3, gmax3 = accept(g3, h3, gtol, active3)
                take = retry & (gmax3 < gmax)
                trial = np.where(take[..., None], t, trial)
                g2 = np.where(take[..., None], g3, g2)
                h2 = np.where(take[..., None, None], h3, h2)
                active2 = np.where(take[..., None], active3, active2)
                ok2, gmax2 = np.where(take, ok3, ok2), np.where(take, gmax3, gmax2)
                better, retry = better | take, retry & ~take
                if not np.any(retry):
                    break
        if not np.any(better):
            break
        steps += 1
        x = np.where(better[..., None], trial, x)
        g = np.where(better[..., None], g2, g)
        h = np.where(better[..., None, None], h2, h)
        active = np.where(better[..., None], active2, active)
        ok, gmax = np.where(better, ok2, ok), np.where(better, gmax2, gmax)
    return Polished(x, g, h, ok, gmax, steps, active & ~fixed)


#: The longest step :func:`climb` takes in one parameter (for noise levels, log units: e^2).
_CLIMB_STEP = 2.0


def climb(value, grad_hessian, x, data, *, free, lower, max_steps: int = 40, tol: float = 1e-9):
    """Ascent of ``value`` in the parameters ``free`` (their indices) alone, the others held: the
    eigen-modified ascent step of their block of the Hessian (:func:`_ascent_step`, at most
    ``_CLIMB_STEP`` in any parameter), projected onto ``lower``, halved until the value rises
    (at most ten times); one estimate or a batch (``value`` (n,), ``grad_hessian`` batched).
    A row stops where no step raises its value by more than ``tol``. Where an objective is not
    concave along the way (an adjusted likelihood whose noise levels trade against each other)
    Newton's steps, judged by the gradient they leave, stall; a step judged by the value climbs,
    and :func:`newton_polish` then finishes from near the maximum."""
    free = np.asarray(free, dtype=int)
    lower = np.asarray(lower, dtype=np.float64)
    single = np.ndim(x) == 1
    x = np.maximum(np.atleast_2d(np.array(x, dtype=np.float64)), lower)

    def evaluate(v):
        return np.atleast_1d(np.asarray(value(jnp.asarray(v[0] if single else v), data)))

    def derivatives(v):
        g, h = (np.asarray(a) for a in grad_hessian(jnp.asarray(v[0] if single else v), data))
        return np.atleast_2d(g), h.reshape(v.shape[0], v.shape[1], v.shape[1])

    f = evaluate(x)
    done = ~np.isfinite(f)
    for _ in range(max_steps):
        if done.all():
            break
        g, h = derivatives(x)
        step = np.zeros_like(x)
        block = _ascent_step(h[:, free][:, :, free], g[:, free])
        longest = np.max(np.abs(block), axis=-1, keepdims=True)
        step[:, free] = np.where(np.isfinite(block), block, 0.0) * np.minimum(
            1.0, _CLIMB_STEP / np.maximum(longest, 1e-300)
        )
        moved = np.zeros_like(done)
        for fraction in 0.5 ** np.arange(11):
            trial = np.maximum(x + fraction * step, lower)
            f2 = evaluate(trial)
            take = ~done & ~moved & np.isfinite(f2) & (f2 > f + tol)
            x = np.where(take[:, None], trial, x)
            f = np.where(take, f2, f)
            moved |= take
            if np.all(moved | done):
                break
        done |= ~moved
    return x[0] if single else x


def _mle_program(model: Model, max_steps: int):
    if model.closed_form_profile:  # eq. (B2): the regression's own program, then the profile
        lsq = least_squares_program(model, max_steps)
        profile = compiled(model).profile_noise

        def run(data, x0):
            x, ok, steps, _, _ = lsq(data, x0)
            return profile(x, data), ok, steps

        return run
    return model_program(mle_fn, model, max_steps=max_steps)


def information_cov(h, scale, active=None, held=None) -> tuple[np.ndarray | None, str]:
    """``(-H)^-1`` and "positive definite", or None and why not (some parameter unidentified,
    held at its lower bound: ``active``, where the maximum has no curvature, or not fitted:
    ``held``, random effects at their prior mean)."""
    info = -np.asarray(h)
    free = np.ones(info.shape[0], bool) if active is None else ~np.asarray(active)
    if held is not None and np.any(held):
        free = free & ~np.asarray(held)
    sub = (info * np.outer(scale, scale))[np.ix_(free, free)]
    eig = np.linalg.eigvalsh(sub)
    if eig[0] <= 1e-10 * eig[-1]:
        return None, (
            f"singular or indefinite (scaled eigenvalues {eig[0]:.3g} .. {eig[-1]:.3g}): some "
            "parameters are not identifiable from these data"
        )
    if held is not None and np.any(held):
        return None, (
            "positive definite in the fitted parameters (random effects are held at their "
            "prior mean: the data alone cannot tell them from the parameters they add to)"
        )
    if not free.all():
        return None, (
            "positive definite in the parameters not at a lower bound (those are at a boundary "
            "maximum, where the likelihood has no curvature)"
        )
    cov = np.linalg.inv(info)
    return 0.5 * (cov + cov.T), "positive definite"


def fit_mle(
    model: Model, data, *, init=None, gtol: float = 1e-6, max_steps: int = 200
) -> Posterior:
    """Maximise the log-likelihood over every parameter.

    Parameters
    ----------
    model : Model
    data : {kind: data} or a one-kind model's data
    init : Posterior or (p,) array, optional
        Where to start (e.g. a regression); by default :meth:`Model.initial_point`.
    gtol : float
        Convergence: every gradient entry times its curvature sd (about one sd of the
        parameter) below ``gtol``, i.e. the estimate is within ~``gtol`` sd of the maximum;
        checked on the result whatever the solvers report.
    max_steps : int
        Budget of each least-squares solve.

    Returns
    -------
    Posterior
        ``engine="mle"``; ``cov`` is the inverse observed information ``(-H)^-1`` when ``-H`` is
        positive definite (every parameter identifiable), else None with the reason in
        ``diagnostics["information"]``. A noise level whose likelihood is largest at its lower
        bound (:attr:`Model.lower_bounds`: at or below its floor) stays there, is named in
        ``diagnostics["at_lower_bound"]``, and its gradient is not tested.

    Raises
    ------
    NumericalError
        If a solver fails, a value is not finite, or the gradient is above tolerance.
    """
    check_model(model, "fit_mle")
    positive(gtol, "fit_mle: gtol")
    count(max_steps, "fit_mle: max_steps", 1)
    data = model.check_data(data)
    model.check_enough(data)
    x0 = np.where(model.held_by_fits, 0.0, model.starting_point(data, init))
    start = time.perf_counter()
    x, ok, steps = _mle_program(model, int(max_steps))(data, jnp.asarray(x0))
    held = model.held_by_fits
    x, _, h, good, gmax, polish, active = newton_polish(
        compiled(model).grad_hessian, x, data, gtol=gtol, lower=model.lower_bounds, held=held
    )
    seconds = time.perf_counter() - start
    # The gradient test decides: near the maximum, float64 rounding can keep the least-squares
    # solver from meeting its own tolerance (it then runs out of steps at the maximum).
    if not bool(good):
        gtext = f"{float(gmax):.2e}" if np.isfinite(gmax) else "not finite"
        raise NumericalError(
            f"maximum-likelihood fit did not converge (least squares "
            f"{'converged' if ok else 'did not converge'}; scaled gradient {gtext} against a "
            f"tolerance of {gtol:g}; {int(steps)} solver steps, {polish} Newton steps)"
        )
    cov, information = information_cov(h, curvature_scale(h), active, held)
    return Posterior(
        names=model.names,
        mean=x,
        cov=cov,
        engine="mle",
        normalisation=model.normalisation,
        layout=model.layout,
        diagnostics={
            "log_likelihood": float(compiled(model).log_likelihood(jnp.asarray(x), data)),
            "scaled_gradient_max": float(gmax),
            "iterations": int(steps),
            "least_squares_converged": bool(ok),
            "newton_polish_steps": int(polish),
            "at_lower_bound": [n for n, a in zip(model.names, active, strict=True) if a],
            "information": information,
            "seconds": seconds,
        },
    )
