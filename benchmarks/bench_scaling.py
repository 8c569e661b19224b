"""How costs and the FSBM approximation error scale with the amount of data.

    python benchmarks/bench_scaling.py [--quick] [--only cost|fsbm_error]

1. Cost of one log-likelihood + gradient (what NUTS evaluates per leapfrog step) and of one FSBM
   update (exact gradient and Hessian, then eqs. (19)-(20)) on the paper arm, as the number m of
   length measurements grows from 10^2 to 10^5 (random encoder pairs): median wall time of
   repeated compiled calls, the ratio to m = 100 in the same run, and the fitted log-log slope.
2. FSBM's error against the exact posterior (NUTS) as the number of artifact configurations
   grows (the paper's 44 configurations: the first 5, 11, 22, 44, and the 44 re-measured 2x and
   4x): the validation suite with engines fsbm + nuts on each design, 24 simulations each,
   mean |mean error| in NUTS sds per parameter and |sd ratio - 1|. Bernstein-von Mises says both
   shrink (like 1/sqrt(n) for the mean error); the NUTS Monte Carlo floor is about
   1/sqrt(ESS) ~ 0.03 sd.

Writes benchmarks/results/bench_scaling.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import bayesarm
from bayesarm import LengthData, fsbm_update, make_prior, model_for, predicted_lengths
from bayesarm.model.model import compiled
from bayesarm.validation import Problem, problem_from_dataset, validate
from common import RESULTS, write_result


def median_seconds(fn, *args, min_time=0.5, max_reps=200):
    jax.block_until_ready(fn(*args))  # compile
    times = []
    start = time.perf_counter()
    while len(times) < 3 or (time.perf_counter() - start < min_time and len(times) < max_reps):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def cost_scaling(sizes):
    paper = bayesarm.paper_dataset()
    arm, model = paper.arm, model_for(paper)
    prior = make_prior(model)
    rng = np.random.default_rng(0)
    truth = np.append(prior.sd[:-1] * rng.standard_normal(arm.num_free), np.log(1.5e-3))
    fns = compiled(model)
    rows = []
    for m in sizes:
        qa = rng.uniform(-np.pi, np.pi, (m, arm.num_joints))
        qb = qa + rng.normal(scale=0.5, size=qa.shape)
        data = LengthData.from_pairs(qa, qb, np.zeros(m))
        exact = np.asarray(predicted_lengths(jnp.asarray(truth[:-1]), arm, data))
        data = {
            "lengths": data._replace(length=jnp.asarray(exact + 1.5e-3 * rng.standard_normal(m)))
        }
        grad = jax.jit(jax.grad(model.log_likelihood))
        x = jnp.asarray(truth)
        t_grad = median_seconds(grad, x, data)

        def fsbm_once(x=x, data=data):
            return fsbm_update(lambda v: fns.grad_hessian(v, data), prior, x).mean

        fns.grad_hessian(x, data)  # compile
        t_fsbm = median_seconds(fsbm_once)
        rows.append({"num_lengths": m, "loglik_grad_seconds": t_grad, "fsbm_seconds": t_fsbm})
        print(
            f"  m = {m:6d}: log-likelihood + gradient {1e6 * t_grad:9.1f} us, "
            f"FSBM {1e3 * t_fsbm:8.2f} ms"
        )
    logm = np.log([r["num_lengths"] for r in rows])
    out = {"rows": rows}
    for key in ("loglik_grad_seconds", "fsbm_seconds"):
        t = np.array([r[key] for r in rows])
        for r, v in zip(rows, t / t[0], strict=True):
            r[key.replace("_seconds", "_ratio_to_first")] = float(v)
        out[f"{key}_loglog_slope"] = float(np.polyfit(logm, np.log(t), 1)[0])
        out[f"{key}_loglog_slope_upper_half"] = float(np.polyfit(logm[-3:], np.log(t[-3:]), 1)[0])
    return out


def _stack(parts):
    return jax.tree_util.tree_map(lambda *v: np.concatenate([np.asarray(a) for a in v]), *parts)


def design(base: Problem, configs: int, repeats: int) -> Problem:
    """The first ``configs`` configurations of the paper's design, measured ``repeats`` times."""
    lengths = base.design["lengths"]
    keep = np.isin(lengths.config, np.unique(lengths.config)[:configs])
    sub = jax.tree_util.tree_map(lambda v: np.asarray(v)[keep], lengths)
    d = _stack([sub] * repeats)
    d = d._replace(**{f: jnp.asarray(getattr(d, f)) for f in d._fields[:7]})
    return Problem(
        f"paper-{configs}x{repeats}", base.model, {"lengths": d}, base.held_out, base.prior
    )


def error_scaling(designs, num_simulations, address):
    base = problem_from_dataset(bayesarm.paper_dataset(), "paper")
    rows = []
    work = tempfile.mkdtemp(prefix="bayesarm-scaling-")
    try:
        for configs, repeats in designs:
            prob = design(base, configs, repeats)
            v = validate(
                prob,
                engines=("fsbm", "nuts"),
                num_simulations=num_simulations,
                out=f"{work}/{configs}x{repeats}",
                scheduler=address,
                num_chains=2,
                num_warmup=500,
                num_samples=500,
                num_rank_draws=19,
            )
            vs = v.summary["engines"]["fsbm"]["vs_nuts"]
            kin = [n for n in vs["z_error"] if n != "lambda"]
            rec = v.records["nuts"]
            ess = float(np.median(rec["ess_bulk_min"]))
            row = {
                "configurations": configs * repeats,
                "num_lengths": prob.design["lengths"].num_lengths,
                "z_abs_lambda": vs["z_error"]["lambda"]["mean_abs"],
                "z_abs_kinematic_max": max(vs["z_error"][n]["mean_abs"] for n in kin),
                "z_abs_kinematic_mean": float(np.mean([vs["z_error"][n]["mean_abs"] for n in kin])),
                "sd_ratio_error_lambda": abs(vs["sd_ratio"]["lambda"]["mean"] - 1),
                "sd_ratio_error_kinematic_max": max(
                    abs(vs["sd_ratio"][n]["mean"] - 1) for n in kin
                ),
                "nuts_ess_bulk_min_median": ess,
                "monte_carlo_floor_sd": 1 / np.sqrt(ess),
            }
            rows.append(row)
            print(
                f"  {row['configurations']:4d} configurations ({row['num_lengths']:5d} lengths): "
                f"|z| lambda {row['z_abs_lambda']:.3f}, kinematic max "
                f"{row['z_abs_kinematic_max']:.3f} mean {row['z_abs_kinematic_mean']:.3f}; "
                f"|sd ratio - 1| lambda {row['sd_ratio_error_lambda']:.3f}, kinematic max "
                f"{row['sd_ratio_error_kinematic_max']:.3f} "
                f"(MC floor ~{row['monte_carlo_floor_sd']:.3f})"
            )
    finally:
        shutil.rmtree(work, ignore_errors=True)
    n = np.log([r["configurations"] for r in rows])
    return {
        "num_simulations_per_design": num_simulations,
        "rows": rows,
        "z_abs_lambda_loglog_slope": float(
            np.polyfit(n, np.log([r["z_abs_lambda"] for r in rows]), 1)[0]
        ),
        "z_abs_kinematic_mean_loglog_slope": float(
            np.polyfit(n, np.log([r["z_abs_kinematic_mean"] for r in rows]), 1)[0]
        ),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument(
        "--only", choices=("cost", "fsbm_error"), help="rerun one part, keep the other's result"
    )
    args = parser.parse_args()
    name = "bench_scaling_quick" if args.quick else "bench_scaling"
    result = {}
    if args.only and (RESULTS / f"{name}.json").exists():
        old = json.loads((RESULTS / f"{name}.json").read_text())
        result = {k: old[k] for k in ("cost", "fsbm_error") if k in old}
    if args.only in (None, "cost"):
        sizes = [100, 1000, 10000] if args.quick else [100, 300, 1000, 3000, 10000, 30000, 100000]
        print("1. cost against the number of lengths (paper arm, compiled, median of repeats)")
        cost = result["cost"] = cost_scaling(sizes)
        print(
            "  log-log slope: log-likelihood + gradient "
            f"{cost['loglik_grad_seconds_loglog_slope']:.2f}"
            f" (upper half {cost['loglik_grad_seconds_loglog_slope_upper_half']:.2f}), "
            f"FSBM {cost['fsbm_seconds_loglog_slope']:.2f} "
            f"(upper half {cost['fsbm_seconds_loglog_slope_upper_half']:.2f})"
        )
    if args.only in (None, "fsbm_error"):
        from dask.distributed import LocalCluster

        designs = (
            [(5, 1), (22, 1), (44, 1)]
            if args.quick
            else [(5, 1), (11, 1), (22, 1), (44, 1), (44, 2), (44, 4)]
        )
        print(
            "2. FSBM against NUTS as the configurations grow (validation suite, one Dask cluster)"
        )
        with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as cluster:
            error = error_scaling(designs, 8 if args.quick else 24, cluster.scheduler_address)
        result["fsbm_error"] = error
        print(
            f"  log-log slope of |z|: lambda {error['z_abs_lambda_loglog_slope']:.2f}, kinematic "
            f"mean {error['z_abs_kinematic_mean_loglog_slope']:.2f} (Bernstein-von Mises: -0.5)"
        )
    print(f"wrote {write_result(name, result)}")


if __name__ == "__main__":
    main()
