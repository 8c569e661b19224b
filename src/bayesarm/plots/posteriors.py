"""Figures of beliefs: NUTS draws against a Gaussian (marginals, pairs with ellipses), trace and
rank plots, correlation matrices. Parameters are shown in mm (m), mrad (rad) or log m, by the
units of their block."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from bayesarm.model.posterior import Posterior

__all__ = ["plot_correlations", "plot_marginals", "plot_pairs", "plot_trace_rank"]

_DISPLAY = {
    "m": (1e3, "mm"),
    "rad": (1e3, "mrad"),
    "log m": (1.0, "log m"),
    "log": (1.0, "log"),
    "rad/N m": (1e6, "urad/(N m)"),
    "m/N": (1e6, "um/N"),
}


def _display(belief: Posterior, i: int) -> tuple[float, str]:
    """Scale and unit for showing parameter ``i``: mm, mrad, or log m for a noise level."""
    return _DISPLAY[belief.layout.units[i]]


def plot_marginals(gaussian: Posterior, draws: Posterior, title: str) -> Figure:
    """Histograms of the draws of every parameter, with the Gaussian's density over them."""
    names = draws.names
    cols = 3
    rows = -(-len(names) // cols)
    fig = Figure(figsize=(10, 2.6 * rows), layout="constrained")
    flat = draws.draws.reshape(-1, len(names))
    for i, name in enumerate(names):
        ax = fig.add_subplot(rows, cols, i + 1)
        scale, unit = _display(draws, i)
        x = flat[:, i] * scale
        ax.hist(x, bins=60, density=True, color="C0", alpha=0.5, label=draws.engine.upper())
        mu, sd = gaussian.mean[i] * scale, np.sqrt(gaussian.cov[i, i]) * scale
        grid = np.linspace(min(x.min(), mu - 4 * sd), max(x.max(), mu + 4 * sd), 300)
        density = np.exp(-0.5 * ((grid - mu) / sd) ** 2) / (sd * np.sqrt(2 * np.pi))
        ax.plot(grid, density, color="C3", lw=1.5, label=gaussian.engine.upper())
        ax.set_xlabel(f"{name} ({unit})")
        ax.set_ylabel("density")
        if i == 0:
            ax.legend(fontsize=8)
    fig.suptitle(title)
    return fig


def _ellipse(mean, cov, radius):
    t = np.linspace(0, 2 * np.pi, 200)
    vals, vecs = np.linalg.eigh(cov)
    return mean[:, None] + vecs @ (
        radius * np.sqrt(vals)[:, None] * np.array([np.cos(t), np.sin(t)])
    )


def plot_pairs(gaussian: Posterior, draws: Posterior, num_pairs: int = 3) -> Figure:
    """Scatter of the most correlated pairs (by the draws), the Gaussian's 1 and 2 sd ellipses."""
    names = draws.names
    flat = draws.draws.reshape(-1, len(names))
    corr = np.corrcoef(flat, rowvar=False)
    iu = np.triu_indices(len(names), 1)
    order = np.argsort(-np.abs(corr[iu]))[:num_pairs]
    fig = Figure(figsize=(4 * num_pairs, 4), layout="constrained")
    thin = flat[:: max(1, len(flat) // 2000)]
    for k, idx in enumerate(order):
        i, j = iu[0][idx], iu[1][idx]
        ax = fig.add_subplot(1, num_pairs, k + 1)
        (si, ui), (sj, uj) = _display(draws, i), _display(draws, j)
        scale = np.array([si, sj])
        ax.plot(thin[:, i] * si, thin[:, j] * sj, ".", ms=1.5, alpha=0.4, color="C0")
        sub = gaussian.cov[np.ix_([i, j], [i, j])] * np.outer(scale, scale)
        for r in (1, 2):
            e = _ellipse(gaussian.mean[[i, j]] * scale, sub, r)
            ax.plot(e[0], e[1], color="C3", lw=1.2)
        ax.set_xlabel(f"{names[i]} ({ui})")
        ax.set_ylabel(f"{names[j]} ({uj})")
        ax.set_title(
            f"corr {corr[i, j]:+.2f} ({draws.engine}) / "
            f"{gaussian.corr[i, j]:+.2f} ({gaussian.engine})",
            fontsize=9,
        )
    return fig


def plot_trace_rank(draws: Posterior) -> Figure:
    """Per parameter: trace of every chain, and the histogram of ranks of each chain's draws
    among all draws (flat when chains agree)."""
    names = draws.names
    chains, n, p = draws.draws.shape
    fig = Figure(figsize=(11, 1.6 * p), layout="constrained")
    import scipy.stats  # here: ~0.5 s of import that a calibration does not need

    ranks = scipy.stats.rankdata(draws.draws.reshape(-1, p), axis=0).reshape(chains, n, p)
    bins = np.linspace(0, chains * n, 21)
    for i, name in enumerate(names):
        scale, unit = _display(draws, i)
        ax = fig.add_subplot(p, 2, 2 * i + 1)
        for c in range(chains):
            ax.plot(draws.draws[c, :, i] * scale, lw=0.4)
        ax.set_ylabel(f"{name} ({unit})", fontsize=8)
        ax = fig.add_subplot(p, 2, 2 * i + 2)
        for c in range(chains):
            counts, _ = np.histogram(ranks[c, :, i], bins=bins)
            ax.step(bins[:-1], counts, where="post", lw=0.8)
        ax.axhline(n / 20, color="k", lw=0.5, ls="--")
        ax.set_yticks([])
    fig.axes[-2].set_xlabel("draw")
    fig.axes[-1].set_xlabel("rank among all draws (uniform if chains agree)")
    return fig


def plot_correlations(beliefs: dict[str, Posterior]) -> Figure:
    """Correlation matrices side by side (paper Fig. 6: prior and posterior)."""
    fig = Figure(figsize=(5.2 * len(beliefs), 4.6), layout="constrained")
    for k, (label, belief) in enumerate(beliefs.items()):
        ax = fig.add_subplot(1, len(beliefs), k + 1)
        im = ax.imshow(belief.corr, vmin=-1, vmax=1, cmap="RdBu_r")
        names = belief.names
        ax.set_xticks(range(len(names)), names, rotation=90, fontsize=8)
        ax.set_yticks(range(len(names)), names, fontsize=8)
        for i in range(len(names)):
            for j in range(len(names)):
                ax.text(j, i, f"{belief.corr[i, j]:.2f}", ha="center", va="center", fontsize=6)
        ax.set_title(f"{label} correlation")
    fig.colorbar(im, ax=fig.axes, shrink=0.8, label="correlation coefficient")
    return fig
