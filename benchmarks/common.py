"""What every benchmark records beside its figures: when, on what, and where the file goes."""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
import time
from pathlib import Path

import jax
import numpyro

RESULTS = Path(__file__).parent / "results"


def run_info() -> dict:
    """Date (UTC) and machine of this run."""
    return {
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            "jax": jax.__version__,
            "numpyro": numpyro.__version__,
            "backend": jax.default_backend(),
        },
    }


def write_result(name: str, result: dict) -> Path:
    """Write ``result`` (with :func:`run_info`) to benchmarks/results/NAME.json."""
    RESULTS.mkdir(exist_ok=True)
    out = RESULTS / f"{name}.json"
    out.write_text(json.dumps({**run_info(), **result}, indent=2) + "\n")
    return out


def timeit(fn, repeats: int) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeats`` calls (after one warm-up call)."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)
