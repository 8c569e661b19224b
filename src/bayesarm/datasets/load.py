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
    [artifact] file = "artifact.csv" (columns hole,x,y,z), unit = "m"|"mm",
               hole_axis = [x, y, z] (optional: every hole's axis, for seating-anisotropic)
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
    [encoder]  joints = "auto"|[joint names], harmonics = [1] (per revolution): the revolute
               joints' readings off by sinusoids of their angle (:mod:`bayesarm.model.encoders`;
               [prior] encoder_sd_urad)
    [sessions] offsets = true|false|[joint names] (joint zeros that move between sessions: all by
               default), base = true|false (the base frame moves between sessions; default
               true): the session model of points from two or more sessions
               (:mod:`bayesarm.model.sessions`; its sds are [prior] session_*)
    [split]    verification_holes = [...], verification_pairs = [[hole, hole], ...],
               verification_points = [...], verification_sessions = ["day3", ...]
    [errors]   model = "iid"|"seating"|"seating-scale"|"seating-anisotropic"|"student-t"
               (how values err: independently, with a shared error per seating of the probe,
               :mod:`bayesarm.model.seating`, with seatings and a scale error per
               configuration, or with seatings whose error along the hole's axis has an sd of
               its own (lengths; needs [artifact] hole_axis); heavy-tailed per measurement,
               any kind, :mod:`bayesarm.model.student`), floor_mm = smallest sd of a length (seating
               models; default 0.001), nu = the Student-t's degrees of freedom (> 2; default 4),
               certificate_sd_mm = the sd of a certified hole coordinate (lengths under any
               model: the holes' errors as random effects, :mod:`bayesarm.model.holes`)

Under the seating error model ``[prior]`` takes length_noise_mm, length_noise_halfrange_mm,
seating_sd_mm and seating_sd_halfrange_mm instead of sigma_mm and sigma_halfrange_mm; under
seating-scale also scale_mm_per_m and scale_halfrange_mm_per_m (a placement's scale error, mm
per m of length); under seating-anisotropic also axial_sd_mm and axial_sd_halfrange_mm (the
seating error along the hole's axis).

A dataset has artifact + readings (lengths), points, or both. With points, ``[prior]`` also takes
base_rotation_sd_rad, base_translation_sd_m (the unknown instrument placement), sigma_points_mm
and sigma_points_halfrange_mm (noise of one coordinate): each kind's prior settings are its
:attr:`bayesarm.model.term.Term.prior_defaults` (see
:func:`bayesarm.model.priors.make_prior`).
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

from bayesarm.datasets.arm_table import ARM_KEYS, AUTO, choose_free, free_setting, load_arm
from bayesarm.datasets.bundled import BUNDLED, PAPER_DATASET
from bayesarm.datasets.measurement_files import data_file, load_lengths, load_points
from bayesarm.datasets.settings import (
    check_keys,
    error_settings,
    prior_settings,
)
from bayesarm.datasets.text import read_text
from bayesarm.errors import DataError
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
    "encoder",
)
_SCHEMA = {
    "": {"name", "description", *_TABLES},
    "arm": ARM_KEYS,
    "prior": {*KINEMATIC_DEFAULTS, "encoder_resolution_rad", *set().union(*_KIND_PRIOR.values())},
    "artifact": {"file", "unit", "hole_axis"},
    "readings": {"file", "unit", "prismatic_unit"},
    "points": {"file", "unit", "angle_unit", "prismatic_unit"},
    "split": {
        "verification_holes",
        "verification_pairs",
        "verification_points",
        "verification_sessions",
    },
    "errors": {"model", "floor_mm", "nu", "certificate_sd_mm"},
    "sessions": {"offsets", "base"},
    "markers": {"reference"},
    "compliance": {"joints", "payload_kg", "gravity"},
    "encoder": {"joints", "harmonics"},
}
_REQUIRED = {"": {"arm"}}


def _check_keys(table: dict, section: str, where: str) -> None:
    label = f"[{section}]" if section else "top level"
    check_keys(table, _SCHEMA[section], label, where, _REQUIRED.get(section, ()))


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
        arm_path = data_file(arm_spec, "arm", "", folder, where)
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
    fields = load_lengths(spec, folder, arm, where) if has_lengths else {}
    if "points" in spec:
        fields.update(load_points(spec, folder, arm, where))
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
        encoder_settings=dict(spec["encoder"]) if "encoder" in spec else None,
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
