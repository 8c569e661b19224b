"""Maximum-likelihood estimate of the deviations and lambda, appendix A, eq. (A4).

Newton's method with a trust region (:func:`scipy.optimize.minimize`, ``"trust-exact"``) on the
log-likelihood of :mod:`bayesarm.likelihood`, with its exact gradient and Hessian from JAX, in
coordinates scaled by the curvature (:func:`maximise_log_likelihood`, shared with
:mod:`bayesarm.points`). It starts from the regression solution with the
profile value of lambda (eq. (B2): the kinematic part of the MLE equals the regression).

:func:`mle_fn` is the same estimate as a JAX function (optimistix's Levenberg-Marquardt for the
regression, then the profile lambda), for many datasets at once under ``vmap`` (the validation
suite); the tests check that both give the same MLE.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.optimize

from bayesarm.errors import NumericalError
from bayesarm.kinematics import Arm
from bayesarm.likelihood import LengthModel, length_residuals, log_likelihood
from bayesarm.posterior import Posterior
from bayesarm.regression import fit_regression, rms

__all__ = ["fit_mle", "maximise_log_likelihood", "mle_fn", "profile_lambda"]


def profile_lambda(residual_rms: float, normalisation: str) -> float:
    """The lambda that maximises the likelihood for fixed residuals with this RMS.

    ``d l / d lambda = exp(-2 lambda) sum Y^2 - c m = 0`` with ``c = 1`` ("gaussian") or ``1/2``
    ("paper"): ``exp(lambda) = RMS`` or ``sqrt(2) RMS``.
    """
    return float(np.log(residual_rms / np.sqrt(_PROFILE_C[normalisation])))


_PROFILE_C = {"gaussian": 1.0, "paper": 0.5}


@functools.lru_cache(maxsize=16)
def mle_fn(arm: Arm, normalisation: str, *, gtol: float = 1e-6, max_steps: int = 100):
    """The MLE of one dataset as a JAX function, ``(data, scale) -> (x, g, H, ok)``.

    ``scale`` (num_free,) is the typical size of each deviation (prior sds): the regression runs
    in ``deviation / scale`` from the nominal arm (optimistix Levenberg-Marquardt), lambda is its
    profile value. ``g``, ``H`` are the log-likelihood's exact gradient and Hessian at ``x``;
    ``ok`` says the solver succeeded, everything is finite and the gradient times the curvature
    scale ``1/sqrt(-H_ii)`` is below ``gtol`` (the same acceptance as :func:`fit_mle`).
    Traceable and vmappable over ``data``; not jitted here.
    """
    import optimistix as optx  # here: it costs ~1.5 s of import that `calibrate` does not need

    solver = optx.LevenbergMarquardt(rtol=1e-11, atol=1e-11)
    c = _PROFILE_C[normalisation]

    def loglik(x, data):
        return log_likelihood(x, arm, data, normalisation)

    def fit(data, scale):
        def residuals(u, d):
            return length_residuals(scale * u, arm, d)

        sol = optx.least_squares(
            residuals, solver, jnp.zeros_like(scale), args=data, max_steps=max_steps, throw=False
        )
        deviation = scale * sol.value
        y = length_residuals(deviation, arm, data)
        x = jnp.append(deviation, 0.5 * jnp.log(jnp.mean(y * y) / c))
        g, h = jax.grad(loglik)(x, data), jax.hessian(loglik)(x, data)
        curv = -jnp.diag(h)
        gmax = jnp.max(jnp.abs(g) / jnp.sqrt(jnp.where(curv > 0, curv, 1.0)))
        finite = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(h))
        ok = (sol.result == optx.RESULTS.successful) & finite & (gmax < gtol)
        return x, g, h, ok

    return fit


def fit_mle(model: LengthModel, *, init: Posterior | None = None, gtol: float = 1e-6) -> Posterior:
    """Maximise the log-likelihood over ``(deviation, lambda)``.

    Parameters
    ----------
    model : LengthModel
    init : Posterior, optional
        A regression result to start from; computed if not given.
    gtol : float
        Convergence: every gradient entry times its scale (about one sd of the parameter) below
        ``gtol``, i.e. the estimate is within ~``gtol`` sd of the maximum. This is checked on the
        result whatever the optimiser reports: near the maximum, float64 rounding of the
        log-likelihood can end its iterations with a "bad approximation" message.

    Returns
    -------
    Posterior
        ``engine="mle"``; ``cov`` is the inverse observed information ``(-H)^-1`` when ``-H`` is
        positive definite (every parameter identifiable), else None with the reason in
        ``diagnostics["information"]``.

    Raises
    ------
    NumericalError
        If the optimiser fails or stops with a gradient above tolerance.
    """
    if init is None:
        init = fit_regression(model)
    data = model.data
    resid = np.asarray(model.residuals_fn(jnp.asarray(init.deviation), data))
    x0 = np.append(init.deviation, profile_lambda(rms(resid), model.normalisation))

    def grad_hess(x):
        g, h = model.grad_hessian_fn(jnp.asarray(x), data)
        return np.asarray(g), np.asarray(h)

    return maximise_log_likelihood(
        model.log_likelihood,
        grad_hess,
        x0,
        model.names,
        normalisation=model.normalisation,
        gtol=gtol,
    )


def _curvature_scale(h) -> np.ndarray:
    """About one sd per parameter: ``1 / sqrt(-H_ii)`` where the curvature is negative, else 1."""
    curv = -np.diag(h)
    return np.where(curv > 0, 1.0 / np.sqrt(np.where(curv > 0, curv, 1.0)), 1.0)


def maximise_log_likelihood(
    log_likelihood, grad_hess, x0, names, *, normalisation=None, gtol: float = 1e-6
) -> Posterior:
    """Newton with a trust region (scipy "trust-exact") from ``x0``, in coordinates scaled by the
    curvature (re-scaled at the solution, see below); the core of :func:`fit_mle`, for any
    model with an exact gradient and Hessian (``grad_hess(x) -> (g, H)``, numpy). Acceptance,
    returns and errors as :func:`fit_mle`."""
    x = np.asarray(x0, dtype=np.float64)
    start = time.perf_counter()
    g, h = grad_hess(x)
    nit = 0
    # A start far from the maximum (e.g. a noise level fitted before the arm) has a curvature
    # scale far from the solution's: pass again from the solution, rescaled, until the gradient
    # is below gtol in the solution's own scale (one pass when starting near it).
    for _ in range(3):
        origin, scale = x, _curvature_scale(h)

        def negll(z, origin=origin, scale=scale):
            return -log_likelihood(origin + scale * z)

        def neg_grad(z, origin=origin, scale=scale):
            return -grad_hess(origin + scale * z)[0] * scale

        def neg_hess(z, origin=origin, scale=scale):
            return -grad_hess(origin + scale * z)[1] * np.outer(scale, scale)

        sol = scipy.optimize.minimize(
            negll,
            np.zeros_like(x),
            method="trust-exact",
            jac=neg_grad,
            hess=neg_hess,
            options={"gtol": 0.1 * gtol, "maxiter": 200},
        )
        nit += sol.nit
        x = origin + scale * sol.x
        finite = np.all(np.isfinite(x)) and np.isfinite(sol.fun)
        if finite:
            g, h = grad_hess(x)
            scale = _curvature_scale(h)
            gmax = float(np.max(np.abs(g * scale)))
        if not finite or gmax <= gtol:
            break
    polish = 0
    if finite and gmax > gtol and np.linalg.eigvalsh(-h)[0] > 0:
        # Very precise data (um noise on metre-sized positions) resolve the log-likelihood only
        # to ~1e-9 absolute, so the trust region, which compares function values, can stop
        # short of gtol; the exact gradient is resolved far better. Finish with plain Newton
        # steps, each kept only if it lowers the scaled gradient (quadratic convergence when
        # -H is positive definite near the maximum).
        for _ in range(5):
            try:
                step = np.linalg.solve(h, -g)
            except np.linalg.LinAlgError:
                break
            g_new, h_new = grad_hess(x + step)
            g_scaled = float(np.max(np.abs(g_new * _curvature_scale(h_new))))
            if not (np.all(np.isfinite(g_new)) and g_scaled < gmax):
                break
            x, g, h, gmax, polish = x + step, g_new, h_new, g_scaled, polish + 1
            if gmax <= gtol:
                break
    seconds = time.perf_counter() - start
    if not finite or gmax > gtol:
        gtext = f"{gmax:.2e}" if finite else "not finite"
        raise NumericalError(
            f"maximum-likelihood fit did not converge ({sol.message}; scaled gradient {gtext}, "
            f"{nit} iterations)"
        )
    info = -h
    eig = np.linalg.eigvalsh(info * np.outer(scale, scale))
    cov, information = None, "positive definite"
    if eig[0] > 1e-10 * eig[-1]:
        cov = np.linalg.inv(info)
        cov = 0.5 * (cov + cov.T)
    else:
        information = (
            f"singular or indefinite (scaled eigenvalues {eig[0]:.3g} .. {eig[-1]:.3g}): some "
            "parameters are not identifiable from these data"
        )
    return Posterior(
        names=tuple(names),
        mean=x,
        cov=cov,
        engine="mle",
        normalisation=normalisation,
        diagnostics={
            "log_likelihood": float(log_likelihood(x)),
            "scaled_gradient_max": gmax,
            "iterations": int(nit),
            "message": str(sol.message),
            "newton_polish_steps": polish,
            "information": information,
            "seconds": seconds,
        },
    )
