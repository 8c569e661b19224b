"""Reading datasets from disk: a folder with ``dataset.toml`` (arm, prior, units, split) and CSV
files.

The bundled paper dataset (``bayesarm/datasets/paper``) is written in the same format, so the
package reads its own format. Every error names the file, row and column and what was expected.

``dataset.toml``::

    name = "..."
    [arm]      convention = "generalized-dh"|"standard-dh"|"modified-dh",
               length_unit = "m"|"mm", angle_unit = "rad"|"deg",
               free = ["a2", ...] or "auto" (the default: a maximal identifiable set),
               joints = [{alpha=, a=, d=, gamma=, beta=}, ...], tool = [x, y, z],
               joint_types = ["revolute"|"prismatic", ...] (default all revolute)
               or: urdf = "robot.urdf", base_link = "...", tip_link = "...", tool, free,
               length_unit (a URDF chain: :mod:`bayesarm.arms.urdf`)
               or: file = "arm.toml" (a file with that [arm] table, e.g. a calibrated arm)
    [prior]    length_sd_mm, angle_sd_rad (or encoder_resolution_rad: sd = half of it), sigma_mm,
               sigma_halfrange_mm, rho, sd = {name = sd in m or rad}   (all optional)
    [artifact] file = "artifact.csv" (columns hole,x,y,z), unit = "m"|"mm"
    [readings] file = "readings.csv" (columns configuration,hole,q1..qn), unit = "rad"|"deg",
               prismatic_unit = "m"|"mm" (readings of prismatic joints)
    [points]   file = "points.csv" (columns point,x,y,z,q1..qn, optionally session, marker),
               unit = "m"|"mm" (of x, y, z), angle_unit = "rad"|"deg" (of q), prismatic_unit:
               probe positions measured by an instrument. The reading columns may be named by
               joint (a URDF's movable joints); ``session`` names the measurement session of
               each point, ``marker`` the marker of a rigid body it is of (a row per marker
               seen at a posture, the point number the posture's)
    [markers]  reference = "name" (the marker that is the arm's tool point; default: the first
               in points.csv): several markers (:mod:`bayesarm.model.markers`; [prior]
               marker_sd_mm)
    [compliance] joints = "auto"|[joint names], payload_kg = 0, gravity = [0, 0, -9.80665]
               (m/s^2, base frame): joints that give under gravity, a URDF arm with <inertial>
               masses (:mod:`bayesarm.model.compliance`; [prior] compliance_sd_urad_per_nm,
               compliance_sd_um_per_n)
    [sessions] offsets = true|false|[joint names] (joint zeros that move between sessions: all by
               default), base = true|false (the base frame moves between sessions; default
               true): the session model of points from two or more sessions
               (:mod:`bayesarm.model.sessions`; its sds are [prior] session_*)
    [split]    verification_holes = [...], verification_pairs = [[hole, hole], ...],
               verification_points = [...], verification_sessions = ["day3", ...]
    [errors]   model = "iid"|"seating"|"seating-scale" (how lengths err: independently, with a
               shared error per seating of the probe, :mod:`bayesarm.model.seating`, or with
               seatings and a scale error per configuration), floor_mm = smallest sd of a length
               (seating models; default 0.001)

Under the seating error model ``[prior]`` takes length_noise_mm, length_noise_halfrange_mm,
seating_sd_mm and seating_sd_halfrange_mm instead of sigma_mm and sigma_halfrange_mm; under
seating-scale also scale_mm_per_m and scale_halfrange_mm_per_m (a placement's scale error, mm
per m of length).

A dataset has artifact + readings (lengths), points, or both. With points, ``[prior]`` also takes
base_rotation_sd_rad, base_translation_sd_m (the unknown instrument placement), sigma_points_mm
and sigma_points_halfrange_mm (noise of one coordinate): each kind's prior settings are its
:attr:`bayesarm.model.term.Term.prior_defaults` (see
:func:`bayesarm.model.priors.make_prior`).
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np

from bayesarm.arms.serial import SerialArm
from bayesarm.datasets.arm_table import ARM_KEYS, AUTO, choose_free, free_setting, load_arm
from bayesarm.datasets.bundled import BUNDLED, PAPER_DATASET
from bayesarm.datasets.settings import (
    ANGLE_UNITS,
    LENGTH_UNITS,
    check_keys,
    error_settings,
    prior_settings,
    unit,
)
from bayesarm.datasets.text import Table, read_csv, read_text
from bayesarm.errors import DataError, is_integer
from bayesarm.measurements.data import PointData
from bayesarm.measurements.dataset import Dataset
from bayesarm.measurements.plausibility import check_scale
from bayesarm.model.priors import KINEMATIC_DEFAULTS, prior_for
from bayesarm.model.registry import KINDS, settings_of_kind

__all__ = ["load_dataset", "paper_dataset"]

#: Prior settings each kind of measurement takes under any error model (those of a kind the
#: dataset lacks are refused).
_KIND_PRIOR = {key: settings_of_kind(key) for key in KINDS}
#: The tables of dataset.toml.
_TABLES = (
    "arm",
    "prior",
    "artifact",
    "readings",
    "points",
    "split",
    "errors",
    "sessions",
    "markers",
    "compliance",
)
_SCHEMA = {
    "": {"name", "description", *_TABLES},
    "arm": ARM_KEYS,
    "prior": {*KINEMATIC_DEFAULTS, "encoder_resolution_rad", *set().union(*_KIND_PRIOR.values())},
    "artifact": {"file", "unit"},
    "readings": {"file", "unit", "prismatic_unit"},
    "points": {"file", "unit", "angle_unit", "prismatic_unit"},
    "split": {
        "verification_holes",
        "verification_pairs",
        "verification_points",
        "verification_sessions",
    },
    "errors": {"model", "floor_mm"},
    "sessions": {"offsets", "base"},
    "markers": {"reference"},
    "compliance": {"joints", "payload_kg", "gravity"},
}
_REQUIRED = {"": {"arm"}}


def _check_keys(table: dict, section: str, where: str) -> None:
    label = f"[{section}]" if section else "top level"
    check_keys(table, _SCHEMA[section], label, where, _REQUIRED.get(section, ()))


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


def _data_file(table: dict, section: str, default: str, folder: Path, where: str) -> Path:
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


def _load_lengths(spec: dict, folder: Path, arm: SerialArm, where: str) -> dict:
    """The Dataset fields of the artifact and its readings."""
    art = spec["artifact"]
    art_path = _data_file(art, "artifact", "artifact.csv", folder, where)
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
    rd_path = _data_file(rd, "readings", "readings.csv", folder, where)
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
        angles=table.stack(qcols) * scale,
        pose_config=table["configuration"],
        pose_hole=table["hole"],
        verification_holes=tuple(_int_list(split, "verification_holes", "hole", where)),
        verification_pairs=tuple(tuple(p) for p in pairs),
    )


def _load_points(spec: dict, folder: Path, arm: SerialArm, where: str) -> dict:
    """The Dataset fields of the measured points."""
    pts = spec["points"]
    path = _data_file(pts, "points", "points.csv", folder, where)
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


def load_dataset(path: str | Path | None = None) -> Dataset:
    """Read a dataset folder (or its ``dataset.toml``); ``None`` gives the bundled paper data,
    and a name in :data:`BUNDLED` (``"six-dof-tracker"``, ...) that is not also a path gives that
    bundled dataset.

    Raises
    ------
    DataError
        Naming the file, row and column, for anything missing, malformed or inconsistent.
    """
    if path is None:
        path = PAPER_DATASET
    elif not isinstance(path, str | os.PathLike):
        raise DataError(
            f"load_dataset: expected a folder (a str or Path) or a bundled name "
            f"({', '.join(BUNDLED)}), got {type(path).__name__}"
        )
    elif str(path) in BUNDLED and not Path(path).exists():
        path = BUNDLED[str(path)]
    path = Path(path)
    toml_path = path / "dataset.toml" if path.is_dir() else path
    if not toml_path.is_file():
        raise DataError(
            f"{toml_path}: dataset file not found (expected a folder with dataset.toml, or a "
            f"bundled dataset: {', '.join(BUNDLED)})"
        )
    folder = toml_path.parent
    try:
        spec = tomllib.loads(read_text(toml_path))
    except tomllib.TOMLDecodeError as err:
        raise DataError(f"{toml_path}: not valid TOML ({err})") from None
    where = str(toml_path)
    _check_keys(spec, "", where)
    for section in _TABLES:
        if section in spec and not isinstance(spec[section], dict):
            raise DataError(
                f"{where}: {section} must be a table ([{section}] with keys), got "
                f"{type(spec[section]).__name__} {spec[section]!r}"
            )
    for key in ("name", "description"):
        if key in spec and not isinstance(spec[key], str):
            raise DataError(f"{where}: {key} must be a string, got {spec[key]!r}")
    for section in _TABLES[1:]:
        _check_keys(spec.get(section, {}), section, where)
    arm_spec, arm_where = spec["arm"], where
    if isinstance(arm_spec, dict) and set(arm_spec) == {"file"}:
        arm_path = _data_file(arm_spec, "arm", "", folder, where)
        try:
            arm_spec = tomllib.loads(read_text(arm_path)).get("arm")
        except tomllib.TOMLDecodeError as err:
            raise DataError(f"{arm_path}: not valid TOML ({err})") from None
        if not isinstance(arm_spec, dict):
            raise DataError(f"{arm_path}: expected an [arm] table")
        arm_where = str(arm_path)
    _check_keys(arm_spec, "arm", arm_where)
    arm = load_arm(arm_spec, Path(arm_where).parent, arm_where)

    has_lengths = "artifact" in spec or "readings" in spec
    if has_lengths and not ("artifact" in spec and "readings" in spec):
        missing = "readings" if "artifact" in spec else "artifact"
        raise DataError(f"{where}: [artifact] and [readings] go together; [{missing}] is missing")
    if not has_lengths and "points" not in spec:
        raise DataError(
            f"{where}: no measurements: give [artifact] + [readings] (lengths), [points], or both"
        )
    split = spec.get("split", {})
    if not has_lengths and ("verification_holes" in split or "verification_pairs" in split):
        raise DataError(f"{where}: [split] names verification holes, but there is no [artifact]")
    if "points" not in spec and "verification_points" in split:
        raise DataError(f"{where}: [split] names verification_points, but there is no [points]")
    if "points" not in spec and ("sessions" in spec or "verification_sessions" in split):
        raise DataError(f"{where}: sessions are a column of points.csv, but there is no [points]")
    if "points" not in spec and "markers" in spec:
        raise DataError(f"{where}: markers are a column of points.csv, but there is no [points]")
    fields = _load_lengths(spec, folder, arm, where) if has_lengths else {}
    if "points" in spec:
        fields.update(_load_points(spec, folder, arm, where))
    prior_spec = spec.get("prior", {})
    present = {"lengths": has_lengths, "points": "points" in spec}
    labels = {"lengths": "[artifact] lengths", "points": "[points]"}
    for kind, keys in _KIND_PRIOR.items():
        stray = sorted(set(prior_spec) & keys)
        if stray and not present[kind]:
            raise DataError(
                f"{where}: [prior] {', '.join(stray)} only apply to {labels[kind]}, which this "
                "dataset does not have"
            )
    kinds = [k for k, here in present.items() if here]
    dataset = Dataset(
        arm=arm,
        **fields,
        prior_settings=prior_settings(prior_spec, arm, where),
        error_settings=error_settings(spec.get("errors", {}), kinds, where),
        session_settings=dict(spec.get("sessions", {})),
        compliance_settings=dict(spec["compliance"]) if "compliance" in spec else None,
        name=str(spec.get("name", folder.name)),
        source=where,
    )
    if free_setting(arm_spec, arm_where) == AUTO:
        dataset = choose_free(dataset)
    prior_for(dataset)  # every [prior] value checked now, not at the first fit
    check_scale(dataset)
    return dataset


def paper_dataset() -> Dataset:
    """The bundled dataset of the paper: Table I arm, Table VII data, hole 6 for verification."""
    return load_dataset(PAPER_DATASET)
