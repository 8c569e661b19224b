"""The seating error model across the regimes users have: SBC and coverage per regime.

    python benchmarks/bench_seating_regimes.py [--num-simulations 100] [--regimes 1 2 ...]

For every regime: an artifact campaign on the six-joint arm (bayesarm.datasets.recipes,
``write_simulated_dataset``: 25 placements of a plate of ``holes`` holes, the last hole held
out; ``depth_mm`` > 0 spreads the holes over that height, a non-coplanar artifact) whose prior
centres the seating sd and the per-length noise on the regime's (+- 90 %: truths drawn over a
decade), the per-length floor at 1 um. "0" per-length noise is a prior at 10 nm (+- 9 nm), under
the floor: quantised encoders. ``bayesarm.validation.validate`` then draws the truths from that
prior, simulates the lengths from the exact (non-linear) seating model, and fits FSBM at the MLE
and at the marginal mode. Per regime and engine: calibrated (SBC ranks within their bands and
95 % coverage within Clopper-Pearson), the parameters' and the held-out lengths' 95 % coverage,
the parameters whose ranks leave their band, failures, seconds. Writes
benchmarks/results/bench_seating_regimes.json.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from bayesarm import load_dataset
from bayesarm.datasets.recipes import six_dof_arm
from bayesarm.datasets.simulate import write_simulated_dataset
from bayesarm.validation import problem_from_dataset, validate
from common import write_result

#: (seating sd mm, per-length noise mm, holes, depth mm): the regimes' grid.
REGIMES = {
    1: (0.001, 0.0, 5, 0.0),
    2: (0.02, 0.0, 5, 0.0),
    3: (0.02, 0.005, 3, 0.0),
    4: (0.02, 1.0, 5, 0.0),
    5: (2.0, 0.1, 5, 0.0),
    6: (1.0, 0.01, 12, 0.0),
    7: (0.02, 0.005, 5, 50.0),
    8: (1.0, 0.1, 8, 50.0),
}


def _prior(seating_mm: float, noise_mm: float) -> str:
    noise = noise_mm if noise_mm > 0 else 1e-5
    return (
        f"seating_sd_mm = {seating_mm}\nseating_sd_halfrange_mm = {0.9 * seating_mm}\n"
        f"length_noise_mm = {noise}\nlength_noise_halfrange_mm = {0.9 * noise}\n"
    )


def run(regime: int, num_simulations: int) -> dict:
    seating, noise, holes, depth = REGIMES[regime]
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_simulated_dataset(
            Path(tmp), six_dof_arm(), np.zeros(9), num_configs=25, num_holes=holes, seed=regime,
            prior_toml=_prior(seating, noise), depth_mm=depth,
        )  # fmt: skip
        with (folder / "dataset.toml").open("a") as fh:
            fh.write('[errors]\nmodel = "seating"\nfloor_mm = 0.001\n')
        problem = problem_from_dataset(load_dataset(folder), f"regime-{regime}")
        t0 = time.perf_counter()
        result = validate(
            problem, engines=("fsbm", "fsbm-marginal"), num_simulations=num_simulations, seed=1
        )
        seconds = time.perf_counter() - t0
    out = {
        "seating_sd_mm": seating,
        "length_noise_mm": noise,
        "holes": holes,
        "depth_mm": depth,
        "seconds": seconds,
    }
    for engine, s in result.summary["engines"].items():
        cov = s.get("coverage", {})
        out[engine] = {
            "calibrated": s["calibrated"],
            "num_failed": s["num_failed"],
            "coverage_parameters": cov.get("parameters", {}).get("0.95"),
            "coverage_lengths": cov.get("lengths", {}).get("0.95"),
            "problems": s["problems"],
            "truth_z": s.get("truth_z"),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-simulations", type=int, default=100)
    parser.add_argument("--regimes", type=int, nargs="+", default=list(REGIMES))
    args = parser.parse_args()
    result = {"num_simulations": args.num_simulations, "regimes": {}}
    for regime in args.regimes:
        rec = run(regime, args.num_simulations)
        result["regimes"][str(regime)] = rec
        line = "; ".join(
            f"{e}: {'calibrated' if rec[e]['calibrated'] else 'NOT calibrated'}, params "
            f"{100 * rec[e]['coverage_parameters']['value']:.1f} %, lengths "
            f"{100 * rec[e]['coverage_lengths']['value']:.1f} %, failed {rec[e]['num_failed']}"
            for e in ("fsbm", "fsbm-marginal")
        )
        print(f"regime {regime} {REGIMES[regime]}: {line} ({rec['seconds']:.0f} s)", flush=True)
        write_result("bench_seating_regimes", result)
    print("wrote", write_result("bench_seating_regimes", result))


if __name__ == "__main__":
    main()
