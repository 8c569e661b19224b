"""Where the vectorised validation's time goes, per error model: its batched stages timed.

    python benchmarks/bench_validation_stages.py [--simulations N]

For the paper's arm under the iid and the seating error models, runs the fsbm validation of N
simulations (default 64: one compiled batch) twice in one process (first: compiling; second:
compiled) and times every call of each batched stage (`bayesarm.validation.gaussian`: the MLE's
least squares and noise profile, the Hessians, FSBM's moments). Ratios seating / iid are of
the same run (the machine is shared). Writes benchmarks/results/bench_validation_stages.json.
"""

from __future__ import annotations

import argparse
import time

import jax

from bayesarm.validation import gaussian, load_problem, validate
from common import write_result


def timed_stages(timings: dict):
    """``gaussian._stages`` with every stage's calls timed into ``timings``."""
    build = gaussian._stages

    def stages(model):
        out = {}
        for name, fn in build(model).items():

            def timed(*args, _fn=fn, _name=name):
                start = time.perf_counter()
                result = jax.block_until_ready(_fn(*args))
                timings.setdefault(_name, []).append(time.perf_counter() - start)
                return result

            out[name] = timed
        return out

    return stages


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--simulations", type=int, default=64)
    args = parser.parse_args()
    runs = {}
    for error_model in ("iid", "seating"):
        problem = load_problem("paper", error_model=error_model)
        for rep in ("compiling", "compiled"):
            timings: dict = {}
            gaussian._stages, original = timed_stages(timings), gaussian._stages
            try:
                start = time.perf_counter()
                validate(problem=problem, engines=("fsbm",), num_simulations=args.simulations)
                total = time.perf_counter() - start
            finally:
                gaussian._stages = original
            runs[f"{error_model}_{rep}"] = {
                "total_seconds": total,
                "stages": {k: {"calls": len(v), "seconds": sum(v)} for k, v in timings.items()},
            }
            print(error_model, rep, f"{total:.1f} s", runs[f"{error_model}_{rep}"]["stages"])
    ratios = {
        rep: runs[f"seating_{rep}"]["total_seconds"] / runs[f"iid_{rep}"]["total_seconds"]
        for rep in ("compiling", "compiled")
    }
    print("seating / iid:", ratios)
    write_result(
        "bench_validation_stages",
        {"simulations": args.simulations, "runs": runs, "ratio_seating_over_iid": ratios},
    )


if __name__ == "__main__":
    main()
