"""Figures of predicted measurements, for any kind: sorted errors (paper Fig. 5), errors with
their bounds (Figs. 8-9), one artifact length over all configurations (Fig. 7), the sd
components (Fig. 10), and coverage side by side.

A kind with components (x, y, z of a point) gets one panel per component. Measurements are
ordered by the kind's sort key (the artifact length) where it has one, else as in the file.
Figures are :class:`matplotlib.figure.Figure` objects (no pyplot state); callers save them.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from bayesarm.analysis.prediction import Prediction

__all__ = [
    "plot_coverage",
    "plot_errors",
    "plot_errors_with_bounds",
    "plot_length_bounds",
    "plot_sd_components",
]

_SHADE = "#e6e6e6"


def _order(pred: Prediction, c: int) -> np.ndarray:
    """By sort key (rounded to nm), then bound width (Figs. 7(d), 8, 9); else file order."""
    if pred.sort_key is None:
        return np.arange(pred.mean.shape[0])
    return np.lexsort((_column(pred.sd, c), np.round(np.asarray(pred.sort_key), 9)))


def _column(values, c: int) -> np.ndarray:
    values = np.asarray(values)
    return values if values.ndim == 1 else values[:, c]


def _panels(pred: Prediction, height: float):
    n = len(pred.components)
    fig = Figure(figsize=(11, height * (1 if n == 1 else 0.55 * n + 0.5)), layout="constrained")
    return fig, fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]


def _label(pred: Prediction, c: int) -> str:
    comp = pred.components[c]
    return f"{comp} {pred.quantity}" if comp else pred.quantity


def _finish(ax, sizes, labels, xlabel, ylabel, title) -> None:
    """Shade alternate splits, label them, zero line, limits and axis labels."""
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
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlim(-0.5, sum(sizes) - 0.5)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)


def _xlabel(pred: Prediction, then: str = "") -> str:
    if pred.sort_key is None:
        return "measurement (file order)"
    return f"measurement, sorted by true {pred.quantity}{then}"


def _series(preds: dict[str, Prediction], c: int):
    """Per split, side by side: ``(split, pred, order, errors of component c (mm), x)``."""
    x0 = 0
    for split, pred in preds.items():
        idx = _order(pred, c)
        yield split, pred, idx, _column(pred.error, c)[idx] * 1e3, np.arange(x0, x0 + len(idx))
        x0 += len(idx)


def plot_errors(preds: dict[str, Prediction], title: str) -> Figure:
    """Errors (measured minus predicted) sorted by the true value, splits side by side
    (verification shaded), with the RMS of each true value as dashed lines (paper Fig. 5)."""
    first = next(iter(preds.values()))
    fig, axes = _panels(first, 4.2)
    for c, ax in enumerate(axes):
        sizes, labels = [], []
        for split, pred, idx, err, x in _series(preds, c):
            color = "C0" if split == "calibration" else "C1"
            ax.plot(x, err, ".", ms=3, color=color, label=split)
            if pred.sort_key is not None:
                key = np.round(np.asarray(pred.sort_key), 9)[idx]
                for value in np.unique(key):
                    sel = key == value
                    r = np.sqrt(np.mean(err[sel] ** 2))
                    ax.hlines([r, -r], x[sel][0], x[sel][-1], colors="k", linestyles="--", lw=0.8)
            sizes.append(len(idx))
            labels.append(f"{split} (RMS {pred.rms_error() * 1e3:.3f} mm)")
        _finish(
            ax,
            sizes,
            labels,
            _xlabel(first, " (short to long)"),
            f"{_label(first, c)} error (mm)",
            title if c == 0 else "",
        )
        if c == 0:
            ax.legend(loc="lower left", fontsize=8)
    return fig


def plot_errors_with_bounds(preds: dict[str, Prediction], title: str) -> Figure:
    """Mean errors with their +-k sd bounds (band), splits side by side (verification
    shaded); values outside their bounds as red crosses (paper Figs. 8-9)."""
    first = next(iter(preds.values()))
    fig, axes = _panels(first, 4.2)
    for c, ax in enumerate(axes):
        sizes, labels = [], []
        for split, pred, idx, err, x in _series(preds, c):
            half = pred.k * _column(pred.sd, c)[idx] * 1e3
            ax.fill_between(x, -half, half, step="mid", color="C0", alpha=0.25, lw=0)
            inside = np.abs(err) <= half
            ms = 3 if len(idx) > 100 else 4
            ax.plot(x[inside], err[inside], ".", ms=ms, color="C0")
            ax.plot(x[~inside], err[~inside], "x", ms=ms + 1, color="C3")
            sizes.append(len(idx))
            labels.append(f"{split}: {100 * np.mean(inside):.1f} % within")
        heading = f"{title}: errors and +-{first.k:g} sd bounds (band)" if c == 0 else ""
        _finish(
            ax,
            sizes,
            labels,
            _xlabel(first, ", then bound width"),
            f"mean {_label(first, c)} error (mm)",
            heading,
        )
    return fig


def plot_length_bounds(preds: dict[str, Prediction], hole_a: int, hole_b: int) -> Figure:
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
                f"{label}: L{hole_a}{hole_b} = {float(pred.measured[sel[0]]) * 1e3:.3f}"
                f" mm, {100 * inside:.0f} % within +-{pred.k:g} sd",
                fontsize=9,
            )
    return fig


def plot_sd_components(preds: dict[str, dict[str, Prediction]]) -> Figure:
    """The sd components s1, sqrt(s2) and mean sqrt(s3) (mm) by belief and split (paper
    Fig. 10)."""
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    ax = fig.add_subplot()
    groups = [(b, s) for b in preds for s in preds[b]]
    keys = (("s1", "s1: noise"), ("s2", "sqrt(s2): noise level"), ("s3", "mean sqrt(s3): arm"))
    width = 0.8 / len(keys)
    for k, (key, label) in enumerate(keys):
        values = [preds[b][s].summary_mm()[key] for b, s in groups]
        bars = ax.bar(np.arange(len(groups)) + (k - 1) * width, values, width, label=label)
        ax.bar_label(bars, fmt="%.3f", fontsize=7)
    ax.set_xticks(range(len(groups)), [f"{b}\n{s}" for b, s in groups], fontsize=8)
    ax.set_ylabel("sd component (mm)")
    ax.legend(fontsize=8)
    return fig


def plot_coverage(coverage: dict[str, dict[str, float]], level: float, what: str) -> Figure:
    """Coverage of calibration and verification values (``what``) under each engine's
    bounds."""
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
