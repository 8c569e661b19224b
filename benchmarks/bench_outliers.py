"""Outliers: iid errors against the Student-t model on contaminated data, points and lengths.

    python benchmarks/bench_outliers.py [--fractions 0 0.05 0.1 0.2] [--outlier-mm 1]

Points: the six-joint tracker arm (bayesarm.datasets.recipes.six_dof_arm, its true deviation),
60 calibration points and 40 held out at 20 um per coordinate; each measured position, with
probability ``fraction``, off by a further ``--outlier-mm`` per coordinate (a beam that clipped
an edge). Lengths: the same arm on a 5-hole plate, 30 placements (the last hole held out),
encoder noise 2 urad and a 20 um seating error; each seating, with probability ``fraction``,
off by ``--outlier-mm`` per coordinate more (a probe on a burr).

Per case and error model: how far the calibrated arm is from the true one (points: RMS 3-D
distance of the predicted held-out positions from the true ones; lengths: RMS error of the
distances between 200 random pairs of probe positions, the part of the arm a length sees), the
deviations' z-scores against the truth (RMS), coverage of the held-out values by +-2 sd,
the outliers the model names (Student-t) against the ones simulated, seconds. Writes
benchmarks/results/bench_outliers.json.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from bayesarm import calibrate, length_residuals, load_dataset
from bayesarm.datasets.recipes import TRACKER_BASE, TRACKER_TRUE_DEVIATION, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_dataset, write_simulated_points
from common import write_result

POINTS_PRIOR = "sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.015\n"
LENGTHS_PRIOR = "sigma_mm = 0.05\nsigma_halfrange_mm = 0.045\n"


def _z_rms(cal) -> float:
    idx = cal.model.layout.slice("deviation")
    z = (cal.fsbm.mean[idx] - TRACKER_TRUE_DEVIATION) / cal.fsbm.sd[idx]
    return float(np.sqrt(np.mean(z**2)))


def _entry(cal, seconds: float, key: str, good) -> dict:
    """``good``: (n,) bool, the held-out measurements that are not simulated outliers."""
    pred = cal.predictions["fsbm"][key]["verification"]
    noise = cal.model.term(key)
    levels = noise.describe_noise(np.asarray(cal.fsbm.block(noise.noise).mean))
    out = {
        "deviation_z_rms": _z_rms(cal),
        "coverage_verification": pred.coverage(),
        "coverage_verification_good": float(np.mean(pred.covered[good])),
        "rms_verification_mm": pred.rms_error() * 1e3,
        "noise": levels,
        "seconds": seconds,
    }
    found = cal.outliers(cal.fsbm).get(key)
    if found is not None:
        out["outliers_named"] = {s: [o.ids[i] for i in o.found] for s, o in found.items()}
    return out


def points_case(fraction: float, outlier_mm: float, models) -> dict:
    arm = six_dof_arm()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        folders = {}
        for name, noise, outliers in (
            ("data", 20e-6, (fraction, outlier_mm * 1e-3) if fraction else None),
            ("truth", 0.0, None),
        ):
            folders[name] = write_simulated_points(
                Path(tmp) / name, arm, TRACKER_TRUE_DEVIATION, TRACKER_BASE, num_points=100,
                num_verification=40, noise_m=noise, seed=5, prior_toml=POINTS_PRIOR,
                outliers=outliers,
            )  # fmt: skip
        data = load_dataset(folders["data"])
        truth = load_dataset(folders["truth"])
        true_xyz = np.asarray(truth.measurements("verification")["points"].xyz)
        moved = np.linalg.norm(
            np.asarray(data.measurements("all")["points"].xyz)
            - np.asarray(truth.measurements("all")["points"].xyz),
            axis=-1,
        )
        out["simulated_outliers"] = int(np.sum(moved > 10 * 20e-6))
        good = moved[-40:] <= 10 * 20e-6
        for model in models:
            t0 = time.perf_counter()
            cal = calibrate(data.with_error_model(model))
            entry = _entry(cal, time.perf_counter() - t0, "points", good)
            mean = cal.predictions["fsbm"]["points"]["verification"].mean
            entry["arm_error_mm"] = float(np.sqrt(np.mean(np.sum((mean - true_xyz) ** 2, -1))))
            entry["arm_error_mm"] *= 1e3
            out[model] = entry
    return out


def _pair_error(arm, fitted, truth, rng) -> float:
    """RMS (mm) of the error of the distance between 200 random pairs of probe positions."""
    q = rng.uniform(-np.pi, np.pi, (400, arm.num_joints))
    fk = jax.jit(arm.positions)
    a, b = np.asarray(fk(fitted, q)), np.asarray(fk(truth, q))
    d_fit = np.linalg.norm(a[:200] - a[200:], axis=-1)
    d_true = np.linalg.norm(b[:200] - b[200:], axis=-1)
    return float(np.sqrt(np.mean((d_fit - d_true) ** 2)) * 1e3)


def lengths_case(fraction: float, outlier_mm: float, models) -> dict:
    arm = six_dof_arm()
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_simulated_dataset(
            Path(tmp), arm, TRACKER_TRUE_DEVIATION, num_configs=30, num_holes=5, seed=8,
            seating_sd_mm=0.02, prior_toml=LENGTHS_PRIOR,
            mis_seated=(fraction, outlier_mm) if fraction else None,
        )  # fmt: skip
        data = load_dataset(folder)
        # lengths with a mis-seated end: errors at the true arm far beyond the seatings' 20 um
        errors = {
            s: np.abs(np.asarray(length_residuals(TRACKER_TRUE_DEVIATION, arm, data.lengths(s))))
            for s in ("all", "verification")
        }
        out["simulated_outliers"] = int(np.sum(errors["all"] > 0.3e-3))
        out["num_lengths"] = int(errors["all"].size)
        good = errors["verification"] <= 0.3e-3
        for model in models:
            t0 = time.perf_counter()
            cal = calibrate(data.with_error_model(model))
            entry = _entry(cal, time.perf_counter() - t0, "lengths", good)
            dev = cal.fsbm.block("deviation").mean
            entry["arm_error_mm"] = _pair_error(
                arm, dev, TRACKER_TRUE_DEVIATION, np.random.default_rng(0)
            )
            out[model] = entry
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2])
    parser.add_argument("--outlier-mm", type=float, default=1.0)
    parser.add_argument("--kinds", nargs="+", default=["points", "lengths"])
    args = parser.parse_args()
    result = {"outlier_mm": args.outlier_mm, "points": {}, "lengths": {}}
    for fraction in args.fractions:
        if "points" in args.kinds:
            rec = points_case(fraction, args.outlier_mm, ("iid", "student-t"))
            result["points"][str(fraction)] = rec
            print(f"points {fraction:.2f}", _line(rec), flush=True)
        if "lengths" in args.kinds:
            rec = lengths_case(fraction, args.outlier_mm, ("iid", "seating", "student-t"))
            result["lengths"][str(fraction)] = rec
            print(f"lengths {fraction:.2f}", _line(rec), flush=True)
    print("wrote", write_result("bench_outliers", result))


def _line(rec: dict) -> str:
    return "; ".join(
        f"{m}: arm {e['arm_error_mm']:.4f} mm, z {e['deviation_z_rms']:.2f}, "
        f"cover {100 * e['coverage_verification']:.1f} % (good "
        f"{100 * e['coverage_verification_good']:.1f} %), {e['seconds']:.1f} s"
        for m, e in rec.items()
        if isinstance(e, dict)
    )


if __name__ == "__main__":
    main()
