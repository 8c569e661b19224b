"""A real robot's hard case, simulated: an unknown marker, few postures, other sessions.

    python benchmarks/bench_unknown_marker.py [--drift-mrad 0 1] [--exact auto]
        [--sessions on off] [--stated-mrad 0.5] [--markers 1] [--name bench_unknown_marker]

The PR2's torso and right arm (tests/data/urdf/pr2_right_arm.urdf: a prismatic joint and seven
revolute ones), every deviation drawn at 1 mm / 1 mrad, a marker (30, -20, 80) mm from the tool
frame declared at it (prior tool_sd_mm = 200; joint origins 2 mm, rotations and offsets
2 mrad), 0.9 mm of noise per coordinate: calibrated on 36 postures of day1, judged on 126
from day2 and day3 (a ``session`` column) whose joint offsets have drifted by ``--drift-mrad``
(re-homing; 0: the same arm), with the session model on (its offsets' between-session sd
stated as ``--stated-mrad``) and off. Per case: free = "auto"'s choice of the tool point, then
`bayesarm calibrate`'s recommendation (PSIS k-hat, NUTS where it rejects FSBM) and every
belief's held-out RMS (3-D, mm) and +-2 sd coverage (per coordinate), with the seconds each
step took. With ``--markers 3`` (or 2, 4), a rigid body of markers instead of one: the first at
the unknown point, the others at (60, 0, 20), (0, -50, 40), (-40, 30, 10) mm from it in the tip
link, each but the first occluded at a posture with probability 0.1 (a ``marker`` column;
their points unknown too, bayesarm.model.markers). Writes benchmarks/results/NAME.json.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yourdfpy

from bayesarm import load_dataset
from bayesarm.datasets.recipes import TRACKER_BASE
from bayesarm.datasets.simulate import write_simulated_points
from bayesarm.datasets.urdf import read_urdf_arm
from common import point_figures, timed_calibration, write_result

PR2 = Path(__file__).parents[1] / "tests" / "data" / "urdf" / "pr2_right_arm.urdf"
MARKER_M = np.array([0.03, -0.02, 0.08])
NOISE_M = 0.9e-3
PRIOR = (
    "xyz_sd_mm = 2\nrpy_sd_mrad = 2\noffset_sd_mrad = 2\noffset_sd_mm = 2\ntool_sd_mm = 200\n"
    "sigma_points_mm = 1.0\nsigma_points_halfrange_mm = 0.8\n"
)


def _ranges(arm) -> np.ndarray:
    robot = yourdfpy.URDF.load(str(PR2), build_scene_graph=False, load_meshes=False)
    out = []
    for name in arm.joint_names:
        joint = robot.joint_map[name]
        cont = joint.type == "continuous"
        out.append((-np.pi, np.pi) if cont else (joint.limit.lower, joint.limit.upper))
    return np.array(out)


#: The rigid body of markers, from the first (at MARKER_M from the tool frame), m.
BODY = [
    ("A", (0, 0, 0)),
    ("B", (0.06, 0, 0.02)),
    ("C", (0, -0.05, 0.04)),
    ("D", (-0.04, 0.03, 0.01)),
]


def campaign(
    folder: Path, drift_rad: float, sessions: str, stated_mrad: float | None, markers: int = 1
) -> Path:
    """The dataset: 36 calibration points of day1 from the true arm, 2 x 63 held out from
    days whose joint zeros have drifted (a ``session`` column; ``sessions`` "off" switches the
    session model off, ``stated_mrad`` the prior's between-session sd of the offsets)."""
    arm = read_urdf_arm(PR2, "base_footprint", "r_gripper_tool_frame", free=("tool.x",))
    arm = arm.with_free(arm.parameter_names())
    truth = 1e-3 * np.random.default_rng(21).standard_normal(arm.num_free)
    truth[[arm.free.index(f"tool.{c}") for c in "xyz"]] = MARKER_M
    revolute = ~arm.prismatic
    days = [("day1", 36, None, None)]
    for k in (2, 3):
        shift = drift_rad * np.random.default_rng(100 + k).standard_normal(arm.num_joints)
        days.append((f"day{k}", 63, shift * revolute, None))
    prior = PRIOR
    if stated_mrad is not None:
        prior += f"session_offset_sd_mrad = {stated_mrad}\n"
    write_simulated_points(
        folder, arm, truth, TRACKER_BASE, noise_m=NOISE_M, seed=4, ranges=_ranges(arm),
        prior_toml=prior, name="pr2-unknown-marker", auto_free=True, sessions=days,
        verification_sessions=("day2", "day3"), markers=BODY[:markers] if markers > 1 else None,
        missing=0.1,
    )  # fmt: skip
    if sessions == "off":
        with (folder / "dataset.toml").open("a") as fh:
            fh.write("[sessions]\noffsets = false\nbase = false\n")
    return folder


def run(drift_mrad: float, exact: str, sessions: str, stated_mrad: float | None, markers: int):
    with tempfile.TemporaryDirectory() as tmp:
        ds, rec, seconds = timed_calibration(
            lambda: load_dataset(
                campaign(Path(tmp), drift_mrad * 1e-3, sessions, stated_mrad, markers)
            ),
            exact,
        )
        return {
            "markers": markers,
            "num_calibration_rows": ds.point_data("calibration").num_points,
            "drift_mrad": drift_mrad,
            "session_model": sessions,
            "stated_offset_sd_mrad": stated_mrad if stated_mrad is not None else 0.5,
            "tool_free": all(f"tool.{c}" in ds.arm.free for c in "xyz"),
            "num_free": len(ds.arm.free),
            "recommendation": rec.recommendation,
            "held_out": point_figures(rec, "verification"),
            "seconds": seconds,
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drift-mrad", type=float, nargs="+", default=[0.0, 1.0])
    parser.add_argument("--exact", choices=("auto", "always", "never"), default="auto")
    parser.add_argument("--sessions", choices=("on", "off"), nargs="+", default=["on", "off"])
    parser.add_argument("--stated-mrad", type=float, nargs="+", default=[0.5])
    parser.add_argument("--markers", type=int, nargs="+", default=[1], choices=(1, 2, 3, 4))
    parser.add_argument("--name", default="bench_unknown_marker")
    args = parser.parse_args()
    runs = []
    cases = [
        (d, s, m, k)
        for k in args.markers
        for d in args.drift_mrad
        for s in args.sessions
        for m in args.stated_mrad
    ]
    for drift, sessions, stated, markers in cases:
        if sessions == "off" and stated != args.stated_mrad[0]:
            continue  # the stated sd is not used without the session model
        runs.append(run(drift, args.exact, sessions, stated, markers))
        r = runs[-1]
        print(f"{markers} marker(s), drift {drift} mrad, sessions {sessions} "
              f"(stated {stated} mrad): "
              f"recommended {r['recommendation']['recommended']}, "
              f"k-hat {r['recommendation']['checks']['psis_khat']:.2f}, held out {r['held_out']}, "
              f"{r['seconds']}")  # fmt: skip
    print(f"wrote {write_result(args.name, {'exact': args.exact, 'runs': runs})}")


if __name__ == "__main__":
    main()
