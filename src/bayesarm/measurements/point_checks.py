"""The checks of a dataset's points and their split (used by :class:`~bayesarm.measurements.
dataset.Dataset`): point labels, sessions, markers and which points are held out.

A point label names a posture: each marker of a rigid body seen at that posture is a row of its
own with the same label (and the same readings); a label and a marker identify one row.
"""

from __future__ import annotations

import numpy as np

from bayesarm.errors import DataError, check_size

__all__ = ["check_labels", "checked_points", "point_is_verification"]


def check_labels(names, index, what: str, where: str) -> tuple[str, ...]:
    """``names`` (sessions or markers) as distinct strings that ``index`` (the points' indices)
    stays within; with none named, every index 0."""
    names = tuple(str(s) for s in names)
    index = np.asarray(index)
    if len(set(names)) != len(names):
        raise DataError(f"{where}: {what}s named twice: {list(names)}")
    if names and (index.min() < 0 or index.max() >= len(names)):
        raise DataError(f"{where}: point {what} indices outside 0..{len(names) - 1}")
    if not names and np.any(index != 0):
        raise DataError(f"{where}: points carry {what} indices, but no {what}s are named")
    return names


def _check_postures(points, where: str) -> np.ndarray:
    """The labels; raise unless each (label, marker) is one row and a label's rows (one per
    marker) have the same readings."""
    ids, marker = np.asarray(points.point), np.asarray(points.marker)
    keys, counts = np.unique(np.c_[ids, marker], axis=0, return_counts=True)
    if np.any(counts > 1):
        point, k = keys[np.argmax(counts > 1)]
        seen = f" with marker index {k}" if marker.any() else ""
        raise DataError(f"{where}: point {point} is measured twice{seen}")
    angles = np.asarray(points.angles)
    order = np.argsort(ids, kind="stable")
    same = ids[order][1:] == ids[order][:-1]
    moved = same & np.any(angles[order][1:] != angles[order][:-1], axis=-1)
    if moved.any():
        point = ids[order][1:][np.argmax(moved)]
        raise DataError(
            f"{where}: point {point}'s markers have different joint readings; a point is one "
            "posture (give each posture its own point number)"
        )
    return np.unique(ids)


def checked_points(dataset) -> dict:
    """The dataset's point fields checked: ``{verification_points, sessions,
    verification_sessions, markers}`` normalised; DataError naming the field otherwise."""
    where, points = dataset.source, dataset.measured_points
    check_size(points.xyz, f"{where}: measured points")
    if points.angles.shape[-1] != dataset.arm.num_joints:
        raise DataError(
            f"{where}: point readings have {points.angles.shape[-1]} joints, the arm "
            f"{dataset.arm.num_joints}"
        )
    ids = _check_postures(points, where)
    ver = tuple(int(v) for v in dataset.verification_points)
    unknown = sorted(set(ver) - set(ids.tolist()))
    if unknown:
        raise DataError(f"{where}: verification point(s) {unknown} are not measured points")
    sessions = check_labels(dataset.sessions, points.session, "session", where)
    markers = check_labels(dataset.markers, points.marker, "marker", where)
    held = tuple(str(s) for s in dataset.verification_sessions)
    unknown = sorted(set(held) - set(sessions))
    if unknown:
        raise DataError(
            f"{where}: verification session(s) {unknown} are not sessions of the points "
            f"({', '.join(sessions) or 'none named'})"
        )
    return dict(
        verification_points=ver,
        sessions=sessions,
        verification_sessions=held,
        markers=markers,
    )


def point_is_verification(dataset) -> np.ndarray:
    """Boolean mask over the measured points: held out (a verification point or session)."""
    points = dataset.measured_points
    held = [dataset.sessions.index(s) for s in dataset.verification_sessions]
    return np.isin(points.point, dataset.verification_points) | np.isin(points.session, held)
