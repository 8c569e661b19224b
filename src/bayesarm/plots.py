"""Figures: the paper's kind (sorted length errors, Fig. 5; errors with bounds, Figs. 8-9) and
the FSBM-vs-NUTS comparison (marginals, pairs with ellipses, trace/rank, coverage).

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot state) and returned;
callers save them. Axes are labelled with units.
"""

from __future__ import annotations

import numpy as np
import scipy.stats
from matplotlib.figure import Figure
from scipy.stats import norm

from bayesarm.bounds import LengthPrediction
from bayesarm.kinematics import is_length_parameter
from bayesarm.posterior import Posterior

__all__ = [
    "plot_correlations",
    "plot_coverage",
    "plot_errors_with_bounds",
    "plot_khat",
    "plot_length_bounds",
    "plot_length_errors",
    "plot_marginals",
    "plot_pairs",
    "plot_point_errors",
    "plot_rank_ecdf",
    "plot_sd_components",
    "plot_trace_rank",
    "plot_validation_coverage",
]

_SHADE = "#e6e6e6"


def _order(pred: LengthPrediction) -> np.ndarray:
    """Sorted by true length, then by bound width (Figs. 7(d), 8, 9)."""
    return np.lexsort((pred.sd, np.round(np.asarray(pred.data.length), 9)))


def _shade_and_label(ax, sizes: list[int], labels: list[str]) -> None:
    start = 0
    for i, (size, label) in enumerate(zip(sizes, labels, strict=True)):
        if i % 2 == 1:
            ax.axvspan(start - 0.5, start + size - 0.5, color=_SHADE, zorder=0)
        ax.text(
            start + size / 2,
            0.98,
            label,
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="top",
            fontsize=8,
        )
        start += size


def _finish_splits(ax, sizes, labels, xlabel, ylabel, title) -> None:
    """Shade alternate splits, label them, zero line, limits and axis labels."""
    _shade_and_label(ax, sizes, labels)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlim(-0.5, sum(sizes) - 0.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)


def plot_length_errors(preds: dict[str, LengthPrediction], title: str) -> Figure:
    """Length errors sorted by length, splits side by side (verification shaded), with the RMS of
    each artifact length as dashed lines (paper Fig. 5)."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax = fig.add_subplot()
    x0, sizes, labels = 0, [], []
    for split, pred in preds.items():
        idx = _order(pred)
        err = pred.error[idx] * 1e3
        length = np.asarray(pred.data.length)[idx]
        x = np.arange(x0, x0 + len(idx))
        ax.plot(x, err, ".", ms=3, color="C0" if split == "calibration" else "C1", label=split)
        for value in np.unique(np.round(length, 9)):
            sel = np.round(length, 9) == value
            r = np.sqrt(np.mean(err[sel] ** 2))
            ax.hlines([r, -r], x[sel][0], x[sel][-1], colors="k", linestyles="--", lw=0.8)
        sizes.append(len(idx))
        labels.append(f"{split} (RMS {pred.rms_error() * 1e3:.3f} mm)")
        x0 += len(idx)
    _finish_splits(
        ax,
        sizes,
        labels,
        "measurement, sorted by artifact length (short to long)",
        "length error L - l (mm)",
        title,
    )
    ax.legend(loc="lower left", fontsize=8)
    return fig


def _errors_in_band(ax, x, err, half, ms) -> None:
    """The +-half band (shaded) and the errors: inside as dots, outside as red crosses."""
    ax.fill_between(x, -half, half, step="mid", color="C0", alpha=0.25, lw=0)
    inside = np.abs(err) <= half
    ax.plot(x[inside], err[inside], ".", ms=ms, color="C0")
    ax.plot(x[~inside], err[~inside], "x", ms=ms + 1, color="C3")


def plot_errors_with_bounds(preds: dict[str, LengthPrediction], title: str) -> Figure:
    """Mean length errors with their +-k sd bounds, sorted by length then bound width, splits side
    by side (verification shaded); points outside their bounds in red (paper Figs. 8-9)."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax = fig.add_subplot()
    x0, sizes, labels = 0, [], []
    k = None
    for split, pred in preds.items():
        k = pred.k
        idx = _order(pred)
        err = pred.error[idx] * 1e3
        half = pred.k * pred.sd[idx] * 1e3
        _errors_in_band(ax, np.arange(x0, x0 + len(idx)), err, half, ms=3)
        sizes.append(len(idx))
        labels.append(f"{split}: {100 * pred.coverage():.1f} % within")
        x0 += len(idx)
    _finish_splits(
        ax,
        sizes,
        labels,
        "measurement, sorted by artifact length, then bound width",
        "mean length error L - E l (mm)",
        f"{title}: errors and +-{k:g} sd bounds (band)",
    )
    return fig


def plot_point_errors(preds: dict, title: str) -> Figure:
    """Measured minus predicted coordinates of every point with their +-k sd bounds, one panel
    per axis, splits side by side (verification shaded); coordinates outside in red."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for c, ax in enumerate(axes):
        x0, sizes, labels, k = 0, [], [], None
        for split, pred in preds.items():
            k = pred.k
            err = pred.error[:, c] * 1e3
            half = pred.k * pred.sd[:, c] * 1e3
            _errors_in_band(ax, np.arange(x0, x0 + len(err)), err, half, ms=4)
            sizes.append(len(err))
            within = 100 * np.mean(pred.covered[:, c])
            labels.append(f"{split}: {within:.1f} % within")
            x0 += len(err)
        _finish_splits(
            ax,
            sizes,
            labels,
            "point (file order)" if c == 2 else "",
            f"{'xyz'[c]} error (mm)",
            f"{title}: measured - predicted, +-{k:g} sd bounds (band)" if c == 0 else "",
        )
    return fig


def _display(name: str) -> tuple[float, str]:
    """Scale and unit for showing a parameter: mm for lengths, mrad for angles, log m for the
    noise levels."""
    if name in ("lambda", "lambda_points"):
        return 1.0, "log m"
    if is_length_parameter(name) or name.startswith("base_t"):
        return 1e3, "mm"
    return 1e3, "mrad"


def plot_marginals(gaussian: Posterior, draws: Posterior, title: str) -> Figure:
    """Histograms of the draws of every parameter, with the Gaussian's density over them."""
    names = draws.names
    cols = 3
    rows = -(-len(names) // cols)
    fig = Figure(figsize=(10, 2.6 * rows), layout="constrained")
    flat = draws.draws.reshape(-1, len(names))
    for i, name in enumerate(names):
        ax = fig.add_subplot(rows, cols, i + 1)
        scale, unit = _display(name)
        x = flat[:, i] * scale
        ax.hist(x, bins=60, density=True, color="C0", alpha=0.5, label=draws.engine.upper())
        mu, sd = gaussian.mean[i] * scale, np.sqrt(gaussian.cov[i, i]) * scale
        grid = np.linspace(min(x.min(), mu - 4 * sd), max(x.max(), mu + 4 * sd), 300)
        ax.plot(grid, norm.pdf(grid, mu, sd), color="C3", lw=1.5, label=gaussian.engine.upper())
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
        (si, ui), (sj, uj) = _display(names[i]), _display(names[j])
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
    ranks = scipy.stats.rankdata(draws.draws.reshape(-1, p), axis=0).reshape(chains, n, p)
    bins = np.linspace(0, chains * n, 21)
    for i, name in enumerate(names):
        scale, unit = _display(name)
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


def plot_coverage(
    coverage: dict[str, dict[str, float]], level: float, what: str = "lengths"
) -> Figure:
    """Coverage of calibration and verification ``what`` under each engine's bounds."""
    fig = Figure(figsize=(6, 3.5), layout="constrained")
    ax = fig.add_subplot()
    engines = list(coverage)
    width = 0.8 / len(engines)
    for k, engine in enumerate(engines):
        values = [100 * coverage[engine][s] for s in ("calibration", "verification")]
        bars = ax.bar(
            np.arange(2) + (k - (len(engines) - 1) / 2) * width, values, width, label=engine.upper()
        )
        ax.bar_label(bars, fmt="%.1f", fontsize=8)
    ax.axhline(100 * level, color="k", ls="--", lw=0.8, label=f"nominal {100 * level:.1f} %")
    ax.set_xticks([0, 1], ["calibration", "verification"])
    ax.set_ylabel(f"{what} within the bounds (%)")
    ax.set_ylim(min(70, ax.get_ylim()[0]), 100)
    ax.legend(fontsize=8, loc="lower right")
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


def plot_length_bounds(preds: dict[str, LengthPrediction], hole_a: int, hole_b: int) -> Figure:
    """Errors of one artifact length over all configurations with +-k sd bounds, in measurement
    order and sorted by bound width, one row per belief (paper Fig. 7, L14)."""
    fig = Figure(figsize=(11, 3.2 * len(preds)), layout="constrained")
    for r, (label, pred) in enumerate(preds.items()):
        sel = np.flatnonzero((pred.data.hole_a == hole_a) & (pred.data.hole_b == hole_b))
        if sel.size == 0:
            raise ValueError(f"no length between holes {hole_a} and {hole_b} in {label}")
        err, half = pred.error[sel] * 1e3, pred.k * pred.sd[sel] * 1e3
        inside = np.mean(np.abs(err) <= half)
        for c, order in enumerate((np.arange(sel.size), np.argsort(half))):
            ax = fig.add_subplot(len(preds), 2, 2 * r + c + 1)
            x = np.arange(sel.size)
            ax.errorbar(x, err[order], yerr=half[order], fmt="o", ms=3, capsize=2, lw=0.8)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_ylabel("error L - E l (mm)")
            ax.set_xlabel("configuration" if c == 0 else "configuration, sorted by bound width")
            ax.set_title(
                f"{label}: L{hole_a}{hole_b} = {float(pred.data.length[sel[0]]) * 1e3:.3f}"
                f" mm, {100 * inside:.0f} % within +-{pred.k:g} sd",
                fontsize=9,
            )
    return fig


def plot_sd_components(preds: dict[str, dict[str, LengthPrediction]]) -> Figure:
    """The sd components s1, sqrt(s2) and mean sqrt(s3) (mm) by belief and split (paper Fig. 10)."""
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    ax = fig.add_subplot()
    groups = [(b, s) for b in preds for s in preds[b]]
    keys = (("s1", "s1 = exp(E lambda)"), ("s2", "sqrt(s2): lambda"), ("s3", "mean sqrt(s3): arm"))
    width = 0.8 / len(keys)
    for k, (key, label) in enumerate(keys):
        values = [preds[b][s].summary_mm()[key] for b, s in groups]
        bars = ax.bar(np.arange(len(groups)) + (k - 1) * width, values, width, label=label)
        ax.bar_label(bars, fmt="%.3f", fontsize=7)
    ax.set_xticks(range(len(groups)), [f"{b}\n{s}" for b, s in groups], fontsize=8)
    ax.set_ylabel("sd component (mm)")
    ax.legend(fontsize=8)
    return fig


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
    """Empirical against nominal coverage of parameter intervals and of held-out length bounds,
    per engine, with Clopper-Pearson 95 % intervals."""
    fig = Figure(figsize=(9, 3.8), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    engines = summary["engines"]
    for ax, kind, label in (
        (axes[0], "parameters", "parameters (pooled over all)"),
        (axes[1], "lengths", "new lengths at held-out pairs"),
    ):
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
    axes[1].legend(fontsize=8, loc="lower right")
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
