"""The exact log posterior of a model and a Gaussian prior: its one log-likelihood plus the
prior's log density (NumPyro's multivariate normal). NUTS samples it
(:mod:`bayesarm.inference.nuts`); the PSIS check of FSBM's Gaussian
(:mod:`bayesarm.workflows.recommendation`) and the comparison with NUTS weigh draws by it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

from bayesarm.compilation import model_program
from bayesarm.model.model import Model
from bayesarm.model.priors import Prior

__all__ = ["LogPosterior", "posterior_log_densities_fn", "posterior_log_density_fn"]


@dataclasses.dataclass(frozen=True)
class LogPosterior:
    """``(x, (data, prior mean, prior scale_tril)) -> log p(data | x) + log p(x)``: the prior is
    an argument, so one compiled sampler serves every prior of a model; equal by value of the
    model (the sampler's program is compiled once per log density)."""

    model: Model

    def __call__(self, x, args):
        data, mean, scale_tril = args
        prior = dist.MultivariateNormal(mean, scale_tril=scale_tril)
        return self.model.log_likelihood(x, data) + prior.log_prob(x)


def posterior_log_density_fn(model: Model, prior: Prior) -> Callable:
    """``(x, data) -> log p(data | x) + log p(x)``, the unnormalised log posterior of a model
    (its one log-likelihood) and prior (NumPyro's multivariate normal)."""
    log_density = LogPosterior(model)
    mean, tril = jnp.asarray(prior.mean), jnp.asarray(np.linalg.cholesky(prior.cov))

    def density(x, data):
        return log_density(x, (data, mean, tril))

    return density


def _log_posterior_over_draws(model: Model):
    log_density = LogPosterior(model)

    def over_draws(xs, data, mean, tril):
        return jax.vmap(lambda x: log_density(x, (data, mean, tril)))(xs)

    return over_draws


def posterior_log_densities_fn(model: Model, prior: Prior) -> Callable:
    """``(xs (draws, params), data) -> (draws,)`` log posteriors (:func:`posterior_log_density_fn`
    of every draw): one compiled program per model, the prior an argument of it, so every check
    of every prior and seed reuses it (:mod:`bayesarm.compilation`)."""
    over_draws = model_program(_log_posterior_over_draws, model)
    mean, tril = jnp.asarray(prior.mean), jnp.asarray(np.linalg.cholesky(prior.cov))
    return lambda xs, data: over_draws(jnp.asarray(xs), data, mean, tril)
