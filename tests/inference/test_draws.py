"""load_draws on files bayesarm did not write, and its refusals (the file round trip of every
model is in test_models.py)."""

import numpy as np
import pytest

from bayesarm import Block, DataError, Layout, _arviz, load_draws
from bayesarm.inference.draws import simulations_file


def _write(path, groups, **kw):
    idata = _arviz.from_groups(groups, coords={}, dims={}, attrs=kw.get("attrs", {}))
    _arviz.write_netcdf(idata, path)
    return path


def test_any_inference_data_with_scalar_draws_loads(tmp_path):
    """A file from another sampler: scalar variables over (chain, draw) become parameters (its
    vector-valued ones are left out), in a flat block."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(3, 40)), rng.normal(size=(3, 40))
    path = _write(
        tmp_path / "other.nc", {"posterior": {"a": a, "b": b, "v": rng.normal(size=(3, 40, 2))}}
    )
    post = load_draws(path)
    assert post.names == ("a", "b") and post.draws.shape == (3, 40, 2)
    np.testing.assert_array_equal(post.draws[..., 1], b)
    assert post.mean == pytest.approx([a.mean(), b.mean()])
    assert [blk.name for blk in post.layout.blocks] == ["parameters"]


def test_refusals_name_the_file(tmp_path):
    with pytest.raises(DataError, match="no such file"):
        load_draws(tmp_path / "missing.nc")
    junk = tmp_path / "junk.nc"
    junk.write_bytes(b"not a netCDF file at all")
    with pytest.raises(DataError, match=r"junk\.nc: not a netCDF InferenceData file"):
        load_draws(junk)
    path = _write(tmp_path / "prior_only.nc", {"prior": {"a": np.zeros((2, 5))}})
    with pytest.raises(DataError, match=r"prior_only\.nc: no 'posterior' group"):
        load_draws(path)
    path = _write(tmp_path / "vector.nc", {"posterior": {"v": np.zeros((2, 5, 3))}})
    with pytest.raises(DataError, match=r"vector\.nc: the posterior group needs scalar variables"):
        load_draws(path)


def test_a_validation_runs_draws_load_one_simulation_at_a_time(tmp_path):
    """validate's posterior.nc: the draws of every simulation with draws (a failed one has
    none), each read back by its index; the true parameters beside them."""
    rng = np.random.default_rng(1)
    layout = Layout((Block("deviation", ("a", "b"), "kinematic", ("m", "rad")),))
    runs = [
        {"draws": rng.normal(size=(2, 30, 2)), "stat_diverging": np.zeros((2, 30), bool)},
        {},  # failed: no draws
        {"draws": rng.normal(size=(2, 30, 2)), "stat_diverging": np.ones((2, 30), bool)},
    ]
    theta = rng.normal(size=(3, 2))
    path = tmp_path / "posterior.nc"
    path.write_bytes(simulations_file(layout.names, layout, [10, 11, 12], theta, runs))
    one = load_draws(path, simulation=12)
    np.testing.assert_array_equal(one.draws, runs[2]["draws"])
    assert one.layout == layout and one.diagnostics["sample_stats"]["diverging"].all()
    truth = _arviz.group(_arviz.read_netcdf(path), "constant_data")
    np.testing.assert_array_equal(truth["true_b"].sel(simulation=10).values, theta[0, 1])
    with pytest.raises(
        DataError, match=r"2 validation simulations; pass simulation= one of \[10, 12\]"
    ):
        load_draws(path)
    with pytest.raises(DataError, match="got 11"):
        load_draws(path, simulation=11)
