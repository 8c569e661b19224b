"""Pathfinder (Zhang, Carpenter, Gelman and Vehtari 2022): the Gaussian, along an L-BFGS path
toward the posterior mode, whose ELBO is largest; BlackJAX's implementation
(:func:`blackjax.vi.pathfinder.approximate`).

Why BlackJAX's and not one of our own: it is the maintained JAX implementation of the paper's
algorithm (its L-BFGS is optax's, its inverse-Hessian factors and sampler are the paper's
formulas II.1 and algorithm 4), it takes any JAX log density, and it runs inside one compiled
program; NumPyro has none.

The target is the exact posterior NUTS and SVI take (:class:`~bayesarm.inference.
posterior_density.LogPosterior`), in the coordinates they run in, ``x = m + L z`` (``m, L L^T``
FSBM's mean and covariance). Pathfinder needs a path: started at the mode, L-BFGS stops at once
and its Gaussian is its initial guess. ``num_paths`` paths start at ``z ~ N(0, start_sd^2 I)``
(dispersed about FSBM's mean, in its sds; the paper starts from random inits too); each returns
the Gaussian of highest ELBO along its path, and the best of those is the result (single-path
Pathfinder per path, the best path kept: a Gaussian, comparable with FSBM's, Laplace's and
SVI's; the multi-path importance resampling would give draws instead).

The Gaussian at a path point ``z_i`` is ``N(z_i + S g_i, S)``, ``S = diag(alpha) + beta gamma
beta^T`` the L-BFGS inverse Hessian and ``g_i`` the gradient of the log density (a Newton step;
BlackJAX's sampler). Its own diagnostics: each path's best ELBO and iterations (a path that used
all ``maxiter`` iterations is named), the paths' ELBO spread, and PSIS k-hat of the exact
posterior against the result.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.compilation import program
from bayesarm.errors import DataError, NumericalError, between, count, require_x64
from bayesarm.inference.fsbm import check_gaussian, check_prior
from bayesarm.inference.nuts import check_key
from bayesarm.inference.posterior_density import gaussian_khat, whitened_log_posterior
from bayesarm.model.model import Model, check_model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = ["PATHFINDER_DEFAULTS", "check_pathfinder_options", "fit_pathfinder"]

#: The defaults of :func:`fit_pathfinder`'s options.
PATHFINDER_DEFAULTS = {
    "num_paths": 4,
    "start_sd": 2.0,
    "maxiter": 50,
    "num_elbo_draws": 100,
    "num_draws": 4000,
}


def check_pathfinder_options(**options) -> None:
    """Refuse (DataError) Pathfinder options of the wrong type or range."""
    least = {"num_paths": 1, "maxiter": 2, "num_elbo_draws": 10, "num_draws": 100}
    for name, value in options.items():
        if name in least:
            count(value, f"Pathfinder: {name}", least[name])
        elif name == "start_sd":
            between(value, "Pathfinder: start_sd", 0.0, 100.0)
        else:
            raise DataError(
                f"Pathfinder: unknown option {name!r}: expected one of "
                f"{', '.join(PATHFINDER_DEFAULTS)}"
            )


def _path(log_density: Callable, num_params: int, maxiter: int, num_elbo: int) -> Callable:
    """``(key, start, args, shift, chol) -> (elbo, mean, cov, iterations)`` of one path (in
    ``z``): BlackJAX's single-path Pathfinder from ``start``; compiled once per arguments of
    this function (:func:`bayesarm.compilation.program`) and run once per path (vectorised over
    paths, XLA's CPU runtime was seen to stall, every thread idle, on the six-joint tracker)."""
    from blackjax.optimizers.lbfgs import lbfgs_inverse_hessian_formula_1
    from blackjax.vi.pathfinder import approximate

    def path(key, start, args, shift, chol):
        state, info = approximate(
            key,
            lambda z: log_density(shift + chol @ z, args),
            start,
            num_samples=num_elbo,
            maxiter=maxiter,
        )
        cov = lbfgs_inverse_hessian_formula_1(state.alpha, state.beta, state.gamma)
        mean = state.position + cov @ state.grad_position
        iterations = jnp.sum(jnp.isfinite(info.path.elbo))
        return state.elbo, mean, cov, iterations

    return path


def fit_pathfinder(
    rng_key,
    model: Model,
    data,
    prior: Prior,
    *,
    init: Posterior,
    num_paths: int = PATHFINDER_DEFAULTS["num_paths"],
    start_sd: float = PATHFINDER_DEFAULTS["start_sd"],
    maxiter: int = PATHFINDER_DEFAULTS["maxiter"],
    num_elbo_draws: int = PATHFINDER_DEFAULTS["num_elbo_draws"],
    num_draws: int = PATHFINDER_DEFAULTS["num_draws"],
) -> Posterior:
    """Pathfinder's Gaussian of the exact posterior, its paths started about (and whitened by)
    the Gaussian ``init`` (FSBM's). See the module's description.

    Returns
    -------
    Posterior
        ``engine="pathfinder"`` with ``mean`` and ``cov``; ``diagnostics``: ``elbo`` and
        ``iterations`` per path, ``best_path``, ``elbo_spread`` (best minus worst path, nats),
        ``paths_at_maxiter``, ``psis_khat`` (of the exact posterior against the Gaussian, over
        ``num_draws`` draws), the options, ``seconds``.

    Raises
    ------
    NumericalError
        The log posterior is not finite at ``init``'s mean, no path has a finite ELBO, or the
        Gaussian found is not a Gaussian (its covariance not positive definite).
    """
    require_x64()
    check_model(model, "fit_pathfinder")
    check_key(rng_key, "fit_pathfinder")
    options = dict(
        num_paths=num_paths,
        start_sd=start_sd,
        maxiter=maxiter,
        num_elbo_draws=num_elbo_draws,
        num_draws=num_draws,
    )
    check_pathfinder_options(**options)
    check_prior(model, prior)
    check_gaussian(model, init, "the Gaussian Pathfinder starts about (init)")
    data, args, log_density, shift, chol = whitened_log_posterior(
        model, data, prior, init, "Pathfinder"
    )
    p = model.num_params
    run = program(_path, log_density, p, int(maxiter), int(num_elbo_draws))
    start_key, path_key, draw_key = jax.random.split(rng_key, 3)
    starts = float(start_sd) * jax.random.normal(start_key, (int(num_paths), p))
    start = time.perf_counter()
    paths = [
        [np.asarray(v) for v in run(key, z, args, shift, chol)]
        for key, z in zip(jax.random.split(path_key, int(num_paths)), starts, strict=True)
    ]
    elbo, means, covs, iterations = (np.stack(v) for v in zip(*paths, strict=True))
    seconds = time.perf_counter() - start
    finite = np.isfinite(elbo) & np.all(np.isfinite(means), axis=1)
    if not finite.any():
        raise NumericalError("Pathfinder: no path found a Gaussian with a finite ELBO")
    best = int(np.argmax(np.where(finite, elbo, -np.inf)))
    c = np.asarray(chol)
    mean = np.asarray(shift) + c @ means[best]
    cov = c @ covs[best] @ c.T
    cov = 0.5 * (cov + cov.T)
    try:
        root = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise NumericalError(
            "Pathfinder: the inverse Hessian of its best path is not positive definite"
        ) from None
    khat = gaussian_khat(draw_key, model, prior, data, mean, root, num_draws)
    return Posterior(
        names=model.names,
        mean=mean,
        cov=cov,
        engine="pathfinder",
        normalisation=model.normalisation,
        layout=model.layout,
        diagnostics={
            "elbo": elbo.tolist(),
            "iterations": iterations.astype(int).tolist(),
            "best_path": best,
            "elbo_spread": float(np.ptp(elbo[finite])),
            "paths_at_maxiter": int(np.sum(iterations >= int(maxiter))),
            "psis_khat": float(khat),
            **options,
            "seconds": seconds,
        },
    )
