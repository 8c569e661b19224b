"""Timing of the core pipeline on the paper data (issue: FSBM under 50 ms warm on two cores).

Prints, and writes to benchmarks/results/bench_core.json with the date and machine:
- one log-likelihood evaluation (jitted, warm): the baseline unit of this run;
- one exact gradient + Hessian (jitted, warm);
- one FSBM update, eqs. (15)-(20), given the MLE (warm, after compilation), and its ratio to the
  baseline;
- the regression + MLE fits (warm);
- the whole ``bayesarm calibrate`` command on the bundled paper and tracker data (fresh process:
  import, compile, fits, figures), median of a few runs, cold (no persistent compilation cache)
  and with the cache filled by an earlier run.

Run: python benchmarks/bench_core.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import jax
import jax.numpy as jnp

import bayesarm
from bayesarm import (
    LengthModel,
    fit_fsbm,
    fit_mle,
    fit_regression,
    forward_kinematics,
    log_likelihood,
    prior_for,
)
from bayesarm.datasets import BUNDLED
from common import write_result


def _timeit(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` calls (after one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _cli_seconds(dataset, cache: str | None, repeats: int) -> float:
    """Median wall time of ``bayesarm calibrate [dataset]`` in fresh processes: with the
    persistent compilation cache off (``cache=""``), or (``None``) in a new cache folder filled
    by one untimed run first."""
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryDirectory() as cache_dir:
        env = {**os.environ, "BAYESARM_CACHE_DIR": cache_dir if cache is None else cache}
        argv = [sys.executable, "-m", "bayesarm.cli", "calibrate", "--out", tmp]
        if dataset is not None:
            argv.insert(4, str(dataset))
        if cache is None:
            subprocess.run(argv, check=True, capture_output=True, env=env)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            subprocess.run(argv, check=True, capture_output=True, env=env)
            times.append(time.perf_counter() - t)
    return statistics.median(times)


def _gradient_in_loop(model: LengthModel, num: int = 2000) -> tuple[float, float]:
    """Seconds per log-likelihood gradient inside one compiled loop (no dispatch overhead, as in
    NUTS): bayesarm's likelihood, and the same likelihood written plainly with 4x4 link
    transforms, a gather of positions and reverse-mode autodiff (the newcomer's version)."""
    arm, data = model.arm, model.data
    angles = jnp.concatenate([data.angles_a, data.angles_b])
    m = data.num_lengths

    def plain(x, d):
        p = forward_kinematics(arm.table(x[:-1]), angles, arm.tool)[:, :3, 3]
        y = d.length - jnp.linalg.norm(p[:m] - p[m:], axis=-1)
        return -0.5 * jnp.exp(-2 * x[-1]) * jnp.sum(y * y) - m * x[-1]

    def lean(x, d):
        return log_likelihood(x, arm, d, "gaussian")

    out = []
    for fn in (lean, plain):
        grad = jax.grad(fn)

        def loop(x, d, grad=grad):
            return jax.lax.fori_loop(0, num, lambda i, c: c + 1e-15 * grad(c, d), x)

        run = jax.jit(loop)
        x0 = jnp.append(jnp.zeros(arm.num_free), -6.5)
        run(x0, data).block_until_ready()
        t = time.perf_counter()
        run(x0, data).block_until_ready()
        out.append((time.perf_counter() - t) / num)
    return out[0], out[1]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--cli-repeats", type=int, default=3)
    args = parser.parse_args()

    ds = bayesarm.paper_dataset()
    model = LengthModel(ds.arm, ds.lengths("calibration"))
    prior = prior_for(ds)
    mle = fit_mle(model)
    x = jnp.asarray(mle.mean)

    t_ll = _timeit(lambda: model.log_likelihood_fn(x, model.data).block_until_ready(), args.repeats)
    t_gh = _timeit(
        lambda: jax.block_until_ready(model.grad_hessian_fn(x, model.data)), args.repeats
    )
    t_fsbm = _timeit(lambda: fit_fsbm(model, prior, mle=mle), args.repeats)
    t_grad_lean, t_grad_plain = _gradient_in_loop(model)
    t_fits = _timeit(lambda: fit_mle(model, init=fit_regression(model, scale=prior.sd[:-1])), 5)

    cli = {
        name: {
            "cold": _cli_seconds(dataset, "", args.cli_repeats),
            "cached": _cli_seconds(dataset, None, args.cli_repeats),
        }
        for name, dataset in (("paper", None), ("six-dof-tracker", BUNDLED["six-dof-tracker"]))
    }
    t_cli = cli["paper"]["cold"]

    result = {
        "num_lengths": model.data.num_lengths,
        "seconds": {
            "log_likelihood": t_ll,
            "grad_hessian": t_gh,
            "fsbm_update_warm": t_fsbm,
            "regression_plus_mle_warm": t_fits,
            "cli_calibrate_cold": t_cli,
        },
        "cli_calibrate_seconds": cli,
        "gradient_in_compiled_loop": {
            "lean_likelihood": t_grad_lean,
            "plain_4x4_fk_reverse_mode": t_grad_plain,
            "ratio_plain_over_lean": t_grad_plain / t_grad_lean,
        },
        "ratio_to_log_likelihood": {
            "grad_hessian": t_gh / t_ll,
            "fsbm_update_warm": t_fsbm / t_ll,
        },
    }
    print(f"paper data, {model.data.num_lengths} calibration lengths, {os.cpu_count()} cores")
    print(f"  log-likelihood (baseline)   {t_ll * 1e6:9.1f} us")
    print(f"  gradient + Hessian          {t_gh * 1e6:9.1f} us   ({t_gh / t_ll:.1f} x baseline)")
    print(
        f"  FSBM update, warm           {t_fsbm * 1e3:9.3f} ms   ({t_fsbm / t_ll:.1f} x baseline;"
        f" target < 50 ms)"
    )
    print(
        f"  gradient in a compiled loop: lean {t_grad_lean * 1e6:.1f} us, plain 4x4 FK "
        f"{t_grad_plain * 1e6:.1f} us ({t_grad_plain / t_grad_lean:.1f} x)"
    )
    print(f"  regression + MLE, warm      {t_fits * 1e3:9.1f} ms")
    for name, t in cli.items():
        print(
            f"  bayesarm calibrate {name}: {t['cold']:.2f} s cold, {t['cached']:.2f} s with the "
            f"compilation cache filled (medians of {args.cli_repeats} fresh processes)"
        )
    out = write_result("bench_core", result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
