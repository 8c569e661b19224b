"""Writing datasets to edit: an arm table in the dataset format, and a commented template made
from a bundled dataset (``bayesarm init``)."""

from __future__ import annotations

from pathlib import Path

from bayesarm.datasets.bundled import BUNDLED
from bayesarm.errors import DataError
from bayesarm.files import write_files
from bayesarm.kinematics import FIELDS, Arm

__all__ = ["arm_to_toml", "write_template"]


def arm_to_toml(arm: Arm, *, header: str = "") -> str:
    """An ``[arm]`` table (m, rad) that :func:`load_dataset` reads back, via ``[arm] file =``.

    ``header`` is written as leading comment lines (provenance).
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += [
        "[arm]",
        f'convention = "{arm.convention}"   # see bayesarm.kinematics',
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
    return "\n".join(lines) + "\n"


_TEMPLATE_HEADER = """\
# A bayesarm dataset: this file, artifact.csv (hole,x,y,z) and readings.csv
# (configuration,hole,q1..qn), and/or points.csv (point,x,y,z,q1..qn). Written by `bayesarm init`
# from a bundled dataset, so it runs as it is (`bayesarm calibrate THIS_FOLDER --out out`);
# replace the values with your arm's.
#
# [arm]      the nominal joint table, one { alpha, a, d, gamma, beta } per joint, in
#            length_unit / angle_unit; `free` lists the deviations to calibrate (names: field +
#            joint number); `tool` is the probe centre in the last frame. `bayesarm identify`
#            tells which parameters your data can identify. Or: file = "arm.toml".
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


def write_template(folder: str | Path, example: str = "paper") -> list[Path]:
    """Write a dataset to edit into ``folder``: a bundled dataset (``example``, a name in
    :data:`BUNDLED`; the paper's by default, ``"six-dof-tracker"`` for points) with a commented
    header. Raises ``FileExistsError`` rather than overwrite any of its files.
    """
    if example not in BUNDLED:
        raise DataError(f"no bundled dataset {example!r}; expected one of {', '.join(BUNDLED)}")
    source = BUNDLED[example]
    out = Path(folder)
    names = sorted(p.name for p in source.iterdir() if p.suffix in (".toml", ".csv"))
    existing = [n for n in names if (out / n).exists()]
    if existing:
        raise FileExistsError(f"{out}: {', '.join(existing)} already exist; not overwritten")
    files = {n: (source / n).read_bytes() for n in names}
    files["dataset.toml"] = _TEMPLATE_HEADER.encode() + files["dataset.toml"]
    return write_files(out, files)
