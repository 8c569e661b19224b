"""First-order second-moment Bayesian update (FSBM, Gilbert), paper eqs. (15)-(20).

The log-likelihood (not the posterior) is expanded to second order at an expansion point
``x*``, normally its maximum (the MLE), and combined with the Gaussian prior::

    Sigma_pos = (Sigma_pri^-1 - H)^-1                                        (20)
    mu_pos    = Sigma_pos (Sigma_pri^-1 mu_pri - H x* + g)                   (19)

with ``g``, ``H`` the exact gradient and Hessian of the log-likelihood at ``x*`` (JAX autodiff).
Eq. (19) prints ``- g``; the stationary point of the quadratic expansion has ``+ g``. At the MLE
``g = 0`` and the two agree; away from it only ``+ g`` gives the exact posterior of a quadratic
log-likelihood, which is what the tests check.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import jax.scipy.linalg
import numpy as np

from bayesarm.errors import DataError, NumericalError
from bayesarm.mle import fit_mle
from bayesarm.model import Model, compiled
from bayesarm.posterior import Posterior
from bayesarm.priors import Prior

__all__ = ["fit_fsbm", "fsbm_moments", "fsbm_update"]


def fsbm_moments(g, h, expansion_point, prior_mean, prior_precision):
    """Eqs. (19)-(20) in JAX (traceable, vmappable): ``(mean, cov, positive_definite)``.

    ``positive_definite`` is False (and ``mean``, ``cov`` NaN) when ``Sigma_pri^-1 - H`` is not
    positive definite. :func:`fsbm_update` and the vectorised validation both use this.
    """
    h = 0.5 * (h + h.T)
    precision = prior_precision - h
    chol = jnp.linalg.cholesky(precision)
    ok = jnp.all(jnp.isfinite(chol))
    cov = jax.scipy.linalg.cho_solve((chol, True), jnp.eye(h.shape[0]))
    cov = 0.5 * (cov + cov.T)
    mean = cov @ (prior_precision @ prior_mean - h @ expansion_point + g)
    return mean, cov, ok


_fsbm_moments_jit = jax.jit(fsbm_moments)


def fsbm_update(
    grad_hessian_fn: Callable,
    prior: Prior,
    expansion_point,
    *,
    engine: str = "fsbm",
    normalisation: str | None = None,
) -> Posterior:
    """The FSBM posterior from the log-likelihood's gradient and Hessian at ``expansion_point``.

    Parameters
    ----------
    grad_hessian_fn : callable
        ``x -> (g, H)``, gradient (p,) and Hessian (p, p) of the log-likelihood at ``x``.
    prior : Prior
        Gaussian prior over the same p parameters.
    expansion_point : (p,) array
        ``x*``; the MLE in the paper's method.

    Raises
    ------
    NumericalError
        If ``g`` or ``H`` is not finite, or ``Sigma_pri^-1 - H`` is not positive definite (the
        expansion point is not near a maximum in some direction the prior does not pin down).
    """
    start = time.perf_counter()
    x_star = np.asarray(expansion_point, dtype=np.float64)
    g, h = (np.asarray(v, dtype=np.float64) for v in grad_hessian_fn(x_star))
    p = x_star.shape[0]
    if g.shape != (p,) or h.shape != (p, p):
        raise ValueError(f"gradient/Hessian shapes {g.shape}, {h.shape} do not match ({p},)")
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(h))):
        raise NumericalError("FSBM: the log-likelihood's gradient or Hessian is not finite")
    h = 0.5 * (h + h.T)
    mean, cov, ok = (
        np.asarray(v) for v in _fsbm_moments_jit(g, h, x_star, prior.mean, prior.precision)
    )
    if not ok:
        eig = np.linalg.eigvalsh(prior.precision - h)
        raise NumericalError(
            f"FSBM: posterior precision Sigma_pri^-1 - H is not positive definite (smallest "
            f"eigenvalue {eig[0]:.3g}); the expansion point is not a maximum of the likelihood"
        )
    sd = np.sqrt(np.diag(cov))
    info_eig = np.linalg.eigvalsh(-h * np.outer(sd, sd))
    return Posterior(
        names=prior.names,
        mean=mean,
        cov=cov,
        engine=engine,
        normalisation=normalisation,
        layout=prior.layout,
        diagnostics={
            "expansion_point": x_star.tolist(),
            "gradient_at_expansion": g.tolist(),
            "likelihood_information_eigenvalues": info_eig.tolist(),
            "seconds": time.perf_counter() - start,
        },
    )


def check_prior(model: Model, prior: Prior) -> None:
    """Raise DataError unless ``prior`` is over ``model``'s parameters, in its order."""
    if not isinstance(prior, Prior):
        raise DataError(f"expected a bayesarm Prior, got {type(prior).__name__}")
    if prior.names != model.names:
        raise DataError(
            f"the prior is over {prior.names}, the model's parameters are {model.names}"
        )


def check_gaussian(model: Model, belief: Posterior, role: str) -> None:
    """Raise DataError unless ``belief`` is a Gaussian (mean and covariance) over ``model``'s
    parameters: what Laplace starts from and NUTS whitens by (``role``, for the message)."""
    if not isinstance(belief, Posterior):
        raise DataError(f"{role}: expected a Posterior, got {type(belief).__name__}")
    if belief.names != model.names:
        raise DataError(f"{role} is over {belief.names}, the model's parameters are {model.names}")
    if belief.cov is None:
        raise DataError(f"{role} must be a Gaussian (mean and covariance), e.g. FSBM's result")


def fit_fsbm(model: Model, data, prior: Prior, *, mle: Posterior | None = None) -> Posterior:
    """FSBM on a model's data, expanded at the MLE (computed if not given): eqs. (15)-(20)
    with the exact gradient and Hessian of the model's log-likelihood."""
    check_prior(model, prior)
    data = model.check_data(data)
    if mle is None:
        mle = fit_mle(model, data)
    elif mle.names != model.names:
        raise DataError(f"the MLE given is over {mle.names}, the model's are {model.names}")
    grad_hessian = compiled(model).grad_hessian
    return fsbm_update(
        lambda x: grad_hessian(jnp.asarray(x), data),
        prior,
        mle.mean,
        normalisation=model.normalisation,
    )
