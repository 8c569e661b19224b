"""Figures of the paper's kind: sorted length errors (Fig. 5) and errors with bounds (Figs. 8-9).

Figures are built on :class:`matplotlib.figure.Figure` directly (no pyplot state) and returned;
callers save them. Axes are labelled with units.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from bayesarm.bounds import LengthPrediction

__all__ = ["plot_errors_with_bounds", "plot_length_errors"]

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
    _shade_and_label(ax, sizes, labels)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlim(-0.5, x0 - 0.5)
    ax.set_xlabel("measurement, sorted by artifact length (short to long)")
    ax.set_ylabel("length error L - l (mm)")
    ax.set_title(title)
    ax.legend(loc="lower left", fontsize=8)
    return fig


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
        x = np.arange(x0, x0 + len(idx))
        ax.fill_between(x, -half, half, step="mid", color="C0", alpha=0.25, lw=0)
        inside = np.abs(err) <= half
        ax.plot(x[inside], err[inside], ".", ms=3, color="C0")
        ax.plot(x[~inside], err[~inside], "x", ms=4, color="C3")
        sizes.append(len(idx))
        labels.append(f"{split}: {100 * pred.coverage():.1f} % within")
        x0 += len(idx)
    _shade_and_label(ax, sizes, labels)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlim(-0.5, x0 - 0.5)
    ax.set_xlabel("measurement, sorted by artifact length, then bound width")
    ax.set_ylabel("mean length error L - E l (mm)")
    ax.set_title(f"{title}: errors and +-{k:g} sd bounds (band)")
    return fig
