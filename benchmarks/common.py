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


def timed_calibration(load, exact: str):
    """``(dataset, calibration with its recommendation, seconds)``: ``load()`` (a dataset),
    ``bayesarm.calibrate`` and ``recommend(..., exact=exact)``, each timed."""
    from bayesarm import calibrate
    from bayesarm.workflows.recommendation import recommend

    t0 = time.perf_counter()
    ds = load()
    t1 = time.perf_counter()
    cal = calibrate(ds)
    t2 = time.perf_counter()
    rec = recommend(cal, exact=exact)
    t3 = time.perf_counter()
    return ds, rec, {"load": t1 - t0, "calibrate": t2 - t1, "recommend": t3 - t2}


def point_figures(rec, split: str) -> dict:
    """``{belief: {rms_mm, coverage}}`` of the points of ``split`` under every belief of a
    calibration (coverage for the Bayesian ones): RMS of 3-D errors, +-k sd per coordinate."""
    out = {}
    for name in ("nominal", "regression", "fsbm", "nuts"):
        if name not in rec.beliefs:
            continue
        pred = rec.predict(rec.beliefs[name], name)["points"][split]
        out[name] = {"rms_mm": pred.rms_error() * 1e3}
        if name in ("fsbm", "nuts"):
            out[name]["coverage"] = pred.coverage()
    return out
