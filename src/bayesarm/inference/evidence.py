"""The evidence ``log p(y)`` of a model: Laplace's at the posterior mode, and bridge sampling's
from the exact posterior's draws, with its Monte Carlo error.

- **Laplace** ``log p(y) ~ l(x*) + log p0(x*) + p/2 log 2 pi + 1/2 log det Sigma*`` at the
  posterior mode ``x*`` with the inverse curvature ``Sigma*`` there: exact for a Gaussian
  posterior, off by what the posterior's shape is not.
- **Bridge sampling** (Meng and Wong 1996; the set-up of Gronau et al. 2017, "A tutorial on
  bridge sampling"): a Gaussian proposal ``g`` fitted to the first half of each chain's draws,
  as many proposal draws as the second half holds, and the optimal bridge's fixed point

      r = mean_j [l2_j / (s1 l2_j + s2 r)] / mean_i [1 / (s1 l1_i + s2 r)],

  ``l = q / g`` (``q`` the unnormalised posterior: likelihood times normalised prior) at the
  proposal draws (``l2``) and at the second half of the posterior draws (``l1``), ``s1, s2`` the
  shares of the two samples (the posterior's counted by its effective size: its draws are
  autocorrelated). It is consistent whatever the posterior's shape, provided ``g`` covers it.
  Its error is the relative mean-square error of Fruhwirth-Schnatter (2004) (Gronau et al.,
  eq. 17), the posterior sample's term inflated by its autocorrelation (its size over its
  effective size, ArviZ's ESS): ``se(log p) ~ sqrt(RE^2)``.

Both are ``log p(y)`` of the same measured values under the model's likelihood normalisation,
so differences between models compare.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.special
import scipy.stats

from bayesarm import _arviz
from bayesarm.errors import DataError, NumericalError
from bayesarm.model.model import Model, compiled
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = ["BRIDGE_TOLERANCE", "bridge_evidence", "bridge_sampling", "laplace_evidence"]

#: The bridge's fixed point is iterated until ``log r`` moves less than this (nats).
BRIDGE_TOLERANCE = 1e-10
_MAX_ITERATIONS = 1000


def laplace_evidence(model: Model, data, prior: Prior, mode: Posterior) -> float:
    """``log p(y)`` by the Laplace approximation at the posterior mode (``mode``: the result of
    :func:`bayesarm.fit_laplace_map`), nats."""
    data = model.check_data(data)
    x = np.asarray(mode.mean)
    loglik = float(compiled(model).log_likelihood(jnp.asarray(x), data))
    logprior = float(scipy.stats.multivariate_normal(prior.mean, prior.cov).logpdf(x))
    sign, logdet = np.linalg.slogdet(mode.cov)
    if sign <= 0:
        raise NumericalError("the Laplace covariance is not positive definite: no evidence")
    return loglik + logprior + 0.5 * x.size * math.log(2 * math.pi) + 0.5 * logdet


def _log_mean_exp(values: np.ndarray) -> float:
    return float(scipy.special.logsumexp(values) - math.log(values.size))


def bridge_sampling(rng_key, log_density: Callable, draws) -> dict:
    """``log`` of the normalising constant of ``log_density`` by bridge sampling from its
    draws (the module's description).

    Parameters
    ----------
    rng_key : JAX PRNG key
        For the proposal's draws.
    log_density : callable
        ``(n, p) array -> (n,)`` unnormalised log densities.
    draws : (chains, draws, p)
        Draws of the normalised density (MCMC chains; at least 20 per chain).

    Returns
    -------
    dict
        ``log_evidence``, ``se`` (its Monte Carlo error, nats), ``relative_mse``,
        ``iterations``, ``num_posterior`` and ``num_proposal`` (draws used), ``ess_posterior``.

    Raises
    ------
    DataError
        On draws of the wrong shape.
    NumericalError
        Where the proposal is degenerate, a log density is not finite or the fixed point does
        not converge.
    """
    draws = np.asarray(draws, dtype=np.float64)
    if draws.ndim != 3 or draws.shape[1] < 20 or not np.all(np.isfinite(draws)):
        raise DataError(
            f"bridge_sampling: draws must be finite, (chains, draws >= 20, parameters), got "
            f"shape {draws.shape}"
        )
    _, num, p = draws.shape
    half = num // 2
    fit, kept = draws[:, :half].reshape(-1, p), draws[:, half:]
    mean, cov = fit.mean(axis=0), np.atleast_2d(np.cov(fit, rowvar=False))
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise NumericalError(
            "bridge sampling: the draws' covariance is singular (fewer draws than parameters, "
            "or a parameter that does not move): no Gaussian proposal"
        ) from None
    n1 = kept.shape[0] * kept.shape[1]
    proposal = mean + np.asarray(jax.random.normal(rng_key, (n1, p))) @ chol.T
    proposal_density = scipy.stats.multivariate_normal(mean, cov)
    posterior_points = kept.reshape(-1, p)
    q1 = np.asarray(log_density(posterior_points), dtype=np.float64)
    q2 = np.asarray(log_density(proposal), dtype=np.float64)
    if not (np.all(np.isfinite(q1)) and np.all(np.isfinite(q2))):
        raise NumericalError("bridge sampling: the log density is not finite at some draws")
    l1 = q1 - proposal_density.logpdf(posterior_points)
    l2 = q2 - proposal_density.logpdf(proposal)
    ess = min(float(_arviz.ess(q1.reshape(kept.shape[:2]), "bulk")), float(n1))
    log_s1 = math.log(ess / (ess + n1))
    log_s2 = math.log(n1 / (ess + n1))
    log_r = _log_mean_exp(l2)  # importance sampling from the proposal: the first guess
    step, iterations = math.inf, 0
    while step >= BRIDGE_TOLERANCE:
        if iterations == _MAX_ITERATIONS:
            raise NumericalError(
                f"bridge sampling did not converge in {_MAX_ITERATIONS} iterations (the "
                "proposal does not overlap the posterior)"
            )
        numerator = _log_mean_exp(l2 - np.logaddexp(log_s1 + l2, log_s2 + log_r))
        denominator = _log_mean_exp(-np.logaddexp(log_s1 + l1, log_s2 + log_r))
        new = numerator - denominator
        if not math.isfinite(new):
            raise NumericalError("bridge sampling: the fixed-point iteration is not finite")
        step, log_r, iterations = abs(new - log_r), new, iterations + 1
    s1, s2 = math.exp(log_s1), math.exp(log_s2)
    f1 = 1.0 / (s1 * np.exp(l1 - log_r) + s2)  # g / (s1 q / r + s2 g) at posterior draws
    f2 = 1.0 / (s1 + s2 * np.exp(log_r - l2))  # (q / r) / (s1 q / r + s2 g) at proposal draws
    ess_f1 = min(float(_arviz.ess(f1.reshape(kept.shape[:2]), "mean")), float(n1))
    relative_mse = np.var(f2) / np.mean(f2) ** 2 / n1 + np.var(f1) / np.mean(f1) ** 2 / ess_f1
    return {
        "log_evidence": float(log_r),
        "se": float(math.sqrt(relative_mse)),
        "relative_mse": float(relative_mse),
        "iterations": iterations,
        "num_posterior": int(n1),
        "num_proposal": int(n1),
        "ess_posterior": ess,
    }


def bridge_evidence(rng_key, model: Model, data, prior: Prior, posterior: Posterior) -> dict:
    """``log p(y)`` of a model's data by bridge sampling from ``posterior``'s draws (NUTS's) on
    the model's log posterior (its one likelihood and the normalised prior): the dict of
    :func:`bridge_sampling`."""
    from bayesarm.inference.posterior_density import posterior_log_densities_fn

    if posterior.draws is None:
        raise DataError(f"bridge_evidence: the {posterior.engine} result has no draws")
    data = model.check_data(data)
    densities = posterior_log_densities_fn(model, prior)
    return bridge_sampling(rng_key, lambda xs: densities(xs, data), posterior.draws)
