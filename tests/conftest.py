import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
# One persistent XLA compilation cache for the session, shared through the environment by this
# process, the CLI's subprocesses, notebook kernels and Dask workers (JAX reads
# JAX_COMPILATION_CACHE_DIR when it is imported): a program any of them compiled is not compiled
# again. Not ~/.cache: the tests leave nothing behind.
if "BAYESARM_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="bayesarm-test-jax-")
    os.environ["BAYESARM_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
if os.environ["BAYESARM_CACHE_DIR"]:
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.environ["BAYESARM_CACHE_DIR"])
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import bayesarm

from helpers import FAST_COMPILE_FLAGS


def pytest_configure(config):
    """The default tier (``-m "not slow"``) compiles at XLA's lowest backend optimisation level
    unless the environment sets XLA_FLAGS itself: it compiles thousands of small programs and
    runs most of them a few times, so LLVM's passes are much of its cost (measured on the 2-core
    machine, tests/model/test_seating.py and tests/test_models.py: 166 s -> 132 s, CPU 229 s ->
    170 s). Every other selection (the slow tier) compiles as users get it: its programs run
    long (NUTS, SBC, EM on session models), and unoptimised code multiplies their run time (the
    eight-day session calibration: 35 s -> 441 s; the slow tier went past CI's 90 minutes).
    XLA reads the flag when its first backend starts, after this hook (importing bayesarm starts
    none); xdist's workers and the tests' subprocesses inherit it. tests/test_compilation.py
    checks that both levels give the same numbers. ``BAYESARM_TEST_XLA`` says which was chosen
    (``fast``, ``production``, or ``environment`` where XLA_FLAGS was set already)."""
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized():  # then XLA has read its flags already
        raise pytest.UsageError("tests/conftest.py: a JAX backend started before the tiers' flags")
    if "XLA_FLAGS" in os.environ:
        os.environ.setdefault("BAYESARM_TEST_XLA", "environment")
    elif config.getoption("markexpr", "") == "not slow":
        os.environ["XLA_FLAGS"] = FAST_COMPILE_FLAGS
        os.environ["BAYESARM_TEST_XLA"] = "fast"
    else:
        os.environ["BAYESARM_TEST_XLA"] = "production"


@pytest.fixture(scope="module", autouse=True)
def _memory_maps_released():
    """A worker runs hundreds of tests in one process; after each module it releases compiled
    programs if it holds more than a third of its memory maps (the slow tier once ran out: LLVM
    "Cannot allocate memory" with RAM free). The library does the same, at half, before it
    builds a program."""
    yield
    bayesarm.compilation.keep_under_map_limit(fraction=1 / 3)


@pytest.fixture(scope="session")
def paper():
    return bayesarm.paper_dataset()


@pytest.fixture(scope="session")
def cal_paper(paper):
    """The calibration with the paper's likelihood normalisation (reproduces eq. (34))."""
    return bayesarm.calibrate(paper, normalisation="paper")


@pytest.fixture(scope="session")
def cal_gaussian(paper):
    """The calibration with the correct Gaussian likelihood (the default)."""
    return bayesarm.calibrate(paper)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config, items):
    """``@pytest.mark.slow_for(*cases)``: the test's cases (a parameter's or a parametrised
    fixture's value) that cost minutes run in the slow tier; its other cases in the default."""
    for item in items:
        marker = item.get_closest_marker("slow_for")
        callspec = getattr(item, "callspec", None)
        if marker and callspec and set(map(str, callspec.params.values())) & set(marker.args):
            item.add_marker(pytest.mark.slow)
