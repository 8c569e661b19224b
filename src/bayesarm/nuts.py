"""The exact posterior by NumPyro's NUTS, on the same log-likelihood as every other engine.

The target is ``log p(x) = log_likelihood(x) + log N(x; prior)``: the likelihood of
:mod:`bayesarm.likelihood` and the prior's :class:`numpyro.distributions.MultivariateNormal`,
nothing else. NUTS samples it in whitened coordinates ``x = m + L z`` where ``m`` and ``L L^T``
are the FSBM mean and covariance: an affine change of variables with a constant Jacobian, so the
target is still the exact posterior; but in ``z`` it is close to a standard normal, the mass-matrix
adaptation (which regularises toward ``1e-3 I`` in NumPyro) starts at the right scale, and every
chain starts at the mode. Without it (posterior variances from 2e-8 to 1e-3 on the paper data,
far from the 1e-3 the regularisation pulls toward) NumPyro's default set-up takes 46 leapfrog
steps per iteration where the whitened sampler takes 6.6 (benchmarks/bench_nuts.py).

NUTS is handed the potential ``-log p(m + L z)`` through NumPyro's ``potential_fn`` interface:
on the paper data this samples 1.4x faster than the same density wrapped in a NumPyro model with
``numpyro.factor`` (measured: 5.2 s vs 7.4 s warm for 4 x 2000 iterations). Chains run
vectorised on one device (``chain_method="vectorized"``), one compiled program.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np
import numpyro.distributions as dist
from numpyro.infer import MCMC, NUTS

from bayesarm.errors import DataError, NumericalError, require_x64
from bayesarm.likelihood import LengthModel, log_likelihood
from bayesarm.posterior import Posterior
from bayesarm.priors import Prior

__all__ = ["fit_nuts", "posterior_log_density_fn", "sample_nuts"]

_EXTRA_FIELDS = ("diverging", "num_steps", "energy", "potential_energy", "accept_prob")


@functools.lru_cache(maxsize=16)
def posterior_log_density_fn(model: LengthModel, prior: Prior) -> Callable:
    """``(x, data) -> log p(data | x) + log p(x)``, the unnormalised log posterior of a length
    model (the same function object for the same model and prior, so compiled samplers are
    reused)."""
    arm, normalisation = model.arm, model.normalisation
    prior_dist = dist.MultivariateNormal(jnp.asarray(prior.mean), jnp.asarray(prior.cov))

    def log_density(x, data):
        return log_likelihood(x, arm, data, normalisation) + prior_dist.log_prob(x)

    return log_density


_POTENTIALS: dict = {}


def _potential_fn(log_density_fn, data, shift, chol):
    """``z -> -log p(shift + chol z)``, one function object per inputs: NumPyro (through jax.jit)
    reuses its compiled sampler when it sees the same potential again (e.g. a second seed)."""
    key = (log_density_fn, id(data), np.asarray(shift).tobytes(), np.asarray(chol).tobytes())
    if key not in _POTENTIALS:
        if len(_POTENTIALS) >= 16:
            _POTENTIALS.pop(next(iter(_POTENTIALS)))

        def potential_fn(params):
            return -log_density_fn(shift + chol @ params["z"], data)

        _POTENTIALS[key] = (potential_fn, data)
    return _POTENTIALS[key][0]


def sample_nuts(
    rng_key,
    log_density_fn: Callable,
    data,
    names: tuple[str, ...],
    *,
    shift,
    chol,
    num_chains: int = 4,
    num_warmup: int = 1000,
    num_samples: int = 1000,
    dense_mass: bool = True,
    target_accept_prob: float = 0.8,
    max_tree_depth: int = 10,
    progress_bar: bool = False,
    engine: str = "nuts",
) -> Posterior:
    """NUTS on ``log_density_fn(x, data)`` in coordinates ``x = shift + chol @ z``.

    Parameters
    ----------
    rng_key : jax PRNG key
    log_density_fn : callable
        ``(x, data) -> scalar`` unnormalised log posterior, JAX-traceable.
    data : pytree
        Passed through to ``log_density_fn``.
    names : tuple of str
        Parameter names of ``x``.
    shift, chol : (p,), (p, p)
        Whitening: a point near the mode and a lower-triangular factor of a covariance near the
        posterior's (FSBM's). Chains start at ``shift``.
    num_chains, num_warmup, num_samples, dense_mass, target_accept_prob, max_tree_depth
        NUTS settings (numpyro's meaning).

    Returns
    -------
    Posterior
        ``engine="nuts"`` with ``draws`` (num_chains, num_samples, p) in ``x`` coordinates, and
        per-draw sampler statistics in ``diagnostics["sample_stats"]`` (diverging, num_steps,
        tree_depth, energy, accept_prob, each (num_chains, num_samples)), plus ``seconds``.

    Raises
    ------
    NumericalError
        If the log density is not finite at the start or the draws contain non-finite values.
    """
    require_x64()
    shift = jnp.asarray(shift, dtype=jnp.float64)
    chol = jnp.asarray(chol, dtype=jnp.float64)
    p = shift.shape[0]
    if chol.shape != (p, p) or len(names) != p:
        raise DataError(f"shift {shift.shape}, chol {chol.shape} and {len(names)} names disagree")
    for label, value in (
        ("num_chains", num_chains),
        ("num_warmup", num_warmup),
        ("num_samples", num_samples),
    ):
        if int(value) != value or value < (1 if label != "num_warmup" else 0):
            raise DataError(f"NUTS: {label} must be a positive integer, got {value}")
    start_density = float(log_density_fn(shift, data))
    if not np.isfinite(start_density):
        raise NumericalError(f"NUTS: the log density is {start_density} at the starting point")

    potential_fn = _potential_fn(log_density_fn, data, shift, chol)
    kernel = NUTS(
        potential_fn=potential_fn,
        dense_mass=dense_mass,
        target_accept_prob=target_accept_prob,
        max_tree_depth=max_tree_depth,
    )
    mcmc = MCMC(
        kernel,
        num_warmup=int(num_warmup),
        num_samples=int(num_samples),
        num_chains=int(num_chains),
        chain_method="vectorized",
        progress_bar=progress_bar,
    )
    start = time.perf_counter()
    try:
        mcmc.run(
            rng_key, init_params={"z": jnp.zeros((int(num_chains), p))}, extra_fields=_EXTRA_FIELDS
        )
    except RuntimeError as err:  # numpyro: "Cannot find valid initial parameters"
        raise NumericalError(f"NUTS failed to start: {err}") from None
    z = np.asarray(mcmc.get_samples(group_by_chain=True)["z"])
    seconds = time.perf_counter() - start
    draws = np.asarray(shift) + np.einsum("ij,cdj->cdi", np.asarray(chol), z)
    if not np.all(np.isfinite(draws)):
        raise NumericalError("NUTS produced non-finite draws")
    extra = {k: np.asarray(v) for k, v in mcmc.get_extra_fields(group_by_chain=True).items()}
    num_steps = extra["num_steps"].astype(int)
    stats = {
        "diverging": extra["diverging"].astype(bool),
        "num_steps": num_steps,
        "tree_depth": np.ceil(np.log2(num_steps + 1)).astype(int),
        "energy": extra["energy"],
        "accept_prob": extra["accept_prob"],
        "lp": -extra["potential_energy"],
    }
    return Posterior(
        names=tuple(names),
        mean=draws.reshape(-1, p).mean(axis=0),
        draws=draws,
        engine=engine,
        diagnostics={
            "sample_stats": stats,
            "num_chains": int(num_chains),
            "num_warmup": int(num_warmup),
            "num_samples": int(num_samples),
            "dense_mass": bool(dense_mass),
            "max_tree_depth": int(max_tree_depth),
            "target_accept_prob": float(target_accept_prob),
            "seconds": seconds,
        },
    )


def fit_nuts(
    rng_key,
    model: LengthModel,
    prior: Prior,
    *,
    fsbm: Posterior,
    **nuts_options,
) -> Posterior:
    """NUTS on the posterior of a length model, whitened by (and started at) the FSBM result.

    ``nuts_options`` go to :func:`sample_nuts` (``num_chains``, ``num_warmup``, ``num_samples``,
    ``dense_mass``, ``progress_bar``, ...). The posterior targeted is exact whatever ``fsbm`` is;
    a poor ``fsbm`` only makes sampling slower.
    """
    if prior.names != model.names or fsbm.names != model.names:
        raise DataError(f"prior/FSBM parameters differ from the model's {model.names}")
    if fsbm.cov is None:
        raise DataError("fit_nuts needs a Gaussian (mean and covariance) to whiten by, e.g. FSBM")
    result = sample_nuts(
        rng_key,
        posterior_log_density_fn(model, prior),
        model.data,
        model.names,
        shift=fsbm.mean,
        chol=np.linalg.cholesky(fsbm.cov),
        **nuts_options,
    )
    return dataclasses.replace(result, normalisation=model.normalisation)
