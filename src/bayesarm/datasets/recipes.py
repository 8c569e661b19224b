"""The recipes of the bundled simulated datasets: their arms, truths and designs.

``python -m bayesarm.datasets.recipes`` regenerates the bundled ``six_dof`` design (a UR5-like
arm in generalized DH with a 50 mm probe, 30 plate poses x 5 holes), the ``six_dof_tracker``
dataset (the same arm, 9 deviations, 60 tracker points of which 20 for verification), the
``six_dof_mixed`` one (the same arm and truth, 20 plate poses and 30 tracker points) and
``ur5e_tracker`` (the UR5e URDF, 80 tracker points) and ``pr2_mocap`` (a mobile manipulator
measured by motion capture on three days, with what a real robot has: :func:`write_pr2_mocap`),
with the simulators of :mod:`bayesarm.datasets.simulate`; the tests check that it reproduces the
shipped files.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bayesarm.arms.dh import Arm
from bayesarm.datasets.simulate import write_simulated_dataset, write_simulated_points

__all__ = [
    "SIX_DOF_FREE",
    "TRACKER_BASE",
    "TRACKER_TRUE_DEVIATION",
    "pr2_mocap_variant",
    "six_dof_arm",
    "ur5e_arm",
    "ur5e_true_deviation",
    "write_pr2_mocap",
    "write_six_dof_design",
    "write_six_dof_mixed",
    "write_six_dof_tracker",
    "write_ur5e_tracker",
]

#: UR5-like nominal table (alpha, a, d, gamma, beta; rad, m).
SIX_DOF_NOMINAL = np.array(
    [
        [np.pi / 2, 0.0, 0.089, 0.0, 0.0],
        [0.0, -0.425, 0.0, 0.0, 0.0],
        [0.0, -0.392, 0.0, 0.0, 0.0],
        [np.pi / 2, 0.0, 0.109, 0.0, 0.0],
        [-np.pi / 2, 0.0, 0.095, 0.0, 0.0],
        [0.0, 0.0, 0.082, 0.0, 0.0],
    ]
)
SIX_DOF_FREE = ("a2", "a3", "d4", "d5", "alpha2", "alpha3", "gamma2", "gamma3", "gamma4")
SIX_DOF_PRIOR = "sigma_mm = 0.5\nsigma_halfrange_mm = 0.2\n"


def six_dof_arm(free=None, convention: str = "generalized-dh") -> Arm:
    """The UR5-like arm with a probe 50 mm along the last z axis, nine deviations free."""
    nominal = SIX_DOF_NOMINAL
    if convention == "modified-dh":
        # The same kind of arm in Craig's form: row i holds alpha_{i-1}, a_{i-1}.
        nominal = np.c_[np.r_[0.0, nominal[:-1, 0]], np.r_[0.0, nominal[:-1, 1]], nominal[:, 2:]]
    return Arm(
        nominal=nominal,
        free=tuple(free or SIX_DOF_FREE),
        tool=np.array([0.0, 0.0, 0.05]),
        name="six-dof",
        convention=convention,
    )


#: The bundled tracker dataset's simulated truth (m, rad): deviations of SIX_DOF_FREE and the
#: instrument placement (rotation vector, translation).
TRACKER_TRUE_DEVIATION = np.array(
    [0.8e-3, -0.6e-3, 0.5e-3, -0.4e-3, 1.5e-3, -1.0e-3, 2.0e-3, -1.5e-3, 1.0e-3]
)
TRACKER_BASE = np.r_[
    Rotation.from_euler("xyz", [5.0, -10.0, 120.0], degrees=True).as_rotvec(), 2.1, -0.8, 0.35
]


def write_six_dof_tracker(folder: Path) -> Path:
    """The bundled points-only dataset: the six-dof arm measured by a laser tracker placed 2.3 m
    away, turned 120 deg (20 um per coordinate), true deviations ``TRACKER_TRUE_DEVIATION``."""
    arm = six_dof_arm()
    truth = ", ".join(
        f"{n} {v:+.4g}" for n, v in zip(arm.free, TRACKER_TRUE_DEVIATION, strict=True)
    )
    return write_simulated_points(
        folder,
        arm,
        TRACKER_TRUE_DEVIATION,
        TRACKER_BASE,
        num_points=60,
        num_verification=20,
        noise_m=20e-6,
        seed=1,
        prior_toml="sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n",
        name="six-dof-tracker",
        description=f"Simulated by bayesarm.datasets.simulate: true deviations (m, rad) {truth}",
    )


def write_six_dof_mixed(folder: Path) -> Path:
    """The bundled mixed dataset: the tracker dataset's arm and truth, seen both by an artifact
    (20 plate poses x 5 holes, encoder noise only: lengths to ~2 um) and by the tracker (30
    points at 20 um, 10 held out): two kinds of measurement, two noise levels."""
    arm = six_dof_arm()
    write_simulated_dataset(
        folder,
        arm,
        TRACKER_TRUE_DEVIATION,
        num_configs=20,
        num_holes=5,
        seed=3,
        prior_toml="sigma_mm = 0.002\nsigma_halfrange_mm = 0.001\n"
        "sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n",
        name="six-dof-mixed",
    )
    return write_simulated_points(
        folder,
        arm,
        TRACKER_TRUE_DEVIATION,
        TRACKER_BASE,
        num_points=30,
        num_verification=10,
        noise_m=20e-6,
        seed=4,
        add=True,
    )


def ur5e_arm():
    """The bundled UR5e URDF (ROS-Industrial's kinematics), world to tool0, a probe 100 mm out
    of the flange and off the last axis (a tracker target on an arm), every deviation free."""
    from bayesarm.datasets.bundled import BUNDLED
    from bayesarm.datasets.urdf import read_urdf_arm

    arm = read_urdf_arm(
        BUNDLED["ur5e-tracker"] / "ur5e.urdf", "world", "tool0", free=("tool.x",), tool=UR5E_TOOL
    )
    return arm.with_free(arm.parameter_names())


UR5E_TOOL = np.array([0.04, 0.03, 0.1])


def ur5e_true_deviation(arm) -> np.ndarray:
    """Every deviation of the UR5e drawn once (seed 7): 0.3 mm per translation and tool
    coordinate, 0.5 mrad per rotation and offset."""
    scale = np.where(arm.is_length(), 0.3e-3, 0.5e-3)
    return scale * np.random.default_rng(7).standard_normal(arm.num_free)


def write_ur5e_tracker(folder: Path) -> Path:
    """The bundled URDF dataset: the UR5e measured by a laser tracker (80 points at 20 um per
    coordinate, 25 held out), its truth every URDF deviation (:func:`ur5e_true_deviation`),
    readings by joint name, ``free = "auto"``."""
    arm = ur5e_arm()
    return write_simulated_points(
        folder,
        arm,
        ur5e_true_deviation(arm),
        TRACKER_BASE,
        num_points=80,
        num_verification=25,
        noise_m=20e-6,
        seed=5,
        prior_toml="xyz_sd_mm = 0.5\nrpy_sd_mrad = 1.0\noffset_sd_mrad = 1.0\ntool_sd_mm = 0.5\n"
        "sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n",
        name="ur5e-tracker",
        description="Simulated by bayesarm.datasets.simulate: every URDF deviation of the UR5e "
        "drawn at 0.3 mm / 0.5 mrad (ur5e_true_deviation)",
        auto_free=True,
    )


#: The PR2's torso and right arm with pr2_description's masses (the bundled example's URDF).
PR2_URDF = Path(__file__).parent / "pr2_mocap" / "pr2_right_arm.urdf"
#: Where the PR2's joints are driven in the example (torso m, the rest rad): inside the limits.
PR2_RANGES = np.array([[0.0, 0.3], [-2.1, 0.6], [-0.4, 1.2], [-3.6, 0.5], [-2.0, -0.1],
                       [-np.pi, np.pi], [-1.9, -0.1], [-np.pi, np.pi]])  # fmt: skip
#: The rigid body of motion-capture markers: A at PR2_MARKER_A from the tool frame (the point
#: nobody measured), B and C from A, in the tip link (m).
PR2_MARKER_A = np.array([0.03, -0.02, 0.08])
PR2_MARKERS = [("A", (0.0, 0.0, 0.0)), ("B", (0.06, 0.0, 0.02)), ("C", (0.0, -0.05, 0.04))]
#: The true joints' compliance (rad/(N m); the torso's m/N) and backlash (rad; m).
PR2_GIVE = np.array([0.0, 0.0, 3e-5, 5e-5, 4e-5, 5e-5, 6e-5, 5e-5])
PR2_BACKLASH = np.array([0.0, *[0.2e-3] * 7])
PR2_PRIOR = (
    "xyz_sd_mm = 1\nrpy_sd_mrad = 1\noffset_sd_mrad = 1\noffset_sd_mm = 1\ntool_sd_mm = 200\n"
    "sigma_points_mm = 0.3\nsigma_points_halfrange_mm = 0.2\n"
    "session_offset_sd_mrad = 0.5\nsession_offset_sd_mm = 0.5\n"
    "session_base_rotation_sd_mrad = 1\nsession_base_translation_sd_mm = 1\n"
)


def pr2_arm(free=("tool.x", "tool.y", "tool.z")):
    from bayesarm.datasets.urdf import read_urdf_arm

    return read_urdf_arm(PR2_URDF, "base_footprint", "r_gripper_tool_frame", free=free)


def pr2_truth(arm) -> np.ndarray:
    """Every URDF deviation of the PR2 drawn once (seed 21) at 0.5 mm / 0.5 mrad, the tool
    point at PR2_MARKER_A."""
    scale = np.where(arm.is_length(), 0.5e-3, 0.5e-3)
    truth = scale * np.random.default_rng(21).standard_normal(arm.num_free)
    truth[[arm.free.index(f"tool.{c}") for c in "xyz"]] = PR2_MARKER_A
    return truth


def write_pr2_mocap(folder: Path, new_days: int = 1) -> Path:
    """The bundled realistic example: a PR2 (prismatic torso, seven revolute joints; its
    published kinematics and masses) measured by motion capture, simulated with what a real
    robot has and a geometric model lacks. Every URDF deviation drawn at 0.5 mm / 0.5 mrad; a
    rigid body of three markers (PR2_MARKERS) at a point of the hand nobody measured (declared at
    the tool frame with ``tool_sd_mm = 200``), each occluded at a posture with probability 0.1;
    joints that give under gravity (PR2_GIVE, the true arm's loads) and have 0.2 mrad of
    backlash (a side drawn per posture); 20 urad of encoder noise; 0.3 mm of noise per
    coordinate; three days of 40 postures, days 2 and 3 re-homed (every joint's zero moved at
    0.5 mrad; the torso's at 0.5 mm) and the capture system set up again (1 mrad, 1 mm).
    Calibrated on days 1 and 2, judged on day 3 (a new day); ``new_days`` > 1 adds further new
    days drawn alike (day4, ...: one held-out day is one draw of a day's effects, so a coverage
    measured on it is one draw too), the first three days unchanged. ``[compliance]`` on,
    ``free = "auto"``."""
    arm = pr2_arm()
    arm = arm.with_free(arm.parameter_names())
    rng = np.random.default_rng(22)
    days = [("day1", 40, None, None)]
    held = [f"day{k}" for k in range(3, 3 + new_days)]
    for name in ("day2", *held):
        offsets = 0.5e-3 * rng.standard_normal(arm.num_joints)
        motion = 1e-3 * rng.standard_normal(6)
        days.append((name, 40, offsets, motion))
    out = write_simulated_points(
        folder,
        arm,
        pr2_truth(arm),
        TRACKER_BASE,
        noise_m=0.3e-3,
        reading_noise_rad=20e-6,
        seed=23,
        prior_toml=PR2_PRIOR,
        name="pr2-mocap",
        description="Simulated by bayesarm.datasets.recipes.write_pr2_mocap: a PR2 measured by "
        "motion capture on three days (unknown marker body, compliance, backlash, re-homing, "
        "a moved capture system)",
        ranges=PR2_RANGES,
        auto_free=True,
        sessions=days,
        verification_sessions=held,
        markers=PR2_MARKERS,
        missing=0.1,
        compliance=(PR2_GIVE, 0.0),
        backlash=PR2_BACKLASH,
    )
    with (out / "dataset.toml").open("a") as fh:
        fh.write('[compliance]\njoints = "auto"\n')
    return out


def pr2_mocap_variant(
    folder: Path,
    markers: bool = True,
    compliance: bool = True,
    sessions: bool = True,
    marker_given: bool = False,
    new_days: int = 1,
) -> Path:
    """pr2-mocap written to ``folder`` as one of the models a user would try: every marker of the
    body or marker A's rows only, with or without ``[compliance]`` and the session model (off:
    ``[sessions] offsets = false, base = false``), the marker's point unknown (``tool_sd_mm``
    200) or given (its true point, 0.05 mm); ``new_days`` held-out days (the bundled copy for
    one, :func:`write_pr2_mocap` for more). Used by benchmarks/bench_realistic.py and
    notebooks/07_real_robot.ipynb."""
    from bayesarm.datasets.bundled import BUNDLED  # it imports this module

    folder = Path(folder)
    if new_days == 1:
        shutil.copytree(BUNDLED["pr2-mocap"], folder)
    else:
        write_pr2_mocap(folder, new_days)
    toml = folder / "dataset.toml"
    text = toml.read_text()
    if not compliance:
        text = text.replace('[compliance]\njoints = "auto"\n', "")
    if not sessions:
        text += "[sessions]\noffsets = false\nbase = false\n"
    if marker_given:
        tool = ", ".join(repr(float(v)) for v in PR2_MARKER_A)
        text = text.replace("tool = [0.0, 0.0, 0.0]", f"tool = [{tool}]")
        text = text.replace("tool_sd_mm = 200", "tool_sd_mm = 0.05")
    toml.write_text(text)
    if not markers:
        csv = folder / "points.csv"
        lines = csv.read_text().splitlines()
        keep = [lines[0]] + [row for row in lines[1:] if row.endswith(",A")]
        csv.write_text("\n".join(keep) + "\n")
    return folder


def write_six_dof_design(folder: Path) -> Path:
    """The bundled six-joint validation design (nominal arm, seed 0)."""
    arm = six_dof_arm()
    return write_simulated_dataset(
        folder,
        arm,
        np.zeros(arm.num_free),
        num_configs=30,
        num_holes=5,
        seed=0,
        prior_toml=SIX_DOF_PRIOR,
        name="six-dof",
    )


if __name__ == "__main__":
    here = Path(__file__).parent
    for out in (
        write_six_dof_design(here / "six_dof"),
        write_six_dof_tracker(here / "six_dof_tracker"),
        write_six_dof_mixed(here / "six_dof_mixed"),
        write_ur5e_tracker(here / "ur5e_tracker"),
        write_pr2_mocap(here / "pr2_mocap"),
    ):
        print(f"wrote {out}")
