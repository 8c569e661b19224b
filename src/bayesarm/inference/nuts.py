"""The exact posterior by NumPyro's NUTS, on the same log-likelihood as every other engine.

The target is ``log p(x) = log_likelihood(x) + log N(x; prior)``: the likelihood of
:mod:`bayesarm.model.likelihood` and the prior's :class:`numpyro.distributions.MultivariateNormal`,
nothing else. NUTS samples it in whitened coordinates ``x = m + L z`` where ``m`` and ``L L^T``
are the FSBM mean and covariance: an affine change of variables with a constant Jacobian, so the
target is still the exact posterior; but in ``z`` it is close to a standard normal, the mass-matrix
adaptation (which regularises toward ``1e-3 I`` in NumPyro) starts at the right scale, and every
chain starts at the mode. Without it (posterior variances from 2e-8 to 1e-3 on the paper data,
far from the 1e-3 the regularisation pulls toward) NumPyro's default set-up takes several times
more leapfrog steps per iteration (benchmarks/bench_nuts.py measures both).

NUTS is NumPyro's own kernel through its functional interface (:func:`numpyro.infer.hmc.hmc`
with ``potential_fn_gen``): warm-up and sampling are one compiled program per arm, likelihood,
prior and run shape, whose arguments are the data, the whitening and the key; chains are
vectorised with ``vmap``. A second dataset of the same shape (another seed, another simulation of
the validation suite) compiles nothing, where :class:`numpyro.infer.MCMC` re-initialises on
every run (benchmarks/bench_nuts.py measures both).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from numpyro.infer.hmc import hmc

from bayesarm.compilation import MANY, model_form, program
from bayesarm.errors import (
    DataError,
    NumericalError,
    as_float64,
    between,
    count,
    label_list,
    require_x64,
)
from bayesarm.inference.fsbm import check_gaussian, check_prior
from bayesarm.inference.posterior_density import LeftOut, LogPosterior, leave_out_weights
from bayesarm.model.model import Model, check_model, compiled
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = [
    "fit_nuts",
    "prior_only",
    "sample_nuts",
]


@dataclasses.dataclass(frozen=True)
class _Informed:
    """``(x_sub, (args, x_held)) -> log posterior`` at ``x_held`` with the parameters at
    ``index`` set to ``x_sub``: the target over the parameters the data inform (the others'
    posterior is their prior, drawn exactly: :func:`prior_only`)."""

    log_density: LogPosterior
    index: tuple[int, ...]

    def __call__(self, x, args):
        inner, held = args
        return self.log_density(held.at[jnp.asarray(self.index)].set(x), inner)


def prior_only(model: Model, data, prior: Prior, point) -> np.ndarray:
    """(p,) bool: parameters the data do not touch (the log-likelihood's gradient and Hessian
    rows exactly zero at ``point``, e.g. the effects of a session without calibration data)
    and the prior holds independent of the others: their posterior is exactly their prior."""
    g, h = (np.asarray(v) for v in compiled(model).grad_hessian(jnp.asarray(point), data))
    cov = np.asarray(prior.cov)
    alone = np.all((cov - np.diag(np.diag(cov))) == 0.0, axis=1)
    return alone & (g == 0.0) & np.all(h == 0.0, axis=1)


def _chains(
    log_density_fn: Callable,
    num_params: int,
    num_chains: int,
    num_warmup: int,
    num_samples: int,
    dense_mass: bool,
    target_accept_prob: float,
    max_tree_depth: int,
) -> Callable:
    """``(key, data, shift, chol) -> per-draw states`` (chains first): NUTS in ``x = shift +
    chol z``, started at ``z = 0``, with NumPyro's window adaptation of step size and mass
    matrix during warm-up; compiled once per arguments of this function (:func:`_sampler`)."""

    def potential_fn_gen(data, shift, chol):
        return lambda z: -log_density_fn(shift + chol @ z, data)

    init_kernel, sample_kernel = hmc(potential_fn_gen=potential_fn_gen, algo="NUTS")

    def chain(key, data, shift, chol):
        args = (data, shift, chol)
        state = init_kernel(
            jnp.zeros(num_params),
            num_warmup,
            dense_mass=dense_mass,
            target_accept_prob=target_accept_prob,
            max_tree_depth=max_tree_depth,
            model_args=args,
            rng_key=key,
        )

        def step(state, _):
            state = sample_kernel(state, model_args=args)
            stats = (
                state.z,
                state.diverging,
                state.num_steps,
                state.energy,
                state.potential_energy,
                state.accept_prob,
                state.adapt_state.step_size,
            )
            return state, stats

        state, _ = lax.scan(step, state, None, length=num_warmup)
        return lax.scan(step, state, None, length=num_samples)[1]

    def run(key, data, shift, chol):
        keys = jax.random.split(key, num_chains)
        return jax.vmap(chain, in_axes=(0, None, None, None))(keys, data, shift, chol)

    return run


def _sampler(log_density_fn: Callable, *options) -> Callable:
    return program(_chains, log_density_fn, *options)


#: The least value of each integer NUTS option.
_COUNTS = {"num_chains": 1, "num_warmup": 0, "num_samples": 1, "max_tree_depth": 1}


def check_nuts_options(**options) -> None:
    """Refuse (DataError) NUTS options of the wrong type or range: the counts (integers, not
    booleans), ``dense_mass`` (a boolean or "auto") and ``target_accept_prob`` in (0, 1)."""
    for name, value in options.items():
        if name in _COUNTS:
            count(value, f"NUTS: {name}", _COUNTS[name])
        elif name == "dense_mass":
            if not (isinstance(value, bool | np.bool_) or value == "auto"):
                raise DataError(f"NUTS: dense_mass must be True, False or 'auto', got {value!r}")
        elif name == "target_accept_prob":
            between(value, "NUTS: target_accept_prob", 0.0, 1.0)
        else:
            raise DataError(f"NUTS: unknown option {name!r}")


#: ``dense_mass="auto"`` adapts a dense mass matrix where the warmup has at least this many
#: draws per parameter, a diagonal one otherwise: the chains already run in coordinates
#: whitened by FSBM's covariance, and a dense estimate from too few draws (NumPyro's last
#: adaptation window is half the warmup) is noisy or near-singular. Measured: 51 parameters, 150
#: warmup draws (2.9 per parameter), 584 s dense against 57 s diagonal, the dense run's steps at
#: the tree-depth limit (2026-12-18); pr2-mocap, 87 parameters, 1000 warmup draws (11.5), 13.0
#: leapfrog steps per draw dense against 7.0 diagonal, 4.3x the sampling time, the same ESS and
#: R-hat (2026-12-24); a UR5e with an unknown marker, 27 parameters, 500 warmup draws (18.5),
#: failed its diagnostics diagonal and passes dense (a threshold of 20 made it diagonal).
DENSE_DRAWS_PER_PARAMETER = 15


def resolve_dense_mass(dense_mass, num_params: int, num_warmup: int) -> bool:
    """The mass matrix ``dense_mass`` asks for: itself, or for "auto" dense where
    ``num_warmup >= DENSE_DRAWS_PER_PARAMETER * num_params``."""
    if dense_mass == "auto":
        return num_warmup >= DENSE_DRAWS_PER_PARAMETER * num_params
    return bool(dense_mass)


def check_key(rng_key, what: str) -> None:
    """Refuse anything but a JAX PRNG key (``jax.random.PRNGKey(seed)`` or ``jax.random.key``)."""
    ok = isinstance(rng_key, jax.Array) and (
        jnp.issubdtype(rng_key.dtype, jax.dtypes.prng_key)
        or (rng_key.dtype == jnp.uint32 and rng_key.shape == (2,))
    )
    if not ok:
        raise DataError(
            f"{what}: rng_key must be a JAX PRNG key (jax.random.PRNGKey(seed)), got "
            f"{type(rng_key).__name__}"
        )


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
    dense_mass: bool | str = "auto",
    target_accept_prob: float = 0.8,
    max_tree_depth: int = 10,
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
        NUTS settings (numpyro's meaning); ``dense_mass="auto"`` (the default): dense where the
        warmup has :data:`DENSE_DRAWS_PER_PARAMETER` draws per parameter
        (:func:`resolve_dense_mass`).

    Returns
    -------
    Posterior
        ``engine="nuts"`` with ``draws`` (num_chains, num_samples, p) in ``x`` coordinates, and
        per-draw sampler statistics in ``diagnostics["sample_stats"]`` (diverging, num_steps,
        tree_depth, energy, accept_prob, lp, step_size (in z), each (num_chains, num_samples)), plus
        ``seconds``.

    Raises
    ------
    NumericalError
        If the log density is not finite at the start or the draws contain non-finite values.
    """
    require_x64()
    if not callable(log_density_fn):
        raise DataError(f"NUTS: log_density_fn must be a function, got {log_density_fn!r:.80}")
    names = label_list(names, "NUTS: names")
    shift = jnp.asarray(as_float64(shift, "NUTS: shift"))
    chol = jnp.asarray(as_float64(chol, "NUTS: chol"))
    p = shift.shape[0] if shift.ndim == 1 else -1
    if chol.shape != (p, p) or len(names) != p:
        raise DataError(f"shift {shift.shape}, chol {chol.shape} and {len(names)} names disagree")
    check_nuts_options(
        num_chains=num_chains,
        num_warmup=num_warmup,
        num_samples=num_samples,
        dense_mass=dense_mass,
        target_accept_prob=target_accept_prob,
        max_tree_depth=max_tree_depth,
    )
    check_key(rng_key, "NUTS")
    dense_mass = resolve_dense_mass(dense_mass, p, int(num_warmup))
    start_density = float(log_density_fn(shift, data))
    if not np.isfinite(start_density):
        raise NumericalError(f"NUTS: the log density is {start_density} at the starting point")

    run = _sampler(
        log_density_fn,
        p,
        int(num_chains),
        int(num_warmup),
        int(num_samples),
        bool(dense_mass),
        float(target_accept_prob),
        int(max_tree_depth),
    )
    start = time.perf_counter()
    z, diverging, num_steps, energy, potential, accept, step_size = (
        np.asarray(v) for v in run(rng_key, data, shift, chol)
    )
    seconds = time.perf_counter() - start
    draws = np.asarray(shift) + np.einsum("ij,cdj->cdi", np.asarray(chol), z)
    if not np.all(np.isfinite(draws)):
        raise NumericalError("NUTS produced non-finite draws")
    num_steps = num_steps.astype(int)
    stats = {
        "diverging": diverging.astype(bool),
        "num_steps": num_steps,
        "tree_depth": np.ceil(np.log2(num_steps + 1)).astype(int),
        "energy": energy,
        "accept_prob": accept,
        "lp": -potential,
        "step_size": step_size,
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
    model: Model,
    data,
    prior: Prior,
    *,
    fsbm: Posterior,
    leave_out: dict | None = None,
    **nuts_options,
) -> Posterior:
    """NUTS on the posterior of a model's data, whitened by (and started at) a Gaussian near it
    (the FSBM result).

    ``nuts_options`` go to :func:`sample_nuts` (``num_chains``, ``num_warmup``, ``num_samples``,
    ``dense_mass``, ...). The posterior targeted is exact whatever ``fsbm`` is; a poor ``fsbm``
    only makes sampling slower. The sampler runs the model with its kinematics unrolled
    (:mod:`bayesarm.compilation`: a sampler evaluates it many times). Parameters whose
    posterior is exactly their prior (:func:`prior_only`: a held-out session's effects) are
    drawn from it, independently, and NUTS samples the others (``diagnostics["prior_only"]``
    names them).

    ``leave_out`` (``{kind: weights}``, each shaped as that kind's pointwise log-likelihood of
    one point, values stacked per component): the posterior of the data without the values
    weighted 1 (an exact leave-one-group-out refit; :func:`bayesarm.compare_models` runs it
    where PSIS-LOO cannot estimate a group). Parameters are judged prior-only on all the data.
    """
    check_model(model, "fit_nuts")
    check_key(rng_key, "fit_nuts")
    check_nuts_options(**nuts_options)
    check_prior(model, prior)
    check_gaussian(model, fsbm, "the Gaussian NUTS whitens by (fsbm)")
    data = model.check_data(data)
    args = (data, jnp.asarray(prior.mean), jnp.asarray(np.linalg.cholesky(prior.cov)))
    log_density = LogPosterior(model_form(model, MANY))
    if leave_out is not None:
        log_density = LeftOut(log_density)
        args = (args, leave_out_weights(model, data, fsbm.mean, leave_out))
    exact = prior_only(model, data, prior, fsbm.mean)
    if not exact.any():
        result = sample_nuts(
            rng_key,
            log_density,
            args,
            model.names,
            shift=fsbm.mean,
            chol=np.linalg.cholesky(fsbm.cov),
            **nuts_options,
        )
        return dataclasses.replace(result, normalisation=model.normalisation, layout=model.layout)
    idx = np.flatnonzero(~exact)
    result = sample_nuts(
        rng_key,
        _Informed(log_density, tuple(int(i) for i in idx)),
        (args, jnp.asarray(prior.mean)),
        tuple(model.names[i] for i in idx),
        shift=fsbm.mean[idx],
        chol=np.linalg.cholesky(fsbm.cov[np.ix_(idx, idx)]),
        **nuts_options,
    )
    chains, num = result.draws.shape[:2]
    draws = np.empty((chains, num, model.num_params))
    draws[..., idx] = result.draws
    rest = np.flatnonzero(exact)
    normal = np.asarray(jax.random.normal(jax.random.fold_in(rng_key, 1), (chains, num, rest.size)))
    draws[..., rest] = prior.mean[rest] + np.sqrt(np.diag(prior.cov))[rest] * normal
    return Posterior(
        names=model.names,
        mean=draws.reshape(-1, model.num_params).mean(axis=0),
        draws=draws,
        engine=result.engine,
        normalisation=model.normalisation,
        layout=model.layout,
        diagnostics={**result.diagnostics, "prior_only": [model.names[i] for i in rest]},
    )
