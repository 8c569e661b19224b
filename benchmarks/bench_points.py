"""Coverage of the FSBM posterior of the point model (laser tracker data), by simulation.

For each design (the six-dof arm measured at N calibration points plus 20 held-out ones, 20 um
per coordinate, the tracker placed as in the bundled ``six-dof-tracker`` dataset), the true
deviations are drawn from the kinematic prior and the points simulated (4x4-transform FK, not the
likelihood's code path); :func:`bayesarm.points.fit_points` fits them. Recorded per simulation:
z = (FSBM mean - truth) / FSBM sd of every parameter (deviations, base, lambda_points with truth
ln 20 um), whether the central 95 % interval covers the truth, and the coverage of the held-out
coordinates by their 95 % bounds. A calibrated posterior gives 95 % coverage and z with mean 0,
sd 1. The point-model analogue of `bayesarm validate` (which simulates length designs only) at a
fixed base and noise level.

Writes benchmarks/results/bench_points.json with the date and machine.

Run: python benchmarks/bench_points.py [--simulations 200] [--designs 40,120]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.stats import beta

from bayesarm.datasets.simulate import TRACKER_BASE, simulate_points, six_dof_arm
from bayesarm.errors import NumericalError
from bayesarm.points import PointData, PointModel, fit_points, make_point_prior, predict_points
from common import write_result

NOISE_M = 20e-6
NUM_HELD_OUT = 20
LEVEL = 0.95
K = 1.959963984540054


def _clopper_pearson(hits: int, n: int, alpha: float = 0.05) -> list[float]:
    lo = beta.ppf(alpha / 2, hits, n - hits + 1) if hits > 0 else 0.0
    hi = beta.ppf(1 - alpha / 2, hits + 1, n - hits) if hits < n else 1.0
    return [float(lo), float(hi)]


def run_design(num_points: int, num_simulations: int, seed: int) -> dict:
    arm = six_dof_arm()
    prior = make_point_prior(
        arm, with_lengths=False, sigma_points_mm=0.02, sigma_points_halfrange_mm=0.01
    )
    p = arm.num_free
    rng = np.random.default_rng(seed)
    chol = np.linalg.cholesky(prior.cov[:p, :p])
    truth_tail = np.r_[TRACKER_BASE, np.log(NOISE_M)]
    zs, held, seconds, failures = [], [], [], []
    for i in range(num_simulations):
        deviation = prior.mean[:p] + chol @ rng.standard_normal(p)
        q, xyz = simulate_points(
            arm,
            deviation,
            TRACKER_BASE,
            num_points + NUM_HELD_OUT,
            NOISE_M,
            seed=seed * 100_000 + i,
        )
        cal = PointData.from_arrays(q[:num_points], xyz[:num_points])
        ver = PointData.from_arrays(q[num_points:], xyz[num_points:])
        start = time.perf_counter()
        try:
            _, post = fit_points(PointModel(arm, cal), prior)
        except NumericalError as err:
            failures.append(f"simulation {i}: {err}")
            continue
        if i > 0:  # the first includes compilation
            seconds.append(time.perf_counter() - start)
        truth = np.r_[deviation, truth_tail]
        zs.append((post.mean - truth) / post.sd)
        held.append(predict_points(arm, post, ver, k=K).coverage())
    z = np.array(zs)
    n = len(z)
    groups = {
        "deviations": slice(0, p),
        "base": slice(p, p + 6),
        "lambda_points": slice(p + 6, p + 7),
    }
    coverage = {}
    for group, sl in groups.items():
        inside = np.abs(z[:, sl]) <= K
        hits = int(inside.sum())
        coverage[group] = {
            "value": float(inside.mean()),
            # counts each simulation's parameters as independent: indicative only
            "clopper_pearson_95": _clopper_pearson(hits, inside.size),
            "min_parameter": float(inside.mean(axis=0).min()),
        }
    held = np.array(held)
    hits = round(float(held.sum()) * NUM_HELD_OUT * 3)
    names = prior.names
    return {
        "num_calibration_points": num_points,
        "num_held_out_points": NUM_HELD_OUT,
        "num_simulations": num_simulations,
        "num_failed": len(failures),
        "failures": failures[:5],
        "coverage_95": coverage,
        "held_out_coordinate_coverage_95": {
            "value": float(held.mean()),
            "clopper_pearson_95": _clopper_pearson(hits, n * NUM_HELD_OUT * 3),
        },
        "z_mean": dict(zip(names, z.mean(axis=0).round(3).tolist(), strict=True)),
        "z_sd": dict(zip(names, z.std(axis=0, ddof=1).round(3).tolist(), strict=True)),
        "seconds_per_fit_warm_median": float(np.median(seconds)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulations", type=int, default=200)
    parser.add_argument("--designs", default="40,120")
    args = parser.parse_args()
    designs = {}
    for j, n in enumerate(int(v) for v in args.designs.split(",")):
        start = time.perf_counter()
        res = run_design(n, args.simulations, seed=j + 1)
        res["seconds_total"] = time.perf_counter() - start
        designs[str(n)] = res
        cov = res["coverage_95"]
        print(
            f"{n} points, {res['num_simulations']} simulations ({res['num_failed']} failed, "
            f"{res['seconds_total']:.0f} s, {res['seconds_per_fit_warm_median']:.2f} s per fit): "
            + ", ".join(f"{g} {100 * c['value']:.1f} %" for g, c in cov.items())
            + f"; held-out coordinates {100 * res['held_out_coordinate_coverage_95']['value']:.1f}"
            f" %; z(lambda_points) mean {res['z_mean']['lambda_points']:+.2f}, "
            f"z sd of deviations {np.mean(list(res['z_sd'].values())[:9]):.2f}"
        )
    out = write_result(
        "bench_points",
        {"noise_m": NOISE_M, "level": LEVEL, "base": TRACKER_BASE.tolist(), "designs": designs},
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
