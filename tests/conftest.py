import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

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
