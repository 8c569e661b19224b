"""Variational inference: the Gaussian nearest the exact posterior in KL(q || p), by NumPyro's SVI.

The target is the exact posterior NUTS samples (:class:`~bayesarm.inference.posterior_density.
LogPosterior`: the one log-likelihood plus the prior), in the coordinates NUTS runs in, ``x = m +
L z`` with ``m, L L^T`` FSBM's mean and covariance. The guide is NumPyro's
:class:`~numpyro.infer.autoguide.AutoMultivariateNormal` over ``z`` (a full-rank Gaussian),
started at ``N(0, I)``: at FSBM's Gaussian, so SVI only moves what the exact posterior moves.
Where FSBM is right SVI stays; where the exact posterior is skewed or its noise level sits
above FSBM's (few values per parameter), the ELBO moves the Gaussian toward its mass, at the
cost of ``num_steps x num_particles`` gradients of the log posterior (Adam, its step size
decaying tenfold per ``num_steps / 2`` so the last steps average the gradient noise out).

Its own diagnostics, as NUTS has R-hat:

- stationarity: at the optimum of the ELBO, ``E_q[grad log p(z)] = 0`` for the mean and
  ``L^T E_q[grad log p(z) e^T] + I = 0`` (lower triangle) for the factor ``L`` of ``q = N(mu,
  L L^T)``, ``z = mu + L e``. Both are estimated after the last step from
  :data:`CHECK_DRAWS` draws, with ``grad log q`` as control variate (exact where the posterior
  is Gaussian): ``h_i = L^T grad log p(z_i) + e_i``, whose mean is how far ``mu`` lies from
  stationarity in ``q``'s sds (``mean_offset_sd``) and ``mean(h_i e_i^T)`` how far each sd and
  correlation is (``scale_offset``). Beyond :data:`STATIONARY` (plus three Monte Carlo errors) the
  fit is a NumericalError: not converged, whatever the ELBO trace looks like (a decaying step
  size flattens any trace);
- the ELBO trace (``elbo``), its change over the last quarter of the steps and the noise around
  it, reported;
- PSIS's Pareto k-hat of the exact posterior against the fitted Gaussian (``psis_khat``; Yao,
  Vehtari, Simpson and Gelman 2018): above 0.7 no Gaussian, this one included, stands in for the
  posterior (the caller decides what to do: :mod:`bayesarm.workflows.recommendation`).

One compiled program per model, run shape and options (:mod:`bayesarm.compilation`); the data,
prior, whitening and key are its arguments.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from jax import lax
from numpyro.infer import SVI, Trace_ELBO
from numpyro.infer.autoguide import AutoMultivariateNormal
from numpyro.infer.initialization import init_to_value

from bayesarm.compilation import program
from bayesarm.errors import DataError, NumericalError, between, count, require_x64
from bayesarm.inference.fsbm import check_gaussian, check_prior
from bayesarm.inference.nuts import check_key
from bayesarm.inference.posterior_density import gaussian_khat, whitened_log_posterior
from bayesarm.model.model import Model, check_model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = ["check_svi_options", "elbo_summary", "fit_svi", "variational", "whitened_target"]

#: Draws of the stationarity check (module description).
CHECK_DRAWS = 1000
#: The largest distance from stationarity accepted, in the Gaussian's sds (mean) and as a
#: relative error (sds and correlations).
STATIONARY = 0.1

#: The defaults of :func:`fit_svi`'s options.
SVI_DEFAULTS = {"num_steps": 3000, "num_particles": 4, "learning_rate": 0.02, "num_draws": 4000}


def check_svi_options(**options) -> None:
    """Refuse (DataError) SVI options of the wrong type or range."""
    for name, value in options.items():
        if name in ("num_steps", "num_particles", "num_draws"):
            count(value, f"SVI: {name}", 100 if name != "num_particles" else 1)
        elif name == "learning_rate":
            between(value, "SVI: learning_rate", 0.0, 1.0)
        else:
            raise DataError(
                f"SVI: unknown option {name!r}: expected one of {', '.join(SVI_DEFAULTS)}"
            )


def whitened_target(log_density: Callable, num_params: int) -> Callable:
    """The NumPyro model ``(args, shift, chol)`` of the exact posterior in the whitened
    coordinates ``z`` (``x = shift + chol z``): what every variational guide here fits."""

    def target(args, shift, chol):
        z = numpyro.sample(
            "z", dist.ImproperUniform(dist.constraints.real_vector, (), (num_params,))
        )
        # numpyro.factor, spelled out: it reaches Unit through numpyro.distributions.distribution,
        # an attribute the Python 3.12 tier's test process was seen without (AttributeError)
        unit = dist.Unit(log_density(shift + chol @ z, args))
        numpyro.sample("log_posterior", unit, obs=unit.sample(None), infer={"is_auxiliary": True})

    return target


def variational(target: Callable, guide, num_steps: int, num_particles: int, rate: float) -> SVI:
    """NumPyro's SVI of ``guide`` on ``target``: Adam, its step size ``rate`` decaying tenfold
    per ``num_steps / 2``, ``num_particles`` vectorised particles per step."""
    schedule = lambda i: rate * 0.1 ** (2.0 * i / num_steps)  # noqa: E731
    return SVI(
        target,
        guide,
        numpyro.optim.Adam(schedule),
        Trace_ELBO(num_particles=num_particles, vectorize_particles=True),
    )


def _optimiser(
    log_density: Callable, num_params: int, num_steps: int, num_particles: int, rate: float
) -> Callable:
    """``(key, args, shift, chol) -> (loc, scale_tril, losses, h, e)``: SVI of the full-rank
    Gaussian guide in ``z`` (``x = shift + chol z``), started at ``N(0, I)``, and the
    stationarity check's draws ``e`` and statistics ``h`` (module description); compiled once
    per arguments of this function (:func:`bayesarm.compilation.program`)."""
    target = whitened_target(log_density, num_params)
    guide = AutoMultivariateNormal(
        target, init_loc_fn=init_to_value(values={"z": jnp.zeros(num_params)}), init_scale=1.0
    )
    svi = variational(target, guide, num_steps, num_particles, rate)

    def log_p(z, args, shift, chol):
        return log_density(shift + chol @ z, args)

    def run(key, args, shift, chol):
        fit_key, check_key = jax.random.split(key)
        state = svi.init(fit_key, args, shift, chol)
        state, losses = lax.scan(
            lambda s, _: svi.update(s, args, shift, chol), state, None, length=num_steps
        )
        params = svi.get_params(state)
        loc, tril = params["auto_loc"], params["auto_scale_tril"]
        e = jax.random.normal(check_key, (CHECK_DRAWS, num_params))
        grads = jax.vmap(jax.grad(log_p), in_axes=(0, None, None, None))(
            loc + e @ tril.T, args, shift, chol
        )
        return loc, tril, losses, grads @ tril + e, e

    return run


def _stationarity(h: np.ndarray, e: np.ndarray) -> dict:
    """The distances from the ELBO's stationary point (module description) and their Monte
    Carlo errors."""
    n = h.shape[0]
    lower = np.tril_indices(h.shape[1])
    outer = (h[:, :, None] * e[:, None, :])[:, lower[0], lower[1]]
    mean, scale = np.abs(h.mean(axis=0)), np.abs(outer.mean(axis=0))
    mean_se, scale_se = h.std(axis=0) / np.sqrt(n), outer.std(axis=0) / np.sqrt(n)
    return {
        "mean_offset_sd": float(mean.max()),
        "scale_offset": float(scale.max()),
        "stationary": bool(
            np.all(mean < STATIONARY + 3 * mean_se) and np.all(scale < STATIONARY + 3 * scale_se)
        ),
    }


def elbo_summary(losses: np.ndarray) -> dict:
    """The ELBO trace's diagnostics (nats): ``elbo`` (the trace, the negated loss per step),
    ``elbo_final`` (mean of the last tenth), ``elbo_drift`` (its fitted change over the last
    quarter of the steps) and ``elbo_noise`` (step-to-step: sd of the residuals from that
    line)."""
    tail = losses[-max(len(losses) // 4, 10) :]
    steps = np.arange(tail.size)
    slope, intercept = np.polyfit(steps, tail, 1)
    return {
        "elbo": -losses,
        "elbo_final": float(-losses[-max(len(losses) // 10, 1) :].mean()),
        "elbo_drift": -float(slope * (tail.size - 1)),
        "elbo_noise": float(np.std(tail - (slope * steps + intercept))),
    }


def fit_svi(
    rng_key,
    model: Model,
    data,
    prior: Prior,
    *,
    init: Posterior,
    num_steps: int = SVI_DEFAULTS["num_steps"],
    num_particles: int = SVI_DEFAULTS["num_particles"],
    learning_rate: float = SVI_DEFAULTS["learning_rate"],
    num_draws: int = SVI_DEFAULTS["num_draws"],
) -> Posterior:
    """The full-rank Gaussian of the exact posterior by SVI, started at (and whitened by) the
    Gaussian ``init`` (FSBM's). See the module's description.

    Returns
    -------
    Posterior
        ``engine="svi"`` with ``mean`` and ``cov``; ``diagnostics``: ``elbo`` (the trace, one
        value per step, nats: the negated loss), ``elbo_final`` (mean of the last tenth),
        ``elbo_drift`` and ``elbo_noise`` (over the last quarter), ``mean_offset_sd`` and
        ``scale_offset`` (the stationarity check), ``psis_khat`` (of the exact posterior
        against this Gaussian, over ``num_draws`` draws), ``num_steps``, ``num_particles``,
        ``learning_rate``, ``seconds``.

    Raises
    ------
    NumericalError
        The log posterior is not finite at ``init``'s mean, the optimisation produced non-finite
        values, or its Gaussian is not at the ELBO's stationary point (the stationarity check:
        run longer or with a larger learning rate).
    """
    require_x64()
    check_model(model, "fit_svi")
    check_key(rng_key, "fit_svi")
    check_svi_options(
        num_steps=num_steps,
        num_particles=num_particles,
        learning_rate=learning_rate,
        num_draws=num_draws,
    )
    check_prior(model, prior)
    check_gaussian(model, init, "the Gaussian SVI starts at (init)")
    data, args, log_density, shift, chol = whitened_log_posterior(model, data, prior, init, "SVI")
    p = model.num_params
    run = program(
        _optimiser, log_density, p, int(num_steps), int(num_particles), float(learning_rate)
    )
    start = time.perf_counter()
    fit_key, draw_key = jax.random.split(rng_key)
    loc, tril, losses, h, e = (np.asarray(v) for v in run(fit_key, args, shift, chol))
    seconds = time.perf_counter() - start
    if not all(np.all(np.isfinite(v)) for v in (loc, tril, losses, h)):
        raise NumericalError("SVI produced non-finite values (the ELBO or the Gaussian's moments)")
    check = _stationarity(h, e)
    if not check["stationary"]:
        raise NumericalError(
            f"SVI did not converge in {num_steps} steps: its Gaussian's mean lies "
            f"{check['mean_offset_sd']:.2g} of its sds from the ELBO's stationary point, its sds "
            f"and correlations up to {check['scale_offset']:.2g} off (accepted: {STATIONARY:g});"
            " run more steps or with a larger learning rate"
        )
    c = np.asarray(chol)
    mean = np.asarray(shift) + c @ loc
    root = c @ tril
    khat = gaussian_khat(draw_key, model, prior, data, mean, root, num_draws)
    return Posterior(
        names=model.names,
        mean=mean,
        cov=root @ root.T,
        engine="svi",
        normalisation=model.normalisation,
        layout=model.layout,
        diagnostics={
            **elbo_summary(losses),
            "mean_offset_sd": check["mean_offset_sd"],
            "scale_offset": check["scale_offset"],
            "psis_khat": float(khat),
            "num_steps": int(num_steps),
            "num_particles": int(num_particles),
            "learning_rate": float(learning_rate),
            "seconds": seconds,
        },
    )
