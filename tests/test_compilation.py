import numpy as np
import pytest

import bayesarm
from bayesarm import compilation


@pytest.mark.skipif(compilation._memory_maps() is None, reason="needs /proc (Linux)")
def test_compiled_programs_released_near_the_map_limit(paper):
    first = bayesarm.calibrate(paper)
    held = compilation._memory_maps()[0]
    assert not compilation.keep_under_map_limit(fraction=1.0)
    assert compilation.keep_under_map_limit(fraction=0.0)
    assert compilation._memory_maps()[0] < held
    # the programs compile again when next called, and give the same answer
    again = bayesarm.calibrate(paper)
    np.testing.assert_array_equal(again.fsbm.mean, first.fsbm.mean)
