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


@pytest.mark.parametrize("where", ["XDG_CACHE_HOME", "BAYESARM_CACHE_DIR"])
def test_an_unwritable_cache_folder_turns_the_cache_off_with_one_warning(
    tmp_path, monkeypatch, capsys, where
):
    import jax

    blocker = tmp_path / "a-file"  # a folder cannot be made under a file (even as root)
    blocker.write_text("x")
    monkeypatch.delenv("BAYESARM_CACHE_DIR", raising=False)
    monkeypatch.setenv(where, str(blocker / "cache"))
    before = jax.config.jax_compilation_cache_dir
    compilation.enable_compilation_cache()
    err = capsys.readouterr().err
    assert err.startswith("bayesarm: warning: compilation cache off: cannot write")
    assert err.count("\n") == 1 and str(blocker) in err
    assert jax.config.jax_compilation_cache_dir == before
