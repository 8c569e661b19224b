"""The ``[arm]`` table of dataset.toml: a DH joint table (:class:`bayesarm.arms.dh.Arm`,
revolute and prismatic joints) or a URDF chain (:class:`bayesarm.arms.urdf.UrdfArm`), and
``free = "auto"``, resolved once the data are loaded (:func:`choose_free`). Every error names the
file and key."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from bayesarm.arms.dh import CONVENTIONS, FIELDS, Arm
from bayesarm.arms.serial import JOINT_TYPES, SerialArm
from bayesarm.arms.urdf import UrdfArm
from bayesarm.datasets.settings import ANGLE_UNITS, LENGTH_UNITS, unit
from bayesarm.datasets.urdf import read_urdf_arm
from bayesarm.errors import DataError, check_size, number
from bayesarm.measurements.dataset import Dataset

__all__ = ["ARM_KEYS", "AUTO", "choose_free", "free_setting", "load_arm"]

#: ``[arm] free = "auto"``: the arm's preferred maximal identifiable set.
AUTO = "auto"
#: [arm] keys of a joint table and of a URDF chain (the others are refused with either).
_TABLE_KEYS = {"convention", "angle_unit", "joints", "joint_types"}
_URDF_KEYS = {"urdf", "base_link", "tip_link"}
#: The fields every DH joint must state: a missing one is not silently 0 (beta, Hayati's extra
#: rotation of the generalized convention, defaults to 0).
_REQUIRED_FIELDS = ("alpha", "a", "d", "gamma")
#: Every key [arm] takes.
ARM_KEYS = {*_TABLE_KEYS, *_URDF_KEYS, "length_unit", "free", "tool"}


def free_setting(spec: dict, where: str):
    """``[arm] free``: a list of names, or "auto" (the default: :func:`_choose_free`)."""
    free = spec.get("free", AUTO)
    if free == AUTO:
        return AUTO
    if not isinstance(free, list) or not all(isinstance(f, str) for f in free):
        raise DataError(
            f"{where}: [arm] free must be a list of parameter names (such as 'a2', or "
            f"'elbow_joint.offset' for a URDF arm) or \"{AUTO}\", got {free!r}"
        )
    return free


def _tool(spec: dict, to_m: float, where: str) -> np.ndarray:
    tool = spec.get("tool", [0.0, 0.0, 0.0])
    if not isinstance(tool, list) or len(tool) != 3:
        raise DataError(f"{where}: [arm] tool must be a list of 3 numbers [x, y, z]")
    return np.array([_length(t, to_m, f"{where}: [arm] tool") for t in tool])


def _length(value, to_m: float, where: str) -> float:
    """A length of the arm's description, in m, refused beyond FAR_M."""
    return float(check_size(number(value, where) * to_m, where))


def _load_urdf_arm(spec: dict, folder: Path, where: str, free) -> UrdfArm:
    stray = sorted(set(spec) & _TABLE_KEYS)
    if stray:
        raise DataError(
            f"{where}: [arm] {', '.join(stray)} describe a joint table; a URDF arm takes urdf, "
            "base_link, tip_link, tool, length_unit and free"
        )
    for key in sorted(_URDF_KEYS):
        if not isinstance(spec.get(key), str) or not spec.get(key):
            raise DataError(
                f"{where}: [arm] {key} must be a "
                + ("file name" if key == "urdf" else "link name of the URDF")
                + f" (a string), got {spec.get(key)!r}"
            )
    to_m = unit(spec, "length_unit", LENGTH_UNITS, "m", f"{where}: [arm]")
    path = folder / spec["urdf"]
    tool = _tool(spec, to_m, where)
    label = f"{where}: [arm] urdf = {spec['urdf']!r}"
    try:
        arm = read_urdf_arm(
            path, spec["base_link"], spec["tip_link"], free=("tool.x",), tool=tool, name=label
        )
    except DataError as err:
        raise DataError(f"{label}: {err}") from None
    return _with_free(arm, free, where)


def _with_free(arm: SerialArm, free, where: str) -> SerialArm:
    if free == AUTO:
        return arm.with_free(arm.parameter_names())
    try:
        return arm.with_free(free)
    except DataError as err:
        raise DataError(f"{where}: [arm] free: {err}") from None


def load_arm(spec: dict, folder: Path, where: str) -> SerialArm:
    free = free_setting(spec, where)
    try:
        if "urdf" in spec:
            return _load_urdf_arm(spec, folder, where, free)
        return _load_table_arm(spec, where, free)
    except DataError as err:
        raise DataError(str(err)) from None


def _load_table_arm(spec: dict, where: str, free) -> Arm:
    stray = sorted(set(spec) & (_URDF_KEYS - {"urdf"}))
    if stray:
        raise DataError(f"{where}: [arm] {', '.join(stray)} apply with [arm] urdf = only")
    if "joints" not in spec:
        raise DataError(f'{where}: missing key(s) joints in [arm] (or give urdf = "...")')
    convention = spec.get("convention", "generalized-dh")
    if convention not in CONVENTIONS:
        raise DataError(
            f"{where}: [arm] convention = {convention!r}; expected one of {', '.join(CONVENTIONS)}"
        )
    to_m = unit(spec, "length_unit", LENGTH_UNITS, "m", f"{where}: [arm]")
    to_rad = unit(spec, "angle_unit", ANGLE_UNITS, "rad", f"{where}: [arm]")
    joints = spec["joints"]
    if not isinstance(joints, list) or not joints:
        raise DataError(f"{where}: [arm] joints must be a non-empty list of tables")
    table = np.zeros((len(joints), len(FIELDS)))
    for i, joint in enumerate(joints):
        at = f"{where}: [arm] joints[{i}]"
        if not isinstance(joint, dict):
            raise DataError(f"{at}: expected a table {{alpha=, a=, d=, gamma=, beta=}}")
        unknown = sorted(set(joint) - set(FIELDS))
        if unknown:
            raise DataError(f"{at}: unknown key(s) {', '.join(unknown)}; expected {FIELDS}")
        missing = [f for f in _REQUIRED_FIELDS if f not in joint]
        if missing:
            raise DataError(
                f"{at}: missing {', '.join(missing)}; every joint needs "
                f"{', '.join(_REQUIRED_FIELDS)} (beta may be left out: 0)"
            )
        for col, field in enumerate(FIELDS):
            value = joint.get(field, 0.0)
            if field in ("a", "d"):
                table[i, col] = _length(value, to_m, f"{at}.{field}")
            else:
                table[i, col] = number(value, f"{at}.{field}") * to_rad
    types = spec.get("joint_types", ["revolute"] * len(joints))
    if not isinstance(types, list) or len(types) != len(joints):
        raise DataError(
            f"{where}: [arm] joint_types must be a list of {len(joints)} of "
            f"{', '.join(JOINT_TYPES)} (one per joint), got {types!r}"
        )
    arm = Arm(
        nominal=table,
        free=("a1",),
        tool=_tool(spec, to_m, where),
        name=f"{where}: [arm]",
        convention=convention,
        joint_types=tuple(types),
    )
    return _with_free(arm, free, where)


def choose_free(dataset: Dataset) -> Dataset:
    """``free = "auto"``: a maximal identifiable set of the arm's parameters, in the arm's order
    of preference (:func:`bayesarm.analysis.identifiability.preferred_identifiable_set`)."""
    from bayesarm.analysis.identifiability import preferred_identifiable_set

    chosen = preferred_identifiable_set(dataset)
    if not chosen:
        raise DataError(f'{dataset.source}: [arm] free = "auto": the data identify no parameter')
    return dataset.with_arm(dataset.arm.with_free(chosen))
