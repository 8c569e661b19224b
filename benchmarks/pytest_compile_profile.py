"""A pytest plugin: JAX tracing, lowering and compilation time, and persistent-cache hits and
misses, per test (its setup included), from jax.monitoring's events; where docs/testing.md's
split of the default tier comes from.

Run: PYTHONPATH=benchmarks python -m pytest -p pytest_compile_profile
Each process (every xdist worker) writes its record to $COMPILE_PROFILE_OUT (default
benchmarks/out/compile_profile)/<worker>.json: {test id: {event: seconds or count, "wall": s}}.
Subprocesses (the CLI's, the notebooks' kernels) are not counted.
"""

import collections
import json
import os
import time
from pathlib import Path

import pytest
from jax import monitoring

_current = ["<collect>"]
_stats = collections.defaultdict(collections.Counter)


def _duration(event, secs, **kw):
    _stats[_current[0]][event.rsplit("/", 1)[-1]] += secs


def _event(event, **kw):
    _stats[_current[0]]["n_" + event.rsplit("/", 1)[-1]] += 1


monitoring.register_event_duration_secs_listener(_duration)
monitoring.register_event_listener(_event)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _current[0] = item.nodeid
    t = time.perf_counter()
    yield
    _stats[item.nodeid]["wall"] += time.perf_counter() - t
    _current[0] = "<between>"


def pytest_sessionfinish(session):
    wid = os.environ.get("PYTEST_XDIST_WORKER", "main")
    default = Path(__file__).parent / "out" / "compile_profile"
    out = Path(os.environ.get("COMPILE_PROFILE_OUT", default))
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{wid}.json").write_text(json.dumps({k: dict(v) for k, v in _stats.items()}))
