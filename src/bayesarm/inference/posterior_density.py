"""The exact log posterior of a model and a Gaussian prior: its one log-likelihood plus the
prior's log density (NumPyro's multivariate normal), and PSIS k-hat of it against a Gaussian.
NUTS samples it
(:mod:`bayesarm.inference.nuts`); the PSIS check of FSBM's Gaussian
(:mod:`bayesarm.workflows.recommendation`) and the comparison with NUTS weigh draws by it."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist

from bayesarm._arviz import psis_khat as _khat
from bayesarm.compilation import MANY, model_form, model_program
from bayesarm.errors import DataError, NumericalError
from bayesarm.model.model import Model
from bayesarm.model.priors import Prior

__all__ = [
    "LeftOut",
    "LogPosterior",
    "gaussian_khat",
    "khat_from_log_weights",
    "leave_out_weights",
    "pointwise_shapes",
    "posterior_log_densities_fn",
    "posterior_log_density_fn",
    "whitened_log_posterior",
]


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


@dataclasses.dataclass(frozen=True)
class LeftOut:
    """``(x, (args, weights)) -> log posterior - sum(weights * pointwise log-likelihood)``: the
    posterior without the values ``weights`` (per kind, shaped as :func:`pointwise_shapes`)
    takes off (a leave-one-group-out refit). The weights are an argument: every left-out group
    samples one compiled program."""

    log_density: LogPosterior

    def __call__(self, x, args):
        inner, weights = args
        pointwise = self.log_density.model.pointwise_log_likelihood(x, inner[0])
        left = sum(jnp.sum(weights[key] * _stacked(values)) for key, values in pointwise.items())
        return self.log_density(x, inner) - left


def _stacked(values: tuple):
    """A kind's per-component pointwise values as one array, as :meth:`Kind.flat` stacks them."""
    return values[0] if len(values) == 1 else jnp.stack(values, axis=-1)


def pointwise_shapes(model: Model, data, point) -> dict[str, tuple[int, ...]]:
    """``{kind: shape}`` of one point's pointwise log-likelihood, components stacked last
    (traced only: nothing is computed)."""
    shapes = jax.eval_shape(model.pointwise_log_likelihood, jnp.asarray(point), data)
    return {
        key: values[0].shape if len(values) == 1 else (*values[0].shape, len(values))
        for key, values in shapes.items()
    }


def leave_out_weights(model: Model, data, point, leave_out) -> dict:
    """``leave_out`` (``{kind: weights}``) checked against :func:`pointwise_shapes`, as arrays
    (DataError otherwise)."""
    shapes = pointwise_shapes(model, data, point)
    if not isinstance(leave_out, dict) or set(leave_out) != set(shapes):
        raise DataError(
            f"fit_nuts: leave_out must be a dict with a weight array per kind "
            f"({', '.join(shapes)}), got {leave_out!r:.80}"
        )
    out = {}
    for key, shape in shapes.items():
        weights = np.asarray(leave_out[key], dtype=np.float64)
        if weights.shape != shape or not np.all(np.isfinite(weights)):
            raise DataError(
                f"fit_nuts: leave_out[{key!r}] must be finite weights of shape {shape}, got "
                f"shape {weights.shape}"
            )
        out[key] = jnp.asarray(weights)
    return out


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


def khat_from_log_weights(log_w) -> float:
    """PSIS Pareto k-hat (ArviZ) of importance log weights (any constant offset)."""
    log_w = np.asarray(log_w, dtype=np.float64)
    if not np.all(np.isfinite(log_w)):
        return float("inf")
    if np.ptp(log_w) < 1e-6:
        # Weights equal to 1e-6: the proposal is the target. ArviZ's tail fit is degenerate
        # here (it returns inf); k-hat of an exact proposal is reported as 0.
        return 0.0
    return _khat(log_w - log_w.max())


def gaussian_khat(rng_key, model: Model, prior: Prior, data, mean, root, num_draws: int) -> float:
    """PSIS k-hat of the exact posterior against the Gaussian ``N(mean, root root^T)`` over
    ``num_draws`` of its draws (``x = mean + root e``: ``log q = -|e|^2 / 2 + const``, exact
    however ill-conditioned the covariance is): the check SVI and Pathfinder report."""
    e = np.asarray(jax.random.normal(rng_key, (int(num_draws), len(mean))))
    xs = jnp.asarray(np.asarray(mean) + e @ np.asarray(root).T)
    log_p = np.asarray(posterior_log_densities_fn(model, prior)(xs, data))
    return khat_from_log_weights(log_p + 0.5 * np.sum(e * e, axis=1))


def whitened_log_posterior(model: Model, data, prior: Prior, init, what: str) -> tuple:
    """``(data, args, log_density, shift, chol)``: what SVI and Pathfinder optimise, the exact
    log posterior (:class:`LogPosterior` on the model with its kinematics unrolled, the prior
    an argument: ``log_density(x, args)``) and the whitening ``x = shift + chol z`` by the
    Gaussian ``init`` (FSBM's), the log posterior checked finite at its mean (NumericalError
    naming ``what`` otherwise)."""
    data = model.check_data(data)
    args = (data, jnp.asarray(prior.mean), jnp.asarray(np.linalg.cholesky(prior.cov)))
    log_density = LogPosterior(model_form(model, MANY))
    shift = jnp.asarray(init.mean, dtype=jnp.float64)
    chol = jnp.asarray(np.linalg.cholesky(init.cov))
    if not np.isfinite(float(log_density(shift, args))):
        raise NumericalError(f"{what}: the log posterior is not finite at the starting point")
    return data, args, log_density, shift, chol
