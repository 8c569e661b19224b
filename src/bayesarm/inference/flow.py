"""Variational inference beyond a Gaussian: a normalising flow fitted to the exact posterior by
NumPyro's SVI.

The same target as :mod:`bayesarm.inference.svi` (the exact log posterior NUTS samples, in the
coordinates ``x = m + L z`` whitened by FSBM's mean and covariance), the guide NumPyro's
:class:`~numpyro.infer.autoguide.AutoIAFNormal`: a standard normal in ``z`` pushed through
``num_flows`` inverse autoregressive flows (Kingma et al. 2016), each an affine map whose shift
and log scale of every coordinate are a masked network (MADE) of the coordinates before it, their
order reversed between flows. Its base is FSBM's Gaussian, so the flow only has to learn where
the exact posterior departs from it: skew, a banana of a noise level against the kinematics, a
heavier tail. Fitted by maximising the ELBO (Adam, the step size decaying tenfold per
``num_steps / 2``), then ``num_draws`` draws of it with their exact density under the flow.

Its diagnostics, as :func:`~bayesarm.inference.svi.fit_svi`'s: the ELBO trace and its drift and
noise over the last quarter, and PSIS's Pareto k-hat of the exact posterior against the flow
over its own draws (importance weights ``p(x) / q(x)``, ``q`` the flow's density, exact: the
flow is invertible by construction). Above 0.7 the flow does not stand in for the posterior
either; unlike the Gaussians, a flow that passes it can represent a non-Gaussian posterior. The
result is a :class:`~bayesarm.model.posterior.Posterior` of draws (one chain), as NUTS's is, so
its predictions come from the draws.

One compiled program per model, run shape and options (:mod:`bayesarm.compilation`).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from numpyro.infer.autoguide import AutoIAFNormal
from numpyro.infer.initialization import init_to_value

from bayesarm.compilation import program
from bayesarm.errors import DataError, NumericalError, count, require_x64
from bayesarm.inference.fsbm import check_gaussian, check_prior
from bayesarm.inference.nuts import check_key
from bayesarm.inference.posterior_density import khat_from_log_weights, whitened_log_posterior
from bayesarm.inference.svi import check_svi_options, elbo_summary, variational, whitened_target
from bayesarm.model.model import Model, check_model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = ["FLOW_DEFAULTS", "fit_flow"]

#: The defaults of :func:`fit_flow`'s options (the hidden layers: two of ``max(2 p, 16)`` units).
FLOW_DEFAULTS = {
    "num_steps": 3000,
    "num_particles": 4,
    "learning_rate": 0.005,
    "num_draws": 4000,
    "num_flows": 2,
}


def _optimiser(
    log_density: Callable,
    num_params: int,
    num_steps: int,
    num_particles: int,
    rate: float,
    num_flows: int,
    num_draws: int,
) -> Callable:
    """``(key, args, shift, chol) -> (losses, z, log_q, log_p)``: the flow fitted in ``z``, then
    ``num_draws`` of its draws with their log densities under the flow and the exact posterior
    (up to constants); compiled once per arguments of this function."""
    target = whitened_target(log_density, num_params)
    width = max(2 * num_params, 16)
    guide = AutoIAFNormal(
        target,
        init_loc_fn=init_to_value(values={"z": jnp.zeros(num_params)}),
        num_flows=num_flows,
        hidden_dims=[width, width],
    )
    svi = variational(target, guide, num_steps, num_particles, rate)

    def run(key, args, shift, chol):
        fit_key, draw_key = jax.random.split(key)
        state = svi.init(fit_key, args, shift, chol)
        state, losses = lax.scan(
            lambda s, _: svi.update(s, args, shift, chol), state, None, length=num_steps
        )
        flow = guide.get_posterior(svi.get_params(state))
        z, intermediates = flow.sample_with_intermediates(draw_key, (num_draws,))
        log_q = flow.log_prob(z, intermediates)
        log_p = jax.vmap(lambda v: log_density(shift + chol @ v, args))(z)
        return losses, z, log_q, log_p

    return run


def check_flow_options(**options) -> None:
    """Refuse (DataError) flow options of the wrong type or range."""
    if "num_flows" in options:
        count(options.pop("num_flows"), "flow: num_flows", 1)
    unknown = [name for name in options if name not in FLOW_DEFAULTS]
    if unknown:
        raise DataError(
            f"flow: unknown option {unknown[0]!r}: expected one of {', '.join(FLOW_DEFAULTS)}"
        )
    check_svi_options(**options)


def fit_flow(
    rng_key,
    model: Model,
    data,
    prior: Prior,
    *,
    init: Posterior,
    num_steps: int = FLOW_DEFAULTS["num_steps"],
    num_particles: int = FLOW_DEFAULTS["num_particles"],
    learning_rate: float = FLOW_DEFAULTS["learning_rate"],
    num_draws: int = FLOW_DEFAULTS["num_draws"],
    num_flows: int = FLOW_DEFAULTS["num_flows"],
) -> Posterior:
    """A normalising flow (inverse autoregressive) fitted to the exact posterior by SVI, its base
    the Gaussian ``init`` (FSBM's). See the module's description.

    Returns
    -------
    Posterior
        ``engine="flow"`` with ``draws`` (1, num_draws, p) and their ``mean`` and ``cov``;
        ``diagnostics``: ``elbo`` (the trace, nats), ``elbo_final`` (mean of the last tenth),
        ``elbo_drift`` and ``elbo_noise`` (over the last quarter), ``psis_khat`` (of the exact
        posterior against the flow over its draws), ``num_steps``, ``num_particles``,
        ``learning_rate``, ``num_flows``, ``seconds``.

    Raises
    ------
    NumericalError
        The log posterior is not finite at ``init``'s mean, or the fit or its draws produced
        non-finite values.
    """
    require_x64()
    check_model(model, "fit_flow")
    check_key(rng_key, "fit_flow")
    check_flow_options(
        num_steps=num_steps,
        num_particles=num_particles,
        learning_rate=learning_rate,
        num_draws=num_draws,
        num_flows=num_flows,
    )
    if model.num_params < 2:
        raise DataError("fit_flow: a flow needs at least 2 parameters; use fit_svi")
    check_prior(model, prior)
    check_gaussian(model, init, "the Gaussian the flow starts from (init)")
    data, args, log_density, shift, chol = whitened_log_posterior(
        model, data, prior, init, "the flow"
    )
    run = program(
        _optimiser,
        log_density,
        model.num_params,
        int(num_steps),
        int(num_particles),
        float(learning_rate),
        int(num_flows),
        int(num_draws),
    )
    start = time.perf_counter()
    losses, z, log_q, log_p = (np.asarray(v) for v in run(rng_key, args, shift, chol))
    seconds = time.perf_counter() - start
    if not all(np.all(np.isfinite(v)) for v in (losses, z, log_q, log_p)):
        raise NumericalError(
            "the flow produced non-finite values (its ELBO, its draws or their densities): "
            "try a smaller learning rate"
        )
    x = np.asarray(shift) + z @ np.asarray(chol).T
    return Posterior(
        names=model.names,
        mean=x.mean(axis=0),
        cov=np.cov(x, rowvar=False),
        draws=x[None],
        engine="flow",
        normalisation=model.normalisation,
        layout=model.layout,
        diagnostics={
            **elbo_summary(losses),
            "psis_khat": float(khat_from_log_weights(log_p - log_q)),
            "num_steps": int(num_steps),
            "num_particles": int(num_particles),
            "learning_rate": float(learning_rate),
            "num_flows": int(num_flows),
            "seconds": seconds,
        },
    )
