"""Writing datasets to edit: an arm table in the dataset format, and a commented template made
from a bundled dataset (``bayesarm init``)."""

from __future__ import annotations

import json
from pathlib import Path

from bayesarm.arms.dh import FIELDS
from bayesarm.arms.serial import SerialArm
from bayesarm.arms.urdf import UrdfArm
from bayesarm.datasets.bundled import BUNDLED
from bayesarm.errors import DataError
from bayesarm.files import write_files

__all__ = ["arm_to_toml", "write_template"]


def arm_to_toml(
    arm: SerialArm, *, header: str = "", urdf: str | None = None, free: bool = True
) -> str:
    """An ``[arm]`` table (m, rad) that :func:`load_dataset` reads back, via ``[arm] file =``.

    ``header`` is written as leading comment lines (provenance). A URDF arm's table names its
    file: ``urdf`` (default: the file it was read from, by name, beside the table); its zero
    offsets must be 0 (a calibrated arm's are folded into the file it is written with:
    :func:`bayesarm.datasets.urdf.calibrated_urdf`). Without ``free``, the table leaves the
    free set to ``free = "auto"`` (a URDF arm's default).
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    if isinstance(arm, UrdfArm):
        return "\n".join([*lines, *_urdf_arm_lines(arm, urdf, free)]) + "\n"
    lines += [
        "[arm]",
        f'convention = "{arm.convention}"   # see bayesarm.arms.dh',
        'length_unit = "m"',
        'angle_unit = "rad"',
        "free = [" + ", ".join(f'"{n}"' for n in arm.free) + "]",
        "tool = [" + ", ".join(repr(float(v)) for v in arm.tool) + "]",
        "joints = [",
    ]
    for row in arm.nominal:
        cells = ", ".join(f"{f} = {float(v)!r}" for f, v in zip(FIELDS, row, strict=True))
        lines.append(f"  {{ {cells} }},")
    lines.append("]")
    if "prismatic" in arm.joint_types:
        lines.append("joint_types = [" + ", ".join(f'"{t}"' for t in arm.joint_types) + "]")
    return "\n".join(lines) + "\n"


def _urdf_arm_lines(arm: UrdfArm, urdf: str | None, free: bool) -> list[str]:
    lines = [
        "[arm]",
        f"urdf = {json.dumps(urdf or Path(arm.source).name)}",
        f"base_link = {json.dumps(arm.base_link)}",
        f"tip_link = {json.dumps(arm.tip_link)}",
        'length_unit = "m"',
        "tool = [" + ", ".join(repr(float(v)) for v in arm.tool) + "]   # in tip_link",
    ]
    if free:
        return [*lines, "free = [" + ", ".join(json.dumps(n) for n in arm.free) + "]"]
    return [*lines, '# free = "auto" (the default): a maximal identifiable set, see README']


_TEMPLATE_HEADER = """\
# A bayesarm dataset: this file, artifact.csv (hole,x,y,z) and readings.csv
# (configuration,hole,q1..qn), and/or points.csv (point,x,y,z,q1..qn). Written by `bayesarm init`
# from a bundled dataset, so it runs as it is (`bayesarm calibrate THIS_FOLDER --out out`);
# replace the values with your arm's.
#
# [arm]      the nominal joint table, one { alpha, a, d, gamma, beta } per joint, in
#            length_unit / angle_unit; `free` lists the deviations to calibrate (names: field +
#            joint number; free = "auto" or no `free`: a maximal identifiable set); `tool` is
#            the probe centre in the last frame; joint_types = ["revolute", "prismatic", ...]
#            for prismatic joints. `bayesarm identify` tells which parameters your data can
#            identify. Or: file = "arm.toml". Or a URDF: `bayesarm init --example ur5e-tracker`.
# [prior]    sds of length (mm) and angle (rad) deviations, the central length sd sigma_mm with
#            its +-2 sd half-range, and the correlation rho within lengths and within angles.
# [artifact] hole coordinates in `unit`; [readings] encoder readings in `unit` (rad or deg), one
#            row per (configuration, hole) measured; a configuration may miss holes.
# [split]    holes reserved for verification: every length that involves one is verification.
# [points]   (optional; with or instead of [artifact] + [readings]) probe positions measured by a
#            laser tracker / CMM in its own frame: file = "points.csv" (point,x,y,z,q1..qn),
#            unit = "mm", angle_unit = "deg"; [split] verification_points = [...] holds some
#            out; the instrument's placement (base transform) is estimated with the arm.
#
"""


_URDF_TEMPLATE_HEADER = """\
# A bayesarm dataset of an arm described by a URDF: this file, the URDF and points.csv
# (point,x,y,z, then one reading per movable joint, the columns named by joint or q1..qn in
# chain order) and/or artifact.csv + readings.csv. Written by `bayesarm init` from a bundled
# dataset, so it runs as it is (`bayesarm calibrate THIS_FOLDER --out out`).
#
# For your arm, edit two lines: [arm] urdf = "your_robot.urdf" (meshes are not read), and
# base_link / tip_link (the chain between them is calibrated; fixed joints fold in). `tool` is
# the probe centre in tip_link (length_unit). Without `free`, every deviation of the URDF is
# examined (per movable joint its origin's x, y, z, roll, pitch, yaw and its zero offset, and
# the tool point) and a maximal identifiable set is calibrated (`bayesarm identify` shows it);
# or list them: free = ["elbow_joint.offset", ...].
# [prior]    sds by group: xyz_sd_mm, rpy_sd_mrad, offset_sd_mrad (offset_sd_mm for prismatic
#            joints), tool_sd_mm; per parameter: sd = {"elbow_joint.offset" = 0.001} (m, rad).
# [points]   probe positions by a laser tracker / CMM in its own frame, unit of x, y, z; readings
#            in angle_unit (prismatic joints in prismatic_unit); its placement is estimated.
# [split]    points held out for verification.
#
"""


def write_template(folder: str | Path, example: str = "paper") -> list[Path]:
    """Write a dataset to edit into ``folder``: a bundled dataset (``example``, a name in
    :data:`BUNDLED`; the paper's by default, ``"six-dof-tracker"`` for points) with a commented
    header. Raises ``FileExistsError`` rather than overwrite any of its files.
    """
    if example not in BUNDLED:
        raise DataError(f"no bundled dataset {example!r}; expected one of {', '.join(BUNDLED)}")
    source = BUNDLED[example]
    out = Path(folder)
    names = sorted(p.name for p in source.iterdir() if p.suffix in (".toml", ".csv", ".urdf"))
    existing = [n for n in names if (out / n).exists()]
    if existing:
        raise FileExistsError(f"{out}: {', '.join(existing)} already exist; not overwritten")
    files = {n: (source / n).read_bytes() for n in names}
    header = _URDF_TEMPLATE_HEADER if b"\nurdf = " in files["dataset.toml"] else _TEMPLATE_HEADER
    files["dataset.toml"] = header.encode() + files["dataset.toml"]
    return write_files(out, files)
