"""Leave-one-session-out: each measurement session held out in turn, the arm calibrated on the
others, and the held-out session predicted as a new day (:mod:`bayesarm.model.sessions`).

What a calibration promises is tomorrow's measurements, and a held-out session is the nearest a
dataset comes to them: its RMS error and coverage are reported beside the calibration sessions'
own (within-session) figures. Each fold is a full :func:`~bayesarm.workflows.calibration.calibrate`
(FSBM; the between-session sds estimated where a fold keeps two or more sessions), so the cost is
one calibration per session.
"""

from __future__ import annotations

import dataclasses

from bayesarm.errors import DataError, expect
from bayesarm.measurements.dataset import Dataset
from bayesarm.workflows.calibration import calibrate

__all__ = ["format_folds", "leave_one_session_out"]


def _figures(pred) -> dict:
    return {"num": int(pred.data.num_points), "rms_mm": pred.rms_error() * 1e3,
            "coverage": pred.coverage()}  # fmt: skip


def leave_one_session_out(dataset: Dataset, **calibrate_options) -> list[dict]:
    """One row per session: ``{"session", "held_out": {num, rms_mm, coverage}, "calibration":
    {...}, "between_session_sd"}`` of FSBM calibrated on every other session's points (every
    point of them: the dataset's own verification points and sessions are ignored here).

    ``calibrate_options`` go to :func:`~bayesarm.workflows.calibration.calibrate`.

    Raises
    ------
    DataError
        For a dataset without two or more sessions of points, or with lengths (sessions are a
        column of points only).
    """
    expect(dataset, Dataset, "leave_one_session_out: dataset", "bayesarm.load_dataset(path)")
    if len(dataset.sessions) < 2:
        raise DataError(
            f"{dataset.source}: leave-one-session-out needs points from two or more sessions "
            "(a session column in points.csv)"
        )
    if dataset.has_lengths:
        raise DataError(
            f"{dataset.source}: leave-one-session-out takes points only (sessions are not a "
            "column of the artifact readings)"
        )
    rows = []
    for name in dataset.sessions:
        fold = dataclasses.replace(dataset, verification_points=(), verification_sessions=(name,))
        cal = calibrate(fold, **calibrate_options)
        pred = cal.predict(cal.fsbm, "fsbm")["points"]
        rows.append(
            {
                "session": name,
                "held_out": _figures(pred["verification"]),
                "calibration": _figures(pred["calibration"]),
                "between_session_sd": cal.fsbm.diagnostics.get("between_session_sd"),
            }
        )
    return rows


def format_folds(rows: list[dict]) -> str:
    """The table the CLI prints."""
    lines = [
        "leave-one-session-out (FSBM; each session predicted from the others, as a new day):",
        f"  {'held out':12s}{'points':>7s}{'RMS':>9s}{'cover':>8s}   "
        f"{'calibration RMS':>15s}{'cover':>8s}   (mm, %)",
    ]
    for r in rows:
        h, c = r["held_out"], r["calibration"]
        lines.append(
            f"  {r['session']:12s}{h['num']:7d}{h['rms_mm']:9.3f}{100 * h['coverage']:8.1f}   "
            f"{c['rms_mm']:15.3f}{100 * c['coverage']:8.1f}"
        )
    return "\n".join(lines)
