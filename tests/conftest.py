import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
# The CLI keeps XLA compilations in a persistent cache (bayesarm.compilation): in the tests, one
# of their own (shared by Dask workers and subprocesses through the environment), not ~/.cache.
if "BAYESARM_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="bayesarm-test-jax-")
    os.environ["BAYESARM_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

import bayesarm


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
