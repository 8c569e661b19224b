"""Figure of a designed experiment: the region's predicted bound against the number of
measurements, the greedy design against random ones."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_design"]


def plot_design(region_sd, random, *, k: float, unit: str, title: str) -> Figure:
    """``k`` x the region's mean parameter-driven sd (``region_sd`` (K,), ``random`` (N, K),
    in m; shown in mm) after each pick of the design, and the random designs' median with
    their 5-95 % range."""
    region_sd, random = np.asarray(region_sd) * 1e3, np.asarray(random) * 1e3
    size = np.arange(1, len(region_sd) + 1)
    fig = Figure(figsize=(6.4, 4.0), layout="constrained")
    ax = fig.subplots()
    if len(random):
        lo, mid, hi = np.percentile(random, [5, 50, 95], axis=0)
        ax.fill_between(size, k * lo, k * hi, color="#e6e6e6", label="random designs, 5-95 %")
        ax.plot(size, k * mid, color="0.4", lw=1, label=f"random designs, median ({len(random)})")
    ax.plot(size, k * region_sd, "o-", color="C0", ms=4, label="designed (greedy)")
    ax.set_xlabel(f"number of {unit} measured")
    ax.set_ylabel(f"mean +-{k:g} sd bound from the parameters (mm)")
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return fig
