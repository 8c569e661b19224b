"""Least-squares regression of the kinematic (and placement) parameters, eqs. (7)-(8).

``phi_reg = argmin sum_i (L_i - l_i(phi))^2``, for any model with one kind of measurement (one
noise level): Levenberg-Marquardt (optimistix) on the residuals of the model's log-likelihood,
with their exact forward-mode Jacobian, from the model's initial point (the nominal arm; a
placement fitted by Kabsch), in coordinates scaled by the Jacobian's column norms there (as
MINPACK's default scaling). A model with several kinds has no single residual vector: their
residuals have different noise levels that an unweighted sum would mix, so :func:`fit_regression`
refuses it; the MLE (:mod:`bayesarm.inference.mle`) weighs each kind by its estimated noise.

:func:`least_squares_fn` is the traceable solver (vmappable over data), which the MLE and the
validation suite run too: one code path. Convergence is checked, never assumed.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from bayesarm.compilation import model_program
from bayesarm.errors import DataError, NumericalError, count
from bayesarm.model.model import Model, check_model, compiled
from bayesarm.model.posterior import Posterior

__all__ = [
    "fit_regression",
    "least_squares_fn",
    "least_squares_program",
    "random_mode_fn",
    "random_mode_program",
    "rms",
]


def rms(residuals) -> float:
    """Root mean square of a residual vector, or of every entry of a pytree of them."""
    leaves = [np.asarray(r).ravel() for r in jax.tree_util.tree_leaves(residuals)]
    r = np.concatenate(leaves) if leaves else np.zeros(0)
    return float(np.sqrt(np.mean(r * r)))


def _column_norms(jac, num: int):
    leaves = jax.tree_util.tree_leaves(jac)
    return jnp.sqrt(sum(jnp.sum(j.reshape(-1, num) ** 2, axis=0) for j in leaves))


def least_squares_fn(model: Model, *, max_steps: int = 200, random_prior: bool = False):
    """Levenberg-Marquardt on the whitened residuals over every non-noise parameter, the noise
    levels held at the start's: ``(data, x0, mask=None) -> (x, ok, num_steps)``, traceable and
    vmappable. ``mask`` (one 0/1 per non-noise parameter) holds the zeros at ``x0``: one
    compiled solver for every subset of free parameters.

    For one kind, the solution does not depend on its noise level: it is the regression.

    With ``random_prior``, the random effects move too, their prior's whitened residuals
    ``(x_r - m) / sd`` added (the mode of the likelihood times their prior):
    ``(data, x0, mean, sd, mask=None)`` with the effects' prior means and sds.
    """
    kinds = ("kinematic", "placement", "random") if random_prior else ("kinematic", "placement")
    idx = jnp.asarray(model.layout.kind_indices(*kinds))
    effects = jnp.asarray(model.layout.kind_indices("random"))
    solver = optx.LevenbergMarquardt(rtol=1e-11, atol=1e-11)

    def residuals(u, args):
        data, x0, scale, whitening, mean, sd = args
        x = x0.at[idx].add(scale * u)
        whitened = model.whitened_residuals(x, data, whitening)
        return whitened if mean is None else (whitened, (x[effects] - mean) / sd)

    def fit(data, x0, *prior, mask=None):
        mean, sd = prior if random_prior else (None, None)
        zeros = jnp.zeros(idx.shape[0])
        # the noise is held: its factors once, not at every step (Model.whitening)
        whitening = model.whitening(x0, data, reweight=True)
        args = (data, x0, jnp.ones_like(zeros), whitening, mean, sd)
        jac = jax.jacfwd(residuals)(zeros, args)
        norms = _column_norms(jac, idx.shape[0])
        scale = jnp.where(norms > 0, 1.0 / jnp.where(norms > 0, norms, 1.0), 1.0)
        if mask is not None:
            scale = scale * mask
        sol = optx.least_squares(
            residuals,
            solver,
            zeros,
            args=(data, x0, scale, whitening, mean, sd),
            max_steps=max_steps,
            throw=False,
        )
        x = x0.at[idx].add(scale * sol.value)
        ok = (sol.result == optx.RESULTS.successful) & jnp.all(jnp.isfinite(x))
        return x, ok, sol.stats["num_steps"]

    return fit


#: Rounds of (least squares, noise profile) towards the random effects' mode.
ROUNDS = 10


def random_mode_fn(model: Model, max_steps: int = 200):
    """``(data, x0, mean, sd) -> (x, ok, steps)``: rounds of :func:`least_squares_fn` with the
    random effects' prior, each followed by the noise profile (as the MLE's rounds)."""
    lsq = least_squares_fn(model, max_steps=max_steps, random_prior=True)

    def run(data, x0, mean, sd):
        def one(carry, _):
            x, ok, steps = carry
            x, ok_lsq, n = lsq(data, x, mean, sd)
            return (model.profile_noise(x, data), ok & ok_lsq, steps + n), None

        start = (x0, jnp.array(True), jnp.array(0))
        return jax.lax.scan(one, start, None, length=max(ROUNDS, model.rounds))[0]

    return run


def random_mode_program(model: Model, max_steps: int = 200):
    """:func:`random_mode_fn`, compiled for a few calls: from the MLE (random effects at
    zero) towards the maximum of the likelihood times the effects' prior."""
    return model_program(random_mode_fn, model, max_steps)


def _least_squares_with_jacobian(model: Model, max_steps: int):
    fit = least_squares_fn(model, max_steps=max_steps)
    idx = jnp.asarray(model.layout.kind_indices("kinematic", "placement"))

    def run(data, x0):
        x, ok, steps = fit(data, x0)

        def residuals(v):
            return model.residuals(x.at[idx].set(v), data)

        leaves = jax.tree_util.tree_leaves
        return x, ok, steps, leaves(residuals(x[idx])), leaves(jax.jacfwd(residuals)(x[idx]))

    return run


def least_squares_program(model: Model, max_steps: int = 200):
    """:func:`least_squares_fn`, compiled for a few calls, with the residuals and their
    Jacobian in the non-noise parameters at the solution: ``(data, x0) -> (x, ok, num_steps,
    residuals, jacobian)`` (one program for the regression and the MLE)."""
    return model_program(_least_squares_with_jacobian, model, max_steps)


def _stationary(model: Model, x, data, gtol: float = 1e-6) -> bool:
    """Whether the sum of squares is stationary at ``x`` (the log-likelihood's gradient in the
    non-noise parameters below ``gtol`` in curvature sds): float64 rounding can keep the solver
    from meeting its own tolerance at the minimum."""
    if not np.all(np.isfinite(x)):
        return False
    g, h = (np.asarray(v) for v in compiled(model).grad_hessian(jnp.asarray(x), data))
    idx = model.layout.kind_indices("kinematic", "placement")
    curv = -np.diag(h)[idx]
    if not (np.all(np.isfinite(g)) and np.all(curv > 0)):
        return False
    return bool(np.max(np.abs(g[idx]) / np.sqrt(curv)) <= gtol)


def fit_regression(model: Model, data, *, init=None, max_steps: int = 200) -> Posterior:
    """Least-squares estimate of the non-noise parameters of a one-kind model.

    Parameters
    ----------
    model : Model
        One kind of measurement (lengths, or points); see the module docstring.
    data : {kind: data} or that kind's data
    init : Posterior or (p,) array, optional
        Where to start; by default :meth:`Model.initial_point` (nominal arm, Kabsch placement).
    max_steps : int
        Solver budget.

    Returns
    -------
    Posterior
        ``engine="regression"``: the least-squares deviations (and placement); the noise level
        is ``ln RMS``, its ML estimate given them under the Gaussian likelihood (appendix B).
        No covariance. ``diagnostics``: ``rms`` (m), ``num_steps``, ``jacobian_rank``.

    Raises
    ------
    DataError
        For a model with several kinds of measurement.
    NumericalError
        If the solver did not converge or produced non-finite values.
    """
    check_model(model, "fit_regression")
    count(max_steps, "fit_regression: max_steps", 1)
    if not model.closed_form_profile:
        errors = ", ".join(f"{k} ({e} errors)" for k, e in model.error_models.items())
        raise DataError(
            f"regression needs one kind of measurement with independent errors of one noise "
            f"level; this model has {errors}: an unweighted sum of squares would mix noise "
            "levels (or ignore correlated errors); use the MLE, which weighs them by their "
            "estimated noise"
        )
    data = model.check_data(data)
    model.check_enough(data)
    x0 = np.where(model.held_by_fits, 0.0, model.starting_point(data, init))
    start = time.perf_counter()
    program = least_squares_program(model, int(max_steps))
    x, ok, steps, residuals, jac = program(data, jnp.asarray(x0))
    errors = np.concatenate([np.asarray(r) for r in residuals])
    # The ML estimate of the noise given the deviations, under the Gaussian likelihood.
    x = np.asarray(x).copy()
    x[model.layout.kind_indices("noise")] = np.log(rms(errors))
    seconds = time.perf_counter() - start
    if not (bool(ok) or _stationary(model, x, data)):
        raise NumericalError(
            f"regression did not converge after {int(steps)} steps (Levenberg-Marquardt, "
            f"max_steps {max_steps})"
        )
    jac = np.concatenate([np.asarray(j) for j in jac], axis=0)
    return Posterior(
        names=model.names,
        mean=x,
        engine="regression",
        converged=True,
        layout=model.layout,
        diagnostics={
            "rms": rms(errors),
            "num_steps": int(steps),
            "jacobian_rank": int(np.linalg.matrix_rank(jac)),
            "seconds": seconds,
        },
    )
