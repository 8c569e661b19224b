"""Anisotropic seatings: the isotropic seating model against seating-anisotropic on campaigns
whose seatings err more along the holes' axis than across it.

    python benchmarks/bench_anisotropic_seating.py [--seeds 8] [--depths 0 100]
        [--across-mm 0.02] [--along-mm 0.08]

The six-joint tracker arm (bayesarm.datasets.recipes.six_dof_arm, its true deviation) on a
5-hole artifact in 30 placements (the last hole held out), 1 urad encoder noise; every seating
off its hole by ``--across-mm`` per coordinate across the holes' axis (the plate's normal) and
``--along-mm`` along it, drawn in the base frame and put through the true arm's inverse
kinematics (not the model's simulation). ``--depths``: the holes spread over that height (0: a
flat plate, whose lengths lie across the axes). Per depth and model, over the seeds: the
deviations' z-scores against the truth (RMS), coverage of the held-out lengths by +-2 sd (FSBM),
each seating level's estimate and whether its 95 % interval covers the truth, the MLE
log-likelihood gain of the anisotropic model, seconds. Writes
benchmarks/results/bench_anisotropic_seating.json.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from bayesarm import calibrate, load_dataset
from bayesarm.datasets.recipes import TRACKER_TRUE_DEVIATION, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_dataset
from common import write_result

PRIOR = (
    "length_noise_mm = 0.002\nlength_noise_halfrange_mm = 0.0019\nseating_sd_mm = 0.03\n"
    "seating_sd_halfrange_mm = 0.029\naxial_sd_mm = 0.03\naxial_sd_halfrange_mm = 0.029\n"
)
MODELS = ("seating", "seating-anisotropic")


def _level(cal, name: str, truth_mm: float) -> dict:
    i = cal.fsbm.names.index(name)
    mean, sd = float(cal.fsbm.mean[i]), float(np.sqrt(cal.fsbm.cov[i, i]))
    z = (np.log(truth_mm * 1e-3) - mean) / sd
    return {
        "mm": float(np.exp(mean) * 1e3),
        "sd_log": sd,
        "z": float(z),
        "covers": bool(abs(z) < 2),
    }


def run(seed: int, depth: float, across: float, along: float) -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_simulated_dataset(
            Path(tmp), six_dof_arm(), TRACKER_TRUE_DEVIATION, num_configs=30, seed=seed,
            prior_toml=PRIOR, seating_sd_mm=across, axial_sd_mm=along, depth_mm=depth,
            reading_noise_rad=1e-6,
        )  # fmt: skip
        data = load_dataset(folder)
        for model in MODELS:
            t0 = time.perf_counter()
            cal = calibrate(data.with_error_model(model))
            idx = cal.model.layout.slice("deviation")
            z = (cal.fsbm.mean[idx] - TRACKER_TRUE_DEVIATION) / cal.fsbm.sd[idx]
            pred = cal.predictions["fsbm"]["lengths"]["verification"]
            entry = {
                "deviation_z_rms": float(np.sqrt(np.mean(z**2))),
                "coverage_verification": pred.coverage(),
                "rms_verification_mm": pred.rms_error() * 1e3,
                "log_likelihood": float(cal.mle.diagnostics["log_likelihood"]),
                "seconds": time.perf_counter() - t0,
            }
            if model == "seating-anisotropic":
                entry["across"] = _level(cal, "lambda_seating", across)
                entry["along"] = _level(cal, "lambda_axial", along)
            else:
                entry["seating"] = _level(cal, "lambda_seating", across)
            out[model] = entry
    return out


def summary(runs: list[dict]) -> dict:
    out = {}
    for model in MODELS:
        rows = [r[model] for r in runs]
        entry = {
            "deviation_z_rms": float(np.sqrt(np.mean([r["deviation_z_rms"] ** 2 for r in rows]))),
            "coverage_verification": float(np.mean([r["coverage_verification"] for r in rows])),
            "rms_verification_mm": float(np.mean([r["rms_verification_mm"] for r in rows])),
            "seconds": float(np.mean([r["seconds"] for r in rows])),
        }
        for level in ("seating", "across", "along"):
            if level in rows[0]:
                entry[level] = {
                    "mm_mean": float(np.mean([r[level]["mm"] for r in rows])),
                    "z_mean": float(np.mean([r[level]["z"] for r in rows])),
                    "covered": float(np.mean([r[level]["covers"] for r in rows])),
                }
        out[model] = entry
    gain = [r[MODELS[1]]["log_likelihood"] - r[MODELS[0]]["log_likelihood"] for r in runs]
    out["log_likelihood_gain"] = {"mean": float(np.mean(gain)), "min": float(np.min(gain))}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--depths", type=float, nargs="+", default=[0.0, 100.0])
    parser.add_argument("--across-mm", type=float, default=0.02)
    parser.add_argument("--along-mm", type=float, default=0.08)
    args = parser.parse_args()
    result = {"across_mm": args.across_mm, "along_mm": args.along_mm, "depths": {}}
    for depth in args.depths:
        runs = []
        for seed in range(args.seeds):
            runs.append(run(seed, depth, args.across_mm, args.along_mm))
            print(f"depth {depth:g} seed {seed}", {m: round(runs[-1][m]["deviation_z_rms"], 2)
                                                  for m in MODELS}, flush=True)  # fmt: skip
        result["depths"][str(depth)] = {"summary": summary(runs), "runs": runs}
        print(f"depth {depth:g}", summary(runs), flush=True)
    write_result("bench_anisotropic_seating", result)


if __name__ == "__main__":
    main()
