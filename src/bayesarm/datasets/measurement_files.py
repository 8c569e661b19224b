"""The measurement files of a dataset folder, read and checked into a Dataset's fields: the
artifact and its readings (``[artifact]``, ``[readings]``: lengths) and the measured points
(``[points]``, with their optional ``session`` and ``marker`` columns). Every error names the
file, the row and the column, or the dataset.toml key (:mod:`bayesarm.datasets.load` reads the
rest of dataset.toml)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bayesarm.arms.serial import SerialArm
from bayesarm.datasets.settings import ANGLE_UNITS, LENGTH_UNITS, unit
from bayesarm.datasets.text import Table, read_csv
from bayesarm.errors import DataError, is_integer, is_number
from bayesarm.measurements.data import PointData

__all__ = ["data_file", "load_lengths", "load_points"]


def _reading_scale(table: dict, angle_key: str, arm: SerialArm, where: str) -> np.ndarray:
    """Per joint: the factor to rad (revolute, ``angle_key``) or m (prismatic,
    ``prismatic_unit``) of the readings' columns."""
    to_rad = unit(table, angle_key, ANGLE_UNITS, "rad", where)
    to_m = unit(table, "prismatic_unit", LENGTH_UNITS, "m", where)
    return np.where(arm.prismatic, to_m, to_rad)


def _reading_columns(arm: SerialArm) -> tuple[list[str], dict]:
    """Columns q1..qn, and the joint names a file may use instead (URDF arms)."""
    qcols = [f"q{i + 1}" for i in range(arm.num_joints)]
    return qcols, dict(zip(qcols, arm.joint_names, strict=True))


def data_file(table: dict, section: str, default: str, folder: Path, where: str) -> Path:
    """The path of ``[section] file`` (``default`` when absent): a file name that exists."""
    name = table.get("file", default)
    if not isinstance(name, str) or not name.strip():
        raise DataError(f"{where}: [{section}] file must be a file name (a string), got {name!r}")
    path = folder / name
    if not path.is_file():
        raise DataError(f"{where}: [{section}] file = {name!r}: {path} is not a file")
    return path


def _check_radians(table: Table, qcols: list[str], key: str) -> None:
    """A revolute reading beyond a turn in a file declared in rad: most likely degrees."""
    if not qcols:
        return
    beyond = np.abs(table.stack(qcols)) > 2 * math.pi + 1e-9
    if beyond.any():
        i = int(np.argmax(beyond.any(axis=1)))
        q = qcols[int(np.argmax(beyond[i]))]
        raise DataError(
            f"{table.at(i, q)}: {table[q][i]} exceeds 2 pi, but readings are "
            f'declared in rad (set {key} = "deg"?)'
        )


def _first_repeat(keys: np.ndarray) -> tuple[int, int] | None:
    """``(i, j)``, ``j`` the first row whose key (a row of ``keys``) an earlier row ``i`` has."""
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    earlier = first[inverse.ravel()]
    repeat = np.flatnonzero(earlier != np.arange(len(keys)))
    if not repeat.size:
        return None
    j = int(repeat[0])
    return int(earlier[j]), j


def _int_list(split: dict, key: str, what: str, where: str) -> list[int]:
    values = split.get(key, [])
    if not isinstance(values, list) or not all(is_integer(v) for v in values):
        raise DataError(f"{where}: [split] {key} must be a list of {what} numbers")
    return values


def load_lengths(spec: dict, folder: Path, arm: SerialArm, where: str) -> dict:
    """The Dataset fields of the artifact and its readings."""
    art = spec["artifact"]
    art_path = data_file(art, "artifact", "artifact.csv", folder, where)
    to_m = unit(art, "unit", LENGTH_UNITS, "m", f"{where}: [artifact]")
    artifact = read_csv(art_path, ["hole", "x", "y", "z"], {"hole"})
    hole_ids = artifact["hole"]
    repeat = _first_repeat(hole_ids[:, None])
    if repeat is not None:
        h = hole_ids[repeat[1]]
        raise DataError(f"{artifact.at(repeat[1], 'hole')}: hole {h} is listed twice")
    if len(hole_ids) < 2:
        raise DataError(f"{art_path}: the artifact needs at least two holes, got {len(hole_ids)}")

    rd = spec["readings"]
    rd_path = data_file(rd, "readings", "readings.csv", folder, where)
    scale = _reading_scale(rd, "unit", arm, f"{where}: [readings]")
    qcols, names = _reading_columns(arm)
    table = read_csv(
        rd_path, ["configuration", "hole", *qcols], {"configuration", "hole"}, aliases=names
    )
    unknown = ~np.isin(table["hole"], hole_ids)
    if unknown.any():
        i = int(np.argmax(unknown))
        raise DataError(
            f"{table.at(i, 'hole')}: hole {table['hole'][i]} is not in {art_path.name} "
            f"(holes {sorted(hole_ids.tolist())})"
        )
    repeat = _first_repeat(np.stack([table["configuration"], table["hole"]], axis=1))
    if repeat is not None:
        i, j = repeat
        raise DataError(
            f"{table.at(j)}: configuration {table['configuration'][j]}, hole "
            f"{table['hole'][j]} already read in row {table.rows[i]}"
        )
    if rd.get("unit", "rad") == "rad":
        angle_cols = [q for q, slide in zip(qcols, arm.prismatic, strict=True) if not slide]
        _check_radians(table, angle_cols, "[readings] unit")
    split = spec.get("split", {})
    pairs = split.get("verification_pairs", [])
    if not isinstance(pairs, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(is_integer(h) for h in p) for p in pairs
    ):
        raise DataError(f"{where}: [split] verification_pairs must be a list of [hole, hole]")
    return dict(
        holes=artifact.stack(["x", "y", "z"]) * to_m,
        hole_ids=hole_ids,
        hole_axes=_hole_axes(art, len(hole_ids), where),
        angles=table.stack(qcols) * scale,
        pose_config=table["configuration"],
        pose_hole=table["hole"],
        verification_holes=tuple(_int_list(split, "verification_holes", "hole", where)),
        verification_pairs=tuple(tuple(p) for p in pairs),
    )


def _hole_axes(art: dict, num_holes: int, where: str) -> np.ndarray | None:
    """``[artifact] hole_axis`` (every hole's axis, three numbers, not all zero) for each
    hole, or None where it is not given."""
    axis = art.get("hole_axis")
    if axis is None:
        return None
    what = f"{where}: [artifact] hole_axis"
    if (
        not isinstance(axis, list)
        or len(axis) != 3
        or not all(is_number(v) and np.isfinite(v) for v in axis)
        or not np.any(axis)
    ):
        raise DataError(
            f"{what} must be three numbers, not all zero (the holes' axis in the artifact's "
            f"frame, e.g. [0, 0, 1] for a plate's normal); got {axis!r}"
        )
    return np.tile(np.asarray(axis, dtype=np.float64), (num_holes, 1))


def load_points(spec: dict, folder: Path, arm: SerialArm, where: str) -> dict:
    """The Dataset fields of the measured points."""
    pts = spec["points"]
    path = data_file(pts, "points", "points.csv", folder, where)
    to_m = unit(pts, "unit", LENGTH_UNITS, "m", f"{where}: [points]")
    scale = _reading_scale(pts, "angle_unit", arm, f"{where}: [points]")
    qcols, names = _reading_columns(arm)
    table = read_csv(
        path,
        ["point", "x", "y", "z", *qcols],
        {"point"},
        aliases=names,
        labels=("session", "marker"),
    )
    ids = table["point"]
    markers, marker = _labels(table, "marker")
    markers, marker = _reference_first(markers, marker, spec.get("markers", {}), path, where)
    repeat = _first_repeat(np.c_[ids, np.zeros(len(ids), int) if marker is None else marker])
    if repeat is not None:
        i, j = repeat
        also = f" (marker {table['marker'][j]})" if marker is not None else ""
        raise DataError(
            f"{table.at(j, 'point')}: point {ids[j]}{also} is already measured in row "
            f"{table.rows[i]}"
        )
    readings = table.stack(qcols) * scale
    if marker is not None:  # a point is a posture: each of its markers at the same readings
        _, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
        moved = np.flatnonzero(np.any(readings != readings[first[inverse]], axis=-1))
        if moved.size:
            j = int(moved[0])
            raise DataError(
                f"{table.at(j, 'point')}: point {ids[j]}'s readings differ from row "
                f"{table.rows[first[inverse[j]]]} (another marker of the same point); a point is "
                "one posture: give each posture its own point number"
            )
    if pts.get("angle_unit", "rad") == "rad":
        angle_cols = [q for q, slide in zip(qcols, arm.prismatic, strict=True) if not slide]
        _check_radians(table, angle_cols, "[points] angle_unit")
    ver = _int_list(spec.get("split", {}), "verification_points", "point", where)
    unknown = sorted(set(ver) - set(ids.tolist()))
    if unknown:
        raise DataError(
            f"{where}: [split] verification_points {unknown} are not in {path.name} "
            f"(points {ids.min()}..{ids.max()})"
        )
    sessions, index = _labels(table, "session")
    held = spec.get("split", {}).get("verification_sessions", [])
    if not isinstance(held, list) or not all(isinstance(v, str | int) for v in held):
        raise DataError(f"{where}: [split] verification_sessions must be a list of session names")
    held = [str(v) for v in held]
    unknown = sorted(set(held) - set(sessions))
    if unknown:
        named = f"sessions {', '.join(sessions)}" if sessions else "no session column"
        raise DataError(
            f"{where}: [split] verification_sessions {unknown} are not sessions of "
            f"{path.name} ({named})"
        )
    points = PointData.from_arrays(
        readings, table.stack(["x", "y", "z"]) * to_m, ids, index, marker
    )
    return dict(
        measured_points=points,
        verification_points=tuple(ver),
        sessions=sessions if len(sessions) > 1 else (),
        verification_sessions=tuple(held) if len(sessions) > 1 else (),
        markers=markers if len(markers) > 1 else (),
    )


def _labels(table, column: str) -> tuple[tuple[str, ...], np.ndarray | None]:
    """The names in a label column in the order they first appear, and each row's index into
    them (None where the column is absent or names one)."""
    if column not in table.columns:
        return (), None
    labels = table[column]
    names = tuple(dict.fromkeys(labels.tolist()))
    index = np.array([names.index(v) for v in labels]) if len(names) > 1 else None
    return names, index


def _reference_first(markers, index, settings: dict, path: Path, where: str):
    """Markers with ``[markers] reference`` (the arm's tool point) first, re-indexed."""
    reference = settings.get("reference")
    if reference is None:
        return markers, index
    if not isinstance(reference, str) or reference not in markers:
        named = f"markers {', '.join(markers)}" if markers else "no marker column"
        raise DataError(
            f"{where}: [markers] reference = {reference!r} is not a marker of {path.name} ({named})"
        )
    order = (reference, *(m for m in markers if m != reference))
    if index is None:
        return order, index
    return order, np.array([order.index(markers[i]) for i in index])
