"""The validation suite's optimisation-based engines, ``svi`` (NumPyro's SVI, a full-rank
Gaussian: :func:`bayesarm.inference.svi.fit_svi`), ``pathfinder`` (BlackJAX's:
:func:`bayesarm.inference.pathfinder.fit_pathfinder`) and ``flow`` (SVI of a normalising flow:
:func:`bayesarm.inference.flow.fit_flow`): one fit per simulation, each started at that
simulation's FSBM Gaussian (the prior's where FSBM failed), as ``bayesarm compare`` starts
them. The Gaussians are then scored exactly as the vectorised engines' are
(:func:`bayesarm.validation.gaussian.gaussian_records`: SBC ranks, intervals, held-out coverage,
PSIS k-hat); the flow's draws as NUTS's are (:func:`~bayesarm.validation.nuts_tasks.
draws_summary`: ranks among its draws, its quantile intervals, predictions from its draws), its
k-hat its own (over its draws, by its density). A fit its engine refuses (SVI not at the ELBO's
stationary point, no Pathfinder path with a finite ELBO, a flow with non-finite values) counts
as a failure, as a failed FSBM does.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.errors import NumericalError
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior
from bayesarm.validation.gaussian import LEVELS, gaussian_records, rank_keys
from bayesarm.validation.nuts_tasks import draws_summary
from bayesarm.validation.problem import Problem

__all__ = ["APPROXIMATION_ENGINES", "run_approximations"]

#: In this order (their rank draws are salted after the vectorised engines').
APPROXIMATION_ENGINES = ("svi", "pathfinder", "flow")


def _fitter(engine: str):
    if engine == "svi":
        from bayesarm.inference.svi import fit_svi

        return fit_svi
    if engine == "flow":
        from bayesarm.inference.flow import fit_flow

        return fit_flow
    from bayesarm.inference.pathfinder import fit_pathfinder

    return fit_pathfinder


def _each_fit(problem: Problem, model: Model, engine: str, observed, start, keys):
    """``(i, posterior or None)`` of every simulation ``i``, ``engine`` started at its FSBM
    Gaussian (the prior's where FSBM failed); None where the engine refused the fit."""
    fit = _fitter(engine)
    start_mean, start_cov, start_ok = start
    for i in range(len(keys)):
        one = jax.tree_util.tree_map(lambda a, i=i: a[i], observed)
        data = model.with_observed(problem.design, one)
        m, c = (start_mean[i], start_cov[i]) if start_ok[i] else (problem.prior.mean,
                                                                  problem.prior.cov)  # fmt: skip
        init = Posterior(names=model.names, mean=m, cov=c, engine="fsbm", layout=model.layout)
        try:
            post = fit(jnp.asarray(keys[i]), model, data, problem.prior, init=init)
        except NumericalError:
            post = None
        yield i, post


def _fits(problem: Problem, model: Model, engine: str, observed, start, keys) -> tuple:
    num = len(keys)
    p = model.num_params
    mean, cov, ok = np.zeros((num, p)), np.zeros((num, p, p)), np.zeros(num, dtype=bool)
    mean[:], cov[:] = problem.prior.mean, problem.prior.cov
    for i, post in _each_fit(problem, model, engine, observed, start, keys):
        if post is not None:
            mean[i], cov[i], ok[i] = post.mean, post.cov, True
    return mean, cov, ok


def _draws_records(problem, model, indices, sims, num_rank_draws, start, keys) -> dict:
    """The flow's records, one row per simulation, from its draws (module description)."""
    theta, observed, held = sims
    num, p, levels = len(indices), model.num_params, len(LEVELS)
    rows = [None] * num
    khats = np.full(num, np.nan)
    for i, post in _each_fit(problem, model, "flow", observed, start, keys):
        if post is None:
            continue
        one = jax.tree_util.tree_map(lambda a, i=i: a[i], held)
        held_data = model.with_observed(problem.held_out, one)
        rows[i] = draws_summary(model, post, theta[i], held_data, num_rank_draws)
        khats[i] = post.diagnostics["psis_khat"]
    ok = np.array([r is not None for r in rows])
    failed = {
        "mean": np.full(p, np.nan),
        "sd": np.full(p, np.nan),
        "ranks": np.zeros(p, int),
        "inside": np.zeros((levels, p), bool),
        **{f"coverage_{kind}": np.full(levels, np.nan) for kind in problem.model.keys},
    }
    rows = [r if r is not None else failed for r in rows]
    return {
        "index": np.asarray(indices),
        "ok": ok,
        "theta": theta,
        **{key: np.stack([r[key] for r in rows]) for key in failed},
        "khat": khats,
        "seconds": 0.0,
    }


def run_approximations(
    problem, model, seed, indices, sims, num_rank_draws, khat, engines, start
) -> dict:
    """Records of ``engines`` (of :data:`APPROXIMATION_ENGINES`), one row per simulation;
    ``start``: FSBM's ``(mean, cov, ok)`` per simulation."""
    _, observed, _ = sims
    records = {}
    for salt, engine in enumerate(APPROXIMATION_ENGINES, start=10):
        if engine not in engines:
            continue
        t0 = time.perf_counter()
        keys = rank_keys(seed, indices, salt + 1000)
        if engine == "flow":
            records[engine] = _draws_records(
                problem, model, indices, sims, num_rank_draws, start, keys
            )
            seconds = time.perf_counter() - t0
        else:
            fit = _fits(problem, model, engine, observed, start, keys)
            seconds = time.perf_counter() - t0
            records[engine] = gaussian_records(
                problem, model, seed, indices, sims, num_rank_draws, khat, salt, fit
            )
        records[engine]["seconds"] += seconds
        records[engine]["seconds_fit"] = seconds
    return records
