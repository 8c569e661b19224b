"""Where the first run of ``bayesarm calibrate`` (or ``compare``) goes (issue 26, item 1), for
every bundled dataset, cold (no persistent compilation cache) and cached (a cache filled by one
earlier run).

Each run is a fresh process that times ``import bayesarm``, then runs the command through
:func:`bayesarm.cli.main` with JAX's monitoring events recorded: tracing (jaxpr), lowering
(StableHLO), XLA compilation per program (its name and seconds; with the cache filled this is
mostly loading the cached executable; tracing and lowering happen either way, as the cache is
keyed by the lowered program), and the rest (NumPy, solvers' host loops, figures, writing
the report). Beside them, in the same run, the baseline: ``import bayesarm`` alone in a fresh
process; every total is also given as a ratio to it (the machines are shared and noisy).

Prints a table, and writes benchmarks/results/bench_first_run.json (bench_first_run_compare.json
with ``--commands compare``) with the date and machine.

Run: python benchmarks/bench_first_run.py [--datasets paper,six-dof-tracker] [--repeats N]
[--commands calibrate,compare] (``compare``: its default NUTS run, 4 chains x (1000 warmup +
1000 draws))
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

from bayesarm.datasets import BUNDLED
from common import write_result

#: Runs in the fresh process: prints one JSON line with the breakdown.
_DRIVER = r"""
import collections, json, sys, time
t0 = time.perf_counter()
import bayesarm
from jax import monitoring
t_import = time.perf_counter() - t0
phases = collections.Counter()
programs = collections.Counter()
traces = collections.Counter()
def duration(event, seconds, **kw):
    name = event.rsplit("/", 1)[-1]
    phases[name] += seconds
    if name == "backend_compile_duration":
        programs[kw.get("fun_name", "?")] += seconds
    elif name == "jaxpr_trace_duration":
        traces[kw.get("fun_name", "?")] += seconds
monitoring.register_event_duration_secs_listener(duration)
t1 = time.perf_counter()
from bayesarm.cli import main
code = main(sys.argv[1:])
t_command = time.perf_counter() - t1
print(json.dumps({"exit": code, "import": t_import, "command": t_command,
                  "phases": dict(phases), "programs": dict(programs),
                  "traces": dict(traces)}))
"""


def _run(argv: list[str], cache: str) -> dict:
    env = {**os.environ, "BAYESARM_CACHE_DIR": cache}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    done = subprocess.run(
        [sys.executable, "-c", _DRIVER, *argv], capture_output=True, text=True, env=env
    )
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed:\n{done.stderr[-2000:]}")
    record = json.loads(done.stdout.strip().splitlines()[-1])
    if record["exit"] != 0:
        raise SystemExit(f"{' '.join(argv)} exited {record['exit']}:\n{done.stderr[-2000:]}")
    return record


def _import_seconds() -> float:
    code = "import time; t = time.perf_counter(); import bayesarm; print(time.perf_counter() - t)"
    env = {**os.environ, "BAYESARM_CACHE_DIR": ""}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    if done.returncode != 0:
        raise SystemExit(f"import bayesarm failed:\n{done.stderr[-2000:]}")
    return float(done.stdout.strip())


def _breakdown(record: dict) -> dict:
    phases = record["phases"]
    trace = phases.get("jaxpr_trace_duration", 0.0)
    lower = phases.get("jaxpr_to_mlir_module_duration", 0.0)
    compile_ = phases.get("backend_compile_duration", 0.0)
    top = sorted(record["programs"].items(), key=lambda kv: -kv[1])
    traced = sorted(record["traces"].items(), key=lambda kv: -kv[1])
    return {
        "import_s": record["import"],
        "command_s": record["command"],
        "total_s": record["import"] + record["command"],
        "trace_s": trace,
        "lower_s": lower,
        "compile_s": compile_,
        "cache_retrieval_s": phases.get("cache_retrieval_time_sec", 0.0),
        "rest_s": record["command"] - trace - lower - compile_,
        "num_programs": len(top),
        "programs_s": dict(top[:8]),
        "traces_s": dict(traced[:8]),
    }


def _median(records: list[dict]) -> dict:
    """The run of median total time (its breakdown kept whole)."""
    return sorted(records, key=lambda r: r["total_s"])[len(records) // 2]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--datasets", default=",".join(BUNDLED))
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument(
        "--commands", default="calibrate", help="comma-separated: calibrate, compare (NUTS)"
    )
    args = parser.parse_args()
    rows = {}
    baseline = statistics.median(_import_seconds() for _ in range(max(3, args.repeats)))
    for command in args.commands.split(","):
        for name in args.datasets.split(","):
            with tempfile.TemporaryDirectory() as out, tempfile.TemporaryDirectory() as cache:
                argv = [command, name, "--out", out]
                cold = [_breakdown(_run(argv, "")) for _ in range(args.repeats)]
                _run(argv, cache)  # fills the cache
                cached = [_breakdown(_run(argv, cache)) for _ in range(args.repeats)]
            key = name if command == "calibrate" else f"{command} {name}"
            rows[key] = {"cold": _median(cold), "cached": _median(cached)}
            for state, r in rows[key].items():
                r["ratio_to_import"] = r["total_s"] / baseline
                print(
                    f"{key:20s} {state:6s} total {r['total_s']:6.1f} s "
                    f"({r['ratio_to_import']:4.1f}x import)  import {r['import_s']:4.1f}  trace "
                    f"{r['trace_s']:4.1f}  lower {r['lower_s']:4.1f}  compile "
                    f"{r['compile_s']:5.1f} ({r['num_programs']} programs; cache loads "
                    f"{r['cache_retrieval_s']:4.1f})  rest {r['rest_s']:4.1f}",
                    flush=True,
                )
    print(f"baseline: import bayesarm in a fresh process {baseline:.2f} s")
    commands = args.commands.split(",")
    name = "bench_first_run" + "".join(f"_{c}" for c in commands if c != "calibrate")
    out = write_result(
        name,
        {"import_bayesarm_s": baseline, "repeats": args.repeats, "datasets": rows},
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
