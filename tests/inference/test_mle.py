"""The MLE's boundary maxima: noise levels on the flat tail under their floor."""

import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesarm import fit_mle, load_dataset, model_for, prior_for
from bayesarm.datasets.recipes import six_dof_arm
from bayesarm.datasets.simulate import write_simulated_dataset
from bayesarm.inference.mle import at_bound


def test_a_level_within_one_curvature_sd_of_its_bound_is_at_it():
    """Held (KKT) where its gradient points down and the bound lies within one curvature sd;
    not where the gradient points up, nor where the bound is many sds away, nor without one."""
    lower = np.array([-20.0, -20.0, -20.0, -np.inf])
    x = np.array([-15.0, -15.0, -15.0, -15.0])
    g = np.array([-1e-9, 1e-3, -1.0, -1e-9])
    h = np.diag([-1e-6, -1e-6, -100.0, -1e-6])  # sds 1000, 1000, 0.1, 1000
    np.testing.assert_array_equal(at_bound(x, g, h, lower, 1e-6), [True, False, False, False])


@pytest.mark.slow  # ~36 s: five seating MLEs on a new design
def test_three_hole_campaigns_converge_under_the_seating_model():
    """A plate of three holes (three lengths per placement) leaves the seating error and the
    per-length noise barely separable: the MLE puts one of them on its flat tail a few
    percent of its floor's variance, where its scaled gradient stayed 5e-6 - 2e-5 however
    long Newton ran, and 5 of 25 prior draws ended in "did not converge" (exit 3 for a user;
    bench_seating_regimes.py regime 3: 29 of 100). These are those five."""
    prior = (
        "seating_sd_mm = 0.02\nseating_sd_halfrange_mm = 0.018\n"
        "length_noise_mm = 0.005\nlength_noise_halfrange_mm = 0.0045\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = write_simulated_dataset(
            Path(tmp), six_dof_arm(), np.zeros(9), num_configs=25, num_holes=3, seed=3,
            prior_toml=prior,
        )  # fmt: skip
        with (folder / "dataset.toml").open("a") as fh:
            fh.write('[errors]\nmodel = "seating"\nfloor_mm = 0.001\n')
        ds = load_dataset(folder)
    model = model_for(ds)
    design = model.check_data(ds.measurements("calibration"))
    prior = prior_for(ds, model)
    rng = np.random.default_rng(0)
    chol = np.linalg.cholesky(prior.cov)
    truths = [prior.mean + chol @ rng.standard_normal(model.num_params) for _ in range(13)]
    for i in (0, 4, 10, 11, 12):
        data = model.simulate(jax.random.PRNGKey(i), jnp.asarray(truths[i]), design)
        mle = fit_mle(model, data)
        held = mle.diagnostics["at_lower_bound"]
        assert len(held) == 1 and held[0] in ("lambda", "lambda_seating"), held
