"""Posterior validation by simulation: does a 95 % bound cover 95 %?

For a fixed measurement design (:class:`~bayesarm.validation.problem.Problem`: the readings of
the calibration measurements of any model, lengths, points or both, and held-out ones) the
suite repeats: draw the parameters ``theta`` from the prior, simulate the measurements from the
model with the CORRECT ("gaussian") likelihood, fit every engine with the likelihood under test,
and record where ``theta`` falls in each engine's posterior and whether new measurements at the
held-out design fall within its predictive bounds. An engine whose posterior is right passes
every check up to Monte Carlo noise (simulation-based calibration, Talts et al. 2018); fitting
with the "paper" normalisation is the misspecified case.

Engines: ``fsbm`` (MLE, then eqs. (19)-(20) expanded there: the paper's method), ``laplace-map``
(the same equations at the posterior mode: the usual Laplace approximation), ``fsbm-marginal``
(FSBM expanded where the noise levels account for the fitted parameters,
:mod:`bayesarm.inference.fsbm`) and ``nuts`` (the exact posterior).

Metrics, per engine (:mod:`~bayesarm.validation.summary`):

- SBC ranks: the number of ``num_rank_draws`` posterior draws below the truth, per parameter.
  Gaussian engines draw independently; NUTS's draws are thinned evenly over all chains. Their
  ECDF minus the uniform CDF is checked against the simultaneous band at level ``1 - 0.05 / p``,
  so that a right engine is flagged for ANY of its p parameters with probability <= 5 %.
- Coverage of central 50/80/90/95 % intervals (Gaussian: ``mean +- z sd``; NUTS: quantiles of the
  draws), with Clopper-Pearson 95 % intervals; per parameter, and pooled over parameters.
- Coverage of the predictive bounds of the new measurements at the held-out design, per kind
  (bayesarm's bounds, eq. (27), noise included): what a user of the arm relies on. Pooled over
  the held-out measurements; its Clopper-Pearson interval counts each simulation as ONE trial
  (conservative: the measurements of one simulation share the parameter error), as does the
  pooled parameter coverage.
- Against NUTS, per simulation: mean error in NUTS sds and sd ratio; PSIS k-hat of each Gaussian
  as a proposal for the exact posterior.

The Gaussian engines run as one vectorised JAX program over all simulations
(:mod:`~bayesarm.validation.gaussian`); NUTS simulations are Dask tasks
(:mod:`~bayesarm.validation.nuts_tasks`).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bayesarm.errors import DataError, check_seed, count, require_x64
from bayesarm.model.likelihood import NORMALISATIONS
from bayesarm.validation.approximations import APPROXIMATION_ENGINES, run_approximations
from bayesarm.validation.gaussian import GAUSSIAN_ENGINES, LEVELS, run_gaussian
from bayesarm.validation.nuts_tasks import run_nuts
from bayesarm.validation.problem import Problem, simulate
from bayesarm.validation.summary import ECDF_POINTS, summarise

__all__ = ["ENGINES", "Validation", "validate"]

ENGINES = ("fsbm", "laplace-map", "fsbm-marginal", "svi", "pathfinder", "flow", "nuts")


@dataclasses.dataclass(frozen=True, eq=False)
class Validation:
    """A validation run: the summary (what validation.json holds) and the per-simulation
    records of every engine (``ranks``, ``inside``, ``coverage_<kind>``, ``mean``, ``sd``...)."""

    problem: Problem
    summary: dict
    records: dict

    @property
    def num_rank_draws(self) -> int:
        return self.summary["num_rank_draws"]

    @property
    def calibrated(self) -> dict[str, bool]:
        return {e: s["calibrated"] for e, s in self.summary["engines"].items()}


#: Copies of every simulation's values and of its rank draws held at once (observed values, the
#: fits' moments, the draws that rank the truth): the basis of the memory check, deliberately
#: generous.
_COPIES = 8


def _available_bytes() -> int | None:
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _check_memory(problem: Problem, num_simulations: int, num_rank_draws: int) -> None:
    """Refuse, before any work, a validation whose simulations cannot fit in memory (they are
    held at once): a clear line instead of a MemoryError minutes in."""
    values = sum(problem.model.num_values(problem.design).values())
    values += sum(problem.model.num_values(problem.held_out).values())
    per_sim = 8 * _COPIES * (values + (num_rank_draws + 1) * len(problem.prior.names))
    need, free = per_sim * num_simulations, _available_bytes()
    if free is not None and need > free:
        most = max(int(free // per_sim), 0)
        raise DataError(
            f"validate: {num_simulations} simulations need about {need / 2**30:.3g} GiB, more "
            f"than the {free / 2**30:.3g} GiB of memory free; run at most ~{most}"
        )


def validate(
    problem: Problem,
    *,
    engines: Sequence[str] = ("fsbm", "laplace-map"),
    num_simulations: int = 200,
    normalisation: str = "gaussian",
    seed: int = 0,
    num_rank_draws: int = 99,
    num_khat_simulations: int = 200,
    num_khat_draws: int = 1000,
    out: str | Path | None = None,
    scheduler: str | None = None,
    num_workers: int = 2,
    num_chains: int = 2,
    num_warmup: int = 500,
    num_samples: int = 500,
    progress: bool = False,
) -> Validation:
    """Simulate ``num_simulations`` datasets of ``problem`` and validate ``engines`` on them.

    Parameters
    ----------
    problem : Problem
        :func:`~bayesarm.validation.problem.load_problem` (``"paper"``, ``"six-dof"``,
        ``"six-dof-tracker"``, a dataset folder) or
        :func:`~bayesarm.validation.problem.problem_from_dataset`.
    engines : sequence of names of :data:`ENGINES`
        ``svi``, ``pathfinder`` and ``flow`` fit each simulation in turn, started at its FSBM
        Gaussian (:mod:`bayesarm.validation.approximations`).
    normalisation : {"gaussian", "paper"}
        The likelihood the engines FIT with; data are always simulated from the Gaussian
        model, so "paper" is the misspecified case.
    num_rank_draws : int
        Posterior draws per simulation for the SBC ranks; ``num_rank_draws + 1`` must be a
        multiple of 20.
    num_khat_simulations, num_khat_draws : int
        PSIS k-hat of the Gaussian engines on the first ``num_khat_simulations`` simulations,
        from ``num_khat_draws`` draws each (0 switches it off).
    out : path, optional
        Required with ``"nuts"``: its per-simulation results go to ``out/tasks`` (resumable).
    scheduler : str, optional
        Address of a running Dask scheduler; by default a LocalCluster of ``num_workers``
        processes is started for the NUTS tasks and closed after.
    num_chains, num_warmup, num_samples : int
        NUTS per simulation.
    """
    require_x64()
    if not isinstance(problem, Problem):
        raise DataError(f"validate takes a validation Problem, got {type(problem).__name__}")
    engines = tuple(dict.fromkeys(engines))
    unknown = [e for e in engines if e not in ENGINES]
    if unknown or not engines:
        raise DataError(f"unknown engine(s) {unknown}: expected some of {', '.join(ENGINES)}")
    if normalisation not in NORMALISATIONS:
        raise DataError(f"unknown likelihood {normalisation!r}: expected {NORMALISATIONS}")
    if "fsbm-marginal" in engines and normalisation != "gaussian":
        raise DataError("fsbm-marginal is defined for the gaussian likelihood normalisation only")
    count(num_simulations, "num_simulations", 2)
    count(num_rank_draws, "num_rank_draws", 1)
    if (num_rank_draws + 1) % ECDF_POINTS:
        raise DataError(
            f"num_rank_draws + 1 must be a multiple of {ECDF_POINTS} (e.g. 99, 199), got "
            f"{num_rank_draws}"
        )
    seed = check_seed(seed)
    _check_memory(problem, int(num_simulations), int(num_rank_draws))
    if "nuts" in engines and out is None:
        raise DataError("validating NUTS needs an output folder (its per-simulation results)")
    if "nuts" in engines and num_chains < 2:
        raise DataError(
            "validating NUTS needs at least 2 chains per simulation (R-hat cannot check one)"
        )
    start = time.perf_counter()
    model = dataclasses.replace(problem.model, normalisation=normalisation)
    indices = np.arange(int(num_simulations))
    sims = simulate(problem, seed, indices)
    records = {}
    khat = (int(num_khat_simulations), int(num_khat_draws))
    approximations = tuple(e for e in APPROXIMATION_ENGINES if e in engines)
    gaussian = tuple(e for e in GAUSSIAN_ENGINES if e in engines)
    if gaussian or approximations:  # the approximations start at FSBM's Gaussians
        gauss = run_gaussian(
            problem, model, seed, indices, sims, num_rank_draws, khat, gaussian or ("fsbm",)
        )
        fsbm = gauss.pop("fits")["fsbm"]
        records.update({e: gauss[e] for e in gaussian})
        records.update(
            run_approximations(
                problem, model, seed, indices, sims, num_rank_draws, khat, approximations, fsbm
            )
        )
    computed = 0
    if "nuts" in engines:
        options = dict(num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples)
        records["nuts"], computed = run_nuts(
            problem,
            model,
            seed,
            indices,
            Path(out) / "tasks",
            options,
            num_rank_draws,
            scheduler,
            num_workers,
            progress,
        )
    names, kinds = problem.prior.names, problem.model.keys
    reference = records.get("nuts")
    summary = {
        "problem": problem.describe(),
        "likelihood_simulated": "gaussian",
        "likelihood_fitted": normalisation,
        "misspecified": normalisation != "gaussian",
        "num_simulations": int(num_simulations),
        "seed": int(seed),
        "num_rank_draws": int(num_rank_draws),
        "levels": list(LEVELS),
        "engines": {
            e: summarise(
                records[e],
                names,
                kinds,
                num_rank_draws,
                reference if e != "nuts" else None,
            )
            for e in engines
        },
        "nuts_tasks_computed": computed,
        "seconds": time.perf_counter() - start,
    }
    return Validation(problem, summary, records)
