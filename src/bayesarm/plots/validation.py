"""Figures of a validation run: SBC rank ECDFs with their band, coverage against nominal, PSIS
k-hat over simulations."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_khat", "plot_rank_ecdf", "plot_validation_coverage"]

_SHADE = "#e6e6e6"


def plot_rank_ecdf(ecdf: dict, names, title: str) -> Figure:
    """SBC: ECDF of the fractional ranks minus the uniform CDF, per parameter, with the
    simultaneous band (:func:`bayesarm.validation.rank_ecdf`). Inside the band: calibrated."""
    n = len(names)
    cols = min(3, n)
    rows = -(-n // cols)
    fig = Figure(figsize=(3.2 * cols, 2.4 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True, sharey=True)
    z = np.r_[0.0, ecdf["z"], 1.0]
    lower, upper = np.r_[0.0, ecdf["lower"], 1.0] - z, np.r_[0.0, ecdf["upper"], 1.0] - z
    for i, ax in enumerate(axes.flat):
        if i >= n:
            ax.set_visible(False)
            continue
        diff = np.r_[0.0, ecdf["ecdf"][i], 1.0] - z
        ok = bool(ecdf["ok"][i])
        ax.fill_between(z, lower, upper, color=_SHADE, label="simultaneous band")
        ax.step(z, diff, where="post", color="C0" if ok else "C3", lw=1.2)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_title(f"{names[i]}{'' if ok else ' (outside)'}", fontsize=9)
        if i % cols == 0:
            ax.set_ylabel("ECDF - uniform CDF")
        if i >= n - cols:
            ax.set_xlabel("fractional rank of the truth")
    fig.suptitle(title, fontsize=10)
    return fig


def plot_validation_coverage(summary: dict) -> Figure:
    """Empirical against nominal coverage of parameter intervals and of the held-out
    measurements' bounds (one panel per kind), per engine, with Clopper-Pearson 95 % intervals."""
    engines = summary["engines"]
    kinds = summary["problem"]["kinds"]
    panels = [("parameters", "parameters (pooled over all)")] + [
        (k, f"new {k} at the held-out design") for k in kinds
    ]
    fig = Figure(figsize=(4.5 * len(panels), 3.8), layout="constrained")
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    for ax, (kind, label) in zip(axes, panels, strict=True):
        ax.plot([0.4, 1.0], [0.4, 1.0], color="k", lw=0.8, ls="--", label="nominal")
        for k, (engine, s) in enumerate(engines.items()):
            if "coverage" not in s:
                continue
            cov = s["coverage"][kind]
            levels = np.array([float(v) for v in cov])
            value = np.array([cov[v]["value"] for v in cov])
            err = np.array(
                [[value[j] - cov[v]["lo"], cov[v]["hi"] - value[j]] for j, v in enumerate(cov)]
            ).T
            ax.errorbar(
                levels + 0.006 * (k - 1), value, yerr=err, fmt="o", ms=4, capsize=3, label=engine
            )
        ax.set_xlabel("nominal coverage of the interval")
        ax.set_title(label, fontsize=10)
    axes[0].set_ylabel("empirical coverage")
    axes[-1].legend(fontsize=8, loc="lower right")
    return fig


def plot_khat(khats: dict[str, np.ndarray]) -> Figure:
    """Distribution over simulations of PSIS k-hat of each Gaussian engine as a proposal for
    the exact posterior (< 0.5 good, 0.5-0.7 acceptable, > 0.7 unreliable)."""
    fig = Figure(figsize=(6, 3.5), layout="constrained")
    ax = fig.add_subplot()
    values = [k[np.isfinite(k)] for k in khats.values()]
    hi = max([0.8, *(float(v.max()) for v in values if v.size)])
    bins = np.linspace(min([0.0, *(float(v.min()) for v in values if v.size)]), hi, 30)
    for (engine, _), v in zip(khats.items(), values, strict=True):
        ax.hist(v, bins=bins, histtype="step", lw=1.5, label=engine)
    for x in (0.5, 0.7):
        ax.axvline(x, color="k", lw=0.8, ls="--")
    ax.set_xlabel("PSIS k-hat (dimensionless)")
    ax.set_ylabel("simulations")
    ax.legend(fontsize=8)
    return fig
