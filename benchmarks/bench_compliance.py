"""Joint compliance on one day: a geometric model against one with ``[compliance]``.

    python benchmarks/bench_compliance.py [--noise-mm 0.1] [--points 60]

The PR2 of the bundled realistic example (its masses; bayesarm.datasets.recipes.pr2_arm),
every URDF deviation drawn at 1 mm / 1 mrad, the marker's point unknown (``tool_sd_mm = 200``,
``free = "auto"``), joints that give under gravity as in pr2-mocap (PR2_GIVE, the true arm's
loads), ``--points`` calibration postures and 100 held out on the same day, ``--noise-mm`` per
coordinate. Per model: held-out RMS (3-D, mm), coverage of +-2 sd bounds per coordinate, the
compliances found with their sds (urad/(N m)), seconds. Writes
benchmarks/results/bench_compliance.json.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from bayesarm import calibrate, load_dataset
from bayesarm.datasets.recipes import PR2_GIVE, PR2_MARKER_A, PR2_RANGES, TRACKER_BASE, pr2_arm
from bayesarm.datasets.simulate import write_simulated_points
from common import write_result

PRIOR = (
    "xyz_sd_mm = 2\nrpy_sd_mrad = 2\noffset_sd_mrad = 2\noffset_sd_mm = 2\ntool_sd_mm = 200\n"
    "sigma_points_mm = {noise}\nsigma_points_halfrange_mm = {half}\n"
)


def run(compliance: bool, noise_mm: float, points: int) -> dict:
    arm = pr2_arm()
    arm = arm.with_free(arm.parameter_names())
    truth = 1e-3 * np.random.default_rng(21).standard_normal(arm.num_free)
    truth[[arm.free.index(f"tool.{c}") for c in "xyz"]] = PR2_MARKER_A
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_simulated_points(
            folder, arm, truth, TRACKER_BASE, noise_m=noise_mm * 1e-3, seed=4,
            ranges=PR2_RANGES, num_points=points + 100, num_verification=100,
            prior_toml=PRIOR.format(noise=noise_mm, half=0.8 * noise_mm), name="pr2-compliance",
            auto_free=True, compliance=(PR2_GIVE, 0.0),
        )  # fmt: skip
        if compliance:
            with (folder / "dataset.toml").open("a") as fh:
                fh.write("[compliance]\n")
        t0 = time.perf_counter()
        cal = calibrate(load_dataset(folder))
        seconds = time.perf_counter() - t0
    pred = cal.predictions["fsbm"]["points"]
    out = {
        "compliance": compliance,
        "rms_mm": {s: pred[s].rms_error() * 1e3 for s in pred},
        "coverage": {s: pred[s].coverage() for s in pred},
        "seconds": seconds,
    }
    if compliance:
        block = cal.fsbm.block("compliance")
        names = cal.model.layout.block("compliance").names
        joints = [n.split(".")[0] for n in names]
        true = PR2_GIVE[[cal.model.arm.joint_names.index(j) for j in joints]]
        out["found_urad_per_nm"] = {
            j: {"mean": m * 1e6, "sd": s * 1e6, "true": t * 1e6}
            for j, m, s, t in zip(joints, block.mean, block.sd, true, strict=True)
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--noise-mm", type=float, default=0.1)
    parser.add_argument("--points", type=int, default=60)
    args = parser.parse_args()
    runs = [run(on, args.noise_mm, args.points) for on in (False, True)]
    for r in runs:
        print(r)
    info = {"noise_mm": args.noise_mm, "points": args.points, "runs": runs}
    print(f"wrote {write_result('bench_compliance', info)}")


if __name__ == "__main__":
    main()
