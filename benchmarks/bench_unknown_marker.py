"""A real robot's hard case, simulated: an unknown marker, few postures, other sessions.

    python benchmarks/bench_unknown_marker.py [--drift-mrad 0 1] [--exact auto]

The PR2's torso and right arm (tests/data/urdf/pr2_right_arm.urdf: a prismatic joint and seven
revolute ones), every deviation drawn at 1 mm / 1 mrad, a marker (30, -20, 80) mm from the tool
frame declared at it (prior tool_sd_mm = 200; joint origins 2 mm, rotations and offsets
2 mrad), 0.9 mm of noise per coordinate: calibrated on 36 postures, judged on 126 from two
other "sessions" whose joint offsets have drifted by ``--drift-mrad`` (re-homing; 0: the same
arm). Per drift: free = "auto"'s choice of the tool point, then `bayesarm calibrate`'s
recommendation (PSIS k-hat, NUTS where it rejects FSBM) and every belief's held-out RMS (3-D,
mm) and +-2 sd coverage (per coordinate), with the seconds each step took. Writes
benchmarks/results/bench_unknown_marker.json.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import yourdfpy

from bayesarm import calibrate, load_dataset
from bayesarm.datasets.recipes import TRACKER_BASE
from bayesarm.datasets.simulate import simulate_points, write_simulated_points
from bayesarm.datasets.urdf import read_urdf_arm
from bayesarm.workflows.recommendation import recommend
from common import write_result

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


def campaign(folder: Path, drift_rad: float) -> Path:
    """The dataset: 36 calibration points from the true arm, 2 x 63 held out from drifted ones."""
    arm = read_urdf_arm(PR2, "base_footprint", "r_gripper_tool_frame", free=("tool.x",))
    arm = arm.with_free(arm.parameter_names())
    ranges = _ranges(arm)
    truth = 1e-3 * np.random.default_rng(21).standard_normal(arm.num_free)
    truth[[arm.free.index(f"tool.{c}") for c in "xyz"]] = MARKER_M
    offsets = [i for i, n in enumerate(arm.free) if n.endswith(".offset") and arm.units[i] == "rad"]
    write_simulated_points(
        folder, arm, truth, TRACKER_BASE, num_points=37, num_verification=1, noise_m=NOISE_M,
        seed=4, ranges=ranges, prior_toml=PRIOR, name="pr2-unknown-marker", auto_free=True,
    )  # fmt: skip
    rows = (folder / "points.csv").read_text().splitlines()[:37]  # header + 36
    held = []
    for session in (1, 2):
        drifted = truth.copy()
        rng = np.random.default_rng(100 + session)
        drifted[offsets] += drift_rad * rng.standard_normal(len(offsets))
        q, xyz = simulate_points(arm, drifted, TRACKER_BASE, 63, NOISE_M, seed=7 + session,
                                 ranges=ranges)  # fmt: skip
        for qi, xi in zip(q, xyz, strict=True):
            cells = [*(repr(float(v)) for v in xi * 1e3)]
            cells += [repr(float(v * 1e3)) if t == "prismatic" else repr(float(np.rad2deg(v)))
                      for v, t in zip(qi, arm.joint_types, strict=True)]  # fmt: skip
            held.append(cells)
    lines = rows + [",".join([str(37 + i), *c]) for i, c in enumerate(held)]
    (folder / "points.csv").write_text("\n".join(lines) + "\n")
    toml = (folder / "dataset.toml").read_text()
    start = toml.index("verification_points = [")
    end = toml.index("]", start) + 1
    ids = ", ".join(str(i) for i in range(37, 37 + len(held)))
    (folder / "dataset.toml").write_text(f"{toml[:start]}verification_points = [{ids}]{toml[end:]}")
    return folder


def run(drift_mrad: float, exact: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        ds = load_dataset(campaign(Path(tmp), drift_mrad * 1e-3))
        t1 = time.perf_counter()
        cal = calibrate(ds)
        t2 = time.perf_counter()
        rec = recommend(cal, exact=exact)
        t3 = time.perf_counter()
        beliefs = {}
        for name in ("nominal", "regression", "fsbm", "nuts"):
            if name not in rec.beliefs:
                continue
            pred = rec.predict(rec.beliefs[name], name)["points"]["verification"]
            beliefs[name] = {"rms_mm": pred.rms_error() * 1e3}
            if name in ("fsbm", "nuts"):
                beliefs[name]["coverage"] = pred.coverage()
        return {
            "drift_mrad": drift_mrad,
            "tool_free": all(f"tool.{c}" in ds.arm.free for c in "xyz"),
            "num_free": len(ds.arm.free),
            "recommendation": rec.recommendation,
            "held_out": beliefs,
            "seconds": {"load": t1 - t0, "calibrate": t2 - t1, "recommend": t3 - t2},
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drift-mrad", type=float, nargs="+", default=[0.0, 1.0])
    parser.add_argument("--exact", choices=("auto", "always", "never"), default="auto")
    args = parser.parse_args()
    runs = []
    for drift in args.drift_mrad:
        runs.append(run(drift, args.exact))
        r = runs[-1]
        print(f"drift {drift} mrad: recommended {r['recommendation']['recommended']}, "
              f"k-hat {r['recommendation']['checks']['psis_khat']:.2f}, held out {r['held_out']}, "
              f"{r['seconds']}")  # fmt: skip
    print(f"wrote {write_result('bench_unknown_marker', {'exact': args.exact, 'runs': runs})}")


if __name__ == "__main__":
    main()
