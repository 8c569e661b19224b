"""What a URDF arm costs beside a DH table of the same kind of arm.

Prints, and writes to benchmarks/results/bench_urdf.json with the date and machine:
- the points log-likelihood and its gradient (jitted, warm, median of repeats) on the bundled
  ur5e-tracker dataset (URDF, its free = "auto" set: 21 deviations + base + noise) and on the
  six-dof-tracker one (the UR5-like arm as a generalized-DH table, 9 deviations), both at 55
  calibration points resampled to the same count; the ratio URDF / DH is the figure to read
  (the machines are shared and noisy: both are measured in this run);
- the same at 10^4 points (where the per-point work dominates the per-parameter work);
- loading each dataset (ur5e-tracker resolves free = "auto": one Jacobian of every deviation at
  the nominal arm and the greedy rank test), warm, with its ratio.

Run: python benchmarks/bench_urdf.py [--repeats N]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import bayesarm
from bayesarm import PointData, model_for
from common import timeit, write_result


def _points(ds, num: int) -> PointData:
    """``num`` points at readings resampled from the dataset's (uniform within their range)."""
    q = np.asarray(ds.point_data("calibration").angles)
    rng = np.random.default_rng(0)
    readings = rng.uniform(q.min(axis=0), q.max(axis=0), (num, q.shape[1]))
    return PointData.from_arrays(readings, rng.normal(size=(num, 3)))


def _likelihood_times(name: str, num: int, repeats: int) -> dict:
    ds = bayesarm.load_dataset(name)
    model = model_for(ds)
    data = model.check_data({"points": _points(ds, num)})
    x = jnp.asarray(model.initial_point(data))
    # The model's own log-likelihood (joint loop unrolled: what a sampler evaluates).
    loglik = jax.jit(lambda v: model.log_likelihood(v, data))
    grad = jax.jit(jax.grad(lambda v: model.log_likelihood(v, data)))

    def block(f):
        return lambda: jax.block_until_ready(f(x))

    return {
        "num_parameters": len(model.names),
        "num_joints": ds.arm.num_joints,
        "loglik_s": timeit(block(loglik), repeats),
        "grad_s": timeit(block(grad), repeats),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    result = {}
    for num in (55, 10_000):
        urdf = _likelihood_times("ur5e-tracker", num, args.repeats)
        dh = _likelihood_times("six-dof-tracker", num, args.repeats)
        result[f"points_{num}"] = {
            "urdf": urdf,
            "dh": dh,
            "loglik_ratio": urdf["loglik_s"] / dh["loglik_s"],
            "grad_ratio": urdf["grad_s"] / dh["grad_s"],
        }
        print(
            f"{num} points: log-likelihood URDF/DH {result[f'points_{num}']['loglik_ratio']:.2f}x "
            f"({urdf['loglik_s'] * 1e6:.0f} vs {dh['loglik_s'] * 1e6:.0f} us), gradient "
            f"{result[f'points_{num}']['grad_ratio']:.2f}x ({urdf['grad_s'] * 1e6:.0f} vs "
            f"{dh['grad_s'] * 1e6:.0f} us; {urdf['num_parameters']} vs {dh['num_parameters']} "
            "parameters)"
        )
    loads = {}
    for name in ("ur5e-tracker", "six-dof-tracker"):
        loads[name] = timeit(lambda n=name: bayesarm.load_dataset(n), max(3, args.repeats // 10))
    result["load_s"] = {**loads, "ratio": loads["ur5e-tracker"] / loads["six-dof-tracker"]}
    print(
        f"load (warm): ur5e-tracker (free = auto) {loads['ur5e-tracker']:.2f} s, six-dof-tracker "
        f"{loads['six-dof-tracker']:.2f} s ({result['load_s']['ratio']:.1f}x)"
    )
    print(f"wrote {write_result('bench_urdf', result)}")


if __name__ == "__main__":
    main()
