"""Legal but implausible input: checks of a dataset against its own arm, before any fit.

Two strengths. :func:`check_scale` refuses (DataError) measurements whose size the arm cannot
produce at all: the spread of the measured points, or the artifact's lengths, against what the
NOMINAL arm's forward kinematics gives at the same readings. A rigid motion keeps distances, so
the two agree to the arm's errors (~1e-3 relative); a unit mistake (mm declared as m) is a
factor of 1000. :func:`dataset_notes` gives warnings (calibrate keeps them in report.json): DH
angles beyond a turn, revolute readings beyond two turns, readings outside a URDF's joint limits
and a scale off by more than :data:`SCALE_WARN`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.errors import DataError

__all__ = ["SCALE_REFUSE", "SCALE_WARN", "check_scale", "dataset_notes", "scale_ratios"]

#: Measured / predicted size beyond which (or below 1 / it) the data are refused: no arm error
#: does this; units do (1000).
SCALE_REFUSE = 30.0
#: Beyond this factor (or 1 / it) a warning: a nominal arm this far off is worth a look.
SCALE_WARN = 1.1
#: Probe positions computed for the scale (readings evenly spaced; fewer are padded to this
#: shape): the ratio is a mean, and loading stays linear.
_SAMPLE = 8192

_WHAT = {
    "lengths": ("the artifact's lengths are", "[artifact] unit and the arm's length_unit"),
    "points": ("the measured points' spread is", "[points] unit"),
}


@functools.partial(jax.jit, static_argnums=0)
def _nominal_positions(arm, q):
    return arm.positions(jnp.zeros(arm.num_free), q)


def _positions(arm, q: np.ndarray) -> np.ndarray:
    """The nominal arm's probe positions at (at most :data:`_SAMPLE`, evenly spaced) readings,
    computed at one padded shape (a single compilation per arm)."""
    keep = np.unique(np.linspace(0, len(q) - 1, min(len(q), _SAMPLE)).astype(int))
    padded = np.resize(np.asarray(q)[keep], (_SAMPLE, q.shape[1]))
    return np.asarray(_nominal_positions(arm, padded))[: keep.size], keep


def scale_ratios(dataset) -> dict[str, float]:
    """Per kind, the RMS of what was measured over the RMS of the same by the nominal arm at the
    same readings: the artifact lengths over the distances between the probe positions, and the
    measured points' spread about their mean over the probe positions'. NaN where the nominal
    arm predicts no size (all readings alike)."""
    return _measure(dataset)[0]


def _measure(dataset) -> tuple[dict[str, float], int | None]:
    """:func:`scale_ratios`, and the rank of the points' nominal probe positions about their
    mean (None without points): one forward-kinematics pass per kind."""
    arm = dataset.arm
    out, rank = {}, None
    if dataset.has_lengths:
        data = dataset.lengths("calibration")  # built already
        half = min(data.num_lengths, _SAMPLE // 2)
        keep = np.unique(np.linspace(0, data.num_lengths - 1, half).astype(int))
        both = np.concatenate([np.asarray(data.angles_a)[keep], np.asarray(data.angles_b)[keep]])
        p, _ = _positions(arm, both)
        predicted = np.linalg.norm(p[: keep.size] - p[keep.size :], axis=-1)
        out["lengths"] = _ratio(np.asarray(data.length)[keep], predicted)
    if dataset.has_points:
        points = dataset.measured_points
        p, keep = _positions(arm, np.asarray(points.angles))
        xyz = np.asarray(points.xyz)[keep]
        centred = p - p.mean(axis=0)
        rank = int(np.linalg.matrix_rank(centred, tol=1e-9))
        out["points"] = _ratio(
            np.linalg.norm(xyz - xyz.mean(axis=0), axis=-1), np.linalg.norm(centred, axis=-1)
        )
    return out, rank


def _rms(values: np.ndarray) -> float:
    """Root mean square, without overflow for absurd values (1e200 m stays finite here)."""
    top = float(np.max(np.abs(values), initial=0.0))
    if not top > 0 or not np.isfinite(top):
        return top
    return top * float(np.sqrt(np.mean(np.square(values / top))))


def _ratio(measured: np.ndarray, predicted: np.ndarray) -> float:
    scale = _rms(predicted)
    if not scale > 1e-9:
        return float("nan")
    return _rms(measured) / scale


def _scale_sentence(kind: str, ratio: float) -> str:
    what, key = _WHAT[kind]
    return (
        f"{what} {ratio:.4g} times what the nominal arm gives at the same readings: check "
        f"the {key}, and the arm's description"
    )


def check_scale(dataset) -> None:
    """Refuse a kind of measurement whose size is beyond :data:`SCALE_REFUSE` of the arm's, and
    points whose probe positions (by the nominal arm) lie on one line: nothing then places the
    instrument (identical readings, or only the last joint turned)."""
    ratios, rank = _measure(dataset)
    if rank is not None and rank < 2:
        raise DataError(
            f"{dataset.source}: the points' probe positions lie on one line (identical "
            "readings?): at least 3 non-collinear positions are needed to place the instrument"
        )
    for kind, ratio in ratios.items():
        if not np.isnan(ratio) and not 1 / SCALE_REFUSE < ratio < SCALE_REFUSE:
            raise DataError(f"{dataset.source}: {_scale_sentence(kind, ratio)}")


def dataset_notes(dataset) -> list[str]:
    """Warnings about legal but implausible input: the arm's own (:meth:`SerialArm.
    description_notes`: a DH angle beyond a turn), revolute readings beyond two turns,
    readings outside a joint's limits (a URDF's) by more than 1e-6 of the range (wrong
    units, column order or sign), and a measured size off the arm's by more than
    :data:`SCALE_WARN`."""
    arm, source = dataset.arm, dataset.source
    notes = [f"{source}: {n}" for n in arm.description_notes()]
    readings = {}
    if dataset.has_lengths:
        readings["readings"] = np.asarray(dataset.angles)
    if dataset.has_points:
        readings["points"] = np.asarray(dataset.measured_points.angles)
    turning = ~arm.prismatic
    for where, q in readings.items():
        many = np.abs(q[:, turning]) > 4 * np.pi
        if many.any():
            j = np.flatnonzero(turning)[np.flatnonzero(many.any(axis=0))[0]]
            notes.append(
                f"{source}: {int(many.sum())} {where} of revolute joints exceed two "
                f"turns (joint {arm.joint_names[j]}: up to {np.abs(q[:, j]).max():.6g} "
                "rad): check the angle unit"
            )
    limits = arm.reading_limits()
    if limits is not None:
        lo, hi = limits[:, 0], limits[:, 1]
        span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        for where, q in readings.items():
            outside = (q < lo - 1e-6 * span) | (q > hi + 1e-6 * span)
            for j in np.flatnonzero(outside.any(axis=0)):
                rows = np.flatnonzero(outside[:, j])
                notes.append(
                    f"{source}: {len(rows)} of {len(q)} {where} of joint "
                    f"{arm.joint_names[j]} lie outside its limits [{lo[j]:.6g}, "
                    f"{hi[j]:.6g}] {arm.reading_units[j]} (first: data row {rows[0] + 1}, "
                    f"{q[rows[0], j]:.6g}): check the column order, units and signs"
                )
    for kind, ratio in scale_ratios(dataset).items():
        if np.isfinite(ratio) and not 1 / SCALE_WARN < ratio < SCALE_WARN:
            notes.append(f"{source}: {_scale_sentence(kind, ratio)}")
    return notes
