"""Least-squares regression of the kinematic deviations, eqs. (7)-(8).

``phi_reg = argmin sum_i (L_i - l_i(phi))^2`` by MINPACK's Levenberg-Marquardt
(:func:`scipy.optimize.least_squares`, ``method="lm"``) on the residuals of
:mod:`bayesarm.likelihood`, with their exact Jacobian from JAX. Convergence is checked, never
assumed: a solver that stops for any reason but a met tolerance raises :class:`NumericalError`.
"""

from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np
import scipy.optimize

from bayesarm.errors import NumericalError
from bayesarm.likelihood import LengthModel
from bayesarm.posterior import Posterior

__all__ = ["fit_regression", "rms"]


def rms(residuals) -> float:
    """Root mean square of a residual vector (same unit as the residuals)."""
    r = np.asarray(residuals)
    return float(np.sqrt(np.mean(r * r)))


def fit_regression(
    model: LengthModel,
    *,
    init=None,
    scale=None,
    max_nfev: int = 200,
    gtol: float = 1e-12,
) -> Posterior:
    """Least-squares deviations of the free kinematic parameters.

    Parameters
    ----------
    model : LengthModel
        Arm and calibration lengths (its normalisation plays no role here).
    init : (num_free,) array, optional
        Starting deviations; zeros (the nominal arm) by default.
    scale : (num_free,) array, optional
        Typical size of each deviation (e.g. prior sds) for the solver's variable scaling; by
        default MINPACK scales by the Jacobian's column norms.
    max_nfev, gtol : int, float
        Solver budget and first-order tolerance.

    Returns
    -------
    Posterior
        ``engine="regression"``: ``mean`` is ``(phi_reg, ln RMS)``; ``ln RMS`` is the ML estimate
        of lambda given ``phi_reg`` under the Gaussian likelihood (appendix B). No covariance.

    Raises
    ------
    NumericalError
        If the solver did not converge or produced non-finite values.
    """
    data = model.data
    p = model.arm.num_free
    x0 = np.zeros(p) if init is None else np.asarray(init, dtype=np.float64)

    def fun(x):
        return np.asarray(model.residuals_fn(jnp.asarray(x), data))

    def jac(x):
        return np.asarray(model.residuals_jacobian_fn(jnp.asarray(x), data))

    start = time.perf_counter()
    if not np.all(np.isfinite(fun(x0))):
        raise NumericalError("regression: residuals are not finite at the starting point")
    sol = scipy.optimize.least_squares(
        fun,
        x0,
        jac=jac,
        method="lm",
        x_scale="jac" if scale is None else np.asarray(scale),
        xtol=1e-14,
        ftol=1e-14,
        gtol=gtol,
        max_nfev=max_nfev,
    )
    seconds = time.perf_counter() - start
    if sol.status <= 0 or not np.all(np.isfinite(sol.x)) or not np.isfinite(sol.cost):
        raise NumericalError(
            f"regression did not converge after {sol.nfev} evaluations: {sol.message} "
            f"(status {sol.status})"
        )
    resid_rms = rms(sol.fun)
    return Posterior(
        names=model.names,
        mean=np.append(sol.x, np.log(resid_rms)),
        engine="regression",
        converged=True,
        diagnostics={
            "rms": resid_rms,
            "nfev": int(sol.nfev),
            "status": int(sol.status),
            "message": str(sol.message),
            "optimality": float(sol.optimality),
            "jacobian_rank": int(np.linalg.matrix_rank(sol.jac)),
            "seconds": seconds,
        },
    )
