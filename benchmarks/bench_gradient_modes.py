"""How the gradient engines differentiate predictions: forward-mode Jacobian or reverse mode.

A kind's predictions carry a custom derivative through their forward-mode Jacobian (one pass per
parameter read), which the least-squares fits and FSBM's Hessian need anyway and share one trace
of. A gradient alone costs a few passes in reverse mode, whatever the number of parameters:
:data:`bayesarm.model.kind.REVERSE_ABOVE` switches the programs that take many gradients (an
unrolled arm: NUTS, SVI, Pathfinder) to reverse mode above that many parameters read (20, the
default), its joint loop rolled at every size (docs/speed.md says why).

Per bundled dataset, each mode forced in turn (the threshold set to never / always, every
compiled program dropped in between), one process, cache off: NUTS 4 x (W + W), seeds 0 then 1
(first run: compilation + sampling; second: sampling alone, its sampled leapfrog steps counted),
and SVI (its default steps and particles) once. Seconds per 1000 sampled leapfrog steps of the
4 vectorised chains are ``seconds / steps * 4000`` (warm-up steps are run but not counted).
Written to benchmarks/results/bench_gradient_modes.json with the date and machine.

Run: BAYESARM_CACHE_DIR= python benchmarks/bench_gradient_modes.py [--quick] [datasets...]
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

import bayesarm
import bayesarm.model.kind as kind_module
from bayesarm import compilation
from bayesarm.inference.nuts import fit_nuts
from bayesarm.inference.svi import fit_svi
from common import write_result

DATASETS = ("paper", "six-dof-tracker", "six-dof-mixed", "ur5e-tracker", "pr2-mocap")
MODES = {"forward": 10**9, "reverse": -1}


def _drop_programs() -> None:
    jax.clear_caches()
    for name in dir(compilation):
        cached = getattr(compilation, name)
        if hasattr(cached, "cache_clear"):
            cached.cache_clear()


def _reads(model) -> dict:
    return {t.key: sum(s for _, s in t.kind.read_sizes(model.arm)) for t in model.terms}


def measure(name: str, warmup: int, svi_steps: int) -> dict:
    cal = bayesarm.calibrate(bayesarm.load_dataset(name))
    out = {"parameters": cal.model.num_params, "reads": _reads(cal.model)}
    nuts = dict(num_chains=4, num_warmup=warmup, num_samples=warmup)
    for mode, threshold in MODES.items():
        kind_module.REVERSE_ABOVE = threshold
        _drop_programs()
        start = time.perf_counter()
        fit_nuts(jax.random.PRNGKey(0), cal.model, cal.data, cal.prior, fsbm=cal.fsbm, **nuts)
        first = time.perf_counter() - start
        run = fit_nuts(jax.random.PRNGKey(1), cal.model, cal.data, cal.prior, fsbm=cal.fsbm, **nuts)
        steps = int(run.diagnostics["sample_stats"]["num_steps"].sum())
        seconds = run.diagnostics["seconds"]
        start = time.perf_counter()
        svi = fit_svi(
            jax.random.PRNGKey(2), cal.model, cal.data, cal.prior, init=cal.fsbm,
            num_steps=svi_steps,
        )  # fmt: skip
        out[mode] = {
            "nuts_first_s": first,
            "nuts_second_s": seconds,
            "nuts_sampled_steps": steps,
            "nuts_s_per_1000_steps": seconds / steps * 4000,
            "nuts_mean": run.mean.tolist(),
            "svi_s": time.perf_counter() - start,
            "svi_khat": svi.diagnostics["psis_khat"],
        }
        print(
            f"{name:16s} {mode:8s} NUTS first {first:7.1f} s, second {seconds:7.1f} s "
            f"({steps} steps); SVI {out[mode]['svi_s']:6.1f} s",
            flush=True,
        )
    f, r = out["forward"], out["reverse"]
    out["reverse_speedup"] = {
        "nuts_first": f["nuts_first_s"] / r["nuts_first_s"],
        "nuts_sampling_per_step": f["nuts_s_per_1000_steps"] / r["nuts_s_per_1000_steps"],
        "svi": f["svi_s"] / r["svi_s"],
    }
    out["nuts_mean_max_abs_diff_in_sd"] = float(
        np.max(np.abs(np.subtract(f["nuts_mean"], r["nuts_mean"])) / run.sd)
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("datasets", nargs="*", default=list(DATASETS))
    parser.add_argument("--quick", action="store_true", help="NUTS 4 x (100 + 100), SVI 300 steps")
    args = parser.parse_args()
    warmup, svi_steps = (100, 300) if args.quick else (500, 1000)
    default = kind_module.REVERSE_ABOVE
    results = {name: measure(name, warmup, svi_steps) for name in args.datasets}
    print(f"\nreverse-mode speed-up (REVERSE_ABOVE = {default}, the default):")
    for name, res in results.items():
        s = res["reverse_speedup"]
        print(
            f"  {name:16s} reads {res['reads']}: NUTS first run {s['nuts_first']:.2f}x, "
            f"sampling {s['nuts_sampling_per_step']:.2f}x, SVI {s['svi']:.2f}x"
        )
    path = write_result(
        "bench_gradient_modes",
        {"reverse_above": default, "nuts_warmup": warmup, "svi_steps": svi_steps, **results},
    )
    print(f"written {path}")


if __name__ == "__main__":
    main()
