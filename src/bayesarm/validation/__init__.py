"""Posterior validation by simulation (SBC, coverage) for any model: the problem and its
simulation (:mod:`~bayesarm.validation.problem`), the vectorised Gaussian engines
(:mod:`~bayesarm.validation.gaussian`), NUTS as resumable Dask tasks
(:mod:`~bayesarm.validation.nuts_tasks`), the summaries (:mod:`~bayesarm.validation.summary`)
and the run (:mod:`~bayesarm.validation.suite`)."""

from bayesarm.validation.gaussian import GAUSSIAN_ENGINES, LEVELS
from bayesarm.validation.problem import (
    PLACEMENT_SD,
    Problem,
    load_problem,
    problem_from_dataset,
    simulate,
)
from bayesarm.validation.suite import ENGINES, Validation, validate
from bayesarm.validation.summary import ECDF_POINTS, clopper_pearson, rank_ecdf

__all__ = [
    "ECDF_POINTS",
    "ENGINES",
    "GAUSSIAN_ENGINES",
    "LEVELS",
    "PLACEMENT_SD",
    "Problem",
    "Validation",
    "clopper_pearson",
    "load_problem",
    "problem_from_dataset",
    "rank_ecdf",
    "simulate",
    "validate",
]
