"""Timing of the core pipeline, and of the compilation choices behind it.

Prints, and writes to benchmarks/results/bench_core.json with the date and machine:
- on the paper data: one log-likelihood evaluation (jitted, warm; the baseline unit of this run),
  one exact gradient + Hessian, one FSBM update given the MLE, regression + MLE (all warm);
- the log-likelihood gradient inside one compiled loop (as in NUTS): bayesarm's (rolled and
  unrolled joint loop) against the same likelihood written with 4x4 transforms and reverse mode;
- the compilation strategy (:func:`bayesarm.arms.dh.probe_xyz`): compile time and warm time of
  the exact Hessian of the tracker (6 joints, points) and paper models, with the joint loop a
  ``lax.scan`` (what bayesarm compiles) and unrolled (what the sampler runs);
- the whole ``bayesarm calibrate`` command on the bundled paper, tracker and mixed datasets (fresh
  processes: import, compile, fits, figures), median of a few runs, cold (no persistent
  compilation cache) and with the cache filled by an earlier run; the tracker's and the mixed
  run's ratio to the paper's cold run.

Run: python benchmarks/bench_core.py [--repeats N] [--cli-repeats N]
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
from bayesarm import fit_fsbm, fit_mle, fit_regression, forward_kinematics, model_for, prior_for
from bayesarm.model.model import compiled
from common import timeit, write_result


def _cli_seconds(dataset: str, cache: str | None, repeats: int) -> float:
    """Median wall time of ``bayesarm calibrate DATASET`` in fresh processes: with the persistent
    compilation cache off (``cache=""``), or (``None``) in a new cache folder filled by one
    untimed run first."""
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryDirectory() as cache_dir:
        env = {**os.environ, "BAYESARM_CACHE_DIR": cache_dir if cache is None else cache}
        env.pop("JAX_COMPILATION_CACHE_DIR", None)
        argv = [sys.executable, "-m", "bayesarm.cli", "calibrate", dataset, "--out", tmp]
        if cache is None:
            subprocess.run(argv, check=True, capture_output=True, env=env)
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            subprocess.run(argv, check=True, capture_output=True, env=env)
            times.append(time.perf_counter() - t)
    return statistics.median(times)


def _in_loop(fn, x0, data, num: int = 2000) -> float:
    """Seconds per evaluation of ``fn(x, data)`` (a gradient) inside one compiled loop."""

    def loop(x, d):
        return jax.lax.fori_loop(0, num, lambda i, c: c + 1e-15 * fn(c, d), x)

    run = jax.jit(loop)
    run(x0, data).block_until_ready()
    t = time.perf_counter()
    run(x0, data).block_until_ready()
    return (time.perf_counter() - t) / num


def _gradients(model, data) -> dict:
    """The log-likelihood gradient in a compiled loop: rolled and unrolled joint loop, and the
    newcomer's 4x4-transform likelihood with plain reverse mode."""
    arm, lengths = model.arm, data["lengths"]
    angles = jnp.concatenate([lengths.angles_a, lengths.angles_b])
    m = lengths.num_lengths

    def plain(x, d):
        p = forward_kinematics(arm.table(x[:-1]), angles, arm.tool)[:, :3, 3]
        y = d["lengths"].length - jnp.linalg.norm(p[:m] - p[m:], axis=-1)
        return -0.5 * jnp.exp(-2 * x[-1]) * jnp.sum(y * y) - m * x[-1]

    x0 = jnp.append(jnp.zeros(arm.num_free), -6.5)
    return {
        "rolled": _in_loop(jax.grad(model.rolled().log_likelihood), x0, data),
        "unrolled": _in_loop(jax.grad(model.unrolled().log_likelihood), x0, data),
        "plain_4x4_fk_reverse_mode": _in_loop(jax.grad(plain), x0, data),
    }


def _compile_and_run(fn, *args, repeats: int = 20) -> dict:
    lowered = jax.jit(fn).lower(*args)
    t = time.perf_counter()
    program = lowered.compile()
    compile_s = time.perf_counter() - t
    jax.block_until_ready(program(*args))
    t = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(program(*args))
    return {"compile": compile_s, "warm": (time.perf_counter() - t) / repeats}


def _strategies() -> dict:
    """Hessian compile and warm times, rolled vs unrolled joint loop."""
    out = {}
    for name in ("six-dof-tracker", "paper"):
        ds = bayesarm.load_dataset(name)
        model = model_for(ds)
        data = ds.measurements()
        x = jnp.asarray(model.initial_point(data))
        out[name] = {
            label: _compile_and_run(jax.hessian(m.log_likelihood), x, data)
            for label, m in (("rolled", model.rolled()), ("unrolled", model.unrolled()))
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--cli-repeats", type=int, default=3)
    args = parser.parse_args()

    ds = bayesarm.paper_dataset()
    model, data = model_for(ds), ds.measurements()
    prior = prior_for(ds)
    mle = fit_mle(model, data)
    x = jnp.asarray(mle.mean)
    fns = compiled(model)
    t_ll = timeit(lambda: fns.log_likelihood(x, data).block_until_ready(), args.repeats)
    t_gh = timeit(lambda: jax.block_until_ready(fns.grad_hessian(x, data)), args.repeats)
    t_fsbm = timeit(lambda: fit_fsbm(model, data, prior, mle=mle), args.repeats)
    t_fits = timeit(lambda: fit_mle(model, data, init=fit_regression(model, data)), 5)
    grads = _gradients(model, data)
    strategies = _strategies()

    cli = {
        name: {
            "cold": _cli_seconds(name, "", args.cli_repeats),
            "cached": _cli_seconds(name, None, args.cli_repeats),
        }
        for name in ("paper", "six-dof-tracker", "six-dof-mixed")
    }
    result = {
        "num_lengths": data["lengths"].num_lengths,
        "seconds": {
            "log_likelihood": t_ll,
            "grad_hessian": t_gh,
            "fsbm_update_warm": t_fsbm,
            "regression_plus_mle_warm": t_fits,
        },
        "cli_calibrate_seconds": cli,
        "cold_ratio_to_paper": {
            name: cli[name]["cold"] / cli["paper"]["cold"] for name in cli if name != "paper"
        },
        "gradient_in_compiled_loop": {
            **grads,
            "ratio_plain_over_unrolled": grads["plain_4x4_fk_reverse_mode"] / grads["unrolled"],
            "ratio_rolled_over_unrolled": grads["rolled"] / grads["unrolled"],
        },
        "compilation_strategy": strategies,
        "ratio_to_log_likelihood": {
            "grad_hessian": t_gh / t_ll,
            "fsbm_update_warm": t_fsbm / t_ll,
        },
    }
    print(f"paper data, {data['lengths'].num_lengths} calibration lengths, {os.cpu_count()} cores")
    print(f"  log-likelihood (baseline)   {t_ll * 1e6:9.1f} us")
    print(f"  gradient + Hessian          {t_gh * 1e6:9.1f} us   ({t_gh / t_ll:.1f} x baseline)")
    print(
        f"  FSBM update, warm           {t_fsbm * 1e3:9.3f} ms   ({t_fsbm / t_ll:.1f} x baseline)"
    )
    print(f"  regression + MLE, warm      {t_fits * 1e3:9.1f} ms")
    print(
        "  gradient in a compiled loop: "
        + ", ".join(f"{k} {v * 1e6:.1f} us" for k, v in grads.items())
    )
    for name in ("six-dof-tracker", "paper"):
        s = strategies[name]
        print(
            f"  exact Hessian, {name}: rolled compile {s['rolled']['compile']:.2f} s / warm "
            f"{s['rolled']['warm'] * 1e3:.2f} ms; unrolled {s['unrolled']['compile']:.2f} s / "
            f"{s['unrolled']['warm'] * 1e3:.2f} ms"
        )
    for name, t in cli.items():
        print(
            f"  bayesarm calibrate {name}: {t['cold']:.2f} s cold, {t['cached']:.2f} s with the "
            f"compilation cache filled (medians of {args.cli_repeats} fresh processes)"
        )
    print(
        "  cold / paper cold: "
        + ", ".join(f"{k} {v:.2f}" for k, v in result["cold_ratio_to_paper"].items())
    )
    out = write_result("bench_core", result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
