"""Figures (matplotlib ``Figure`` objects, no pyplot state), axes labelled with units: of
predicted measurements (:mod:`~bayesarm.plots.measurements`), of beliefs
(:mod:`~bayesarm.plots.posteriors`) and of validation runs (:mod:`~bayesarm.plots.validation`)."""

from bayesarm.plots.measurements import (
    plot_coverage,
    plot_errors,
    plot_errors_with_bounds,
    plot_length_bounds,
    plot_sd_components,
)
from bayesarm.plots.posteriors import (
    plot_correlations,
    plot_marginals,
    plot_pairs,
    plot_trace_rank,
)
from bayesarm.plots.validation import plot_khat, plot_rank_ecdf, plot_validation_coverage

__all__ = [
    "plot_correlations",
    "plot_coverage",
    "plot_errors",
    "plot_errors_with_bounds",
    "plot_khat",
    "plot_length_bounds",
    "plot_marginals",
    "plot_pairs",
    "plot_rank_ecdf",
    "plot_sd_components",
    "plot_trace_rank",
    "plot_validation_coverage",
]
