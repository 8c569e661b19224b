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
from bayesarm.inference.mle import at_bound, climb, newton_polish


def test_a_level_within_one_curvature_sd_of_its_bound_is_at_it():
    """Held (KKT) where its gradient points down and the bound lies within one curvature sd;
    not where the gradient points up, nor where the bound is many sds away, nor without one."""
    lower = np.array([-20.0, -20.0, -20.0, -np.inf])
    x = np.array([-15.0, -15.0, -15.0, -15.0])
    g = np.array([-1e-9, 1e-3, -1.0, -1e-9])
    h = np.diag([-1e-6, -1e-6, -100.0, -1e-6])  # sds 1000, 1000, 0.1, 1000
    np.testing.assert_array_equal(at_bound(x, g, h, lower, 1e-6), [True, False, False, False])


def test_a_climb_judged_by_the_value_reaches_the_maximum_newton_cannot():
    """On a bump ``exp(-|x - c|^2)`` started where it is convex, Newton's steps judged by the
    gradient they leave head away (the tail is flatter); the climb judged by the value reaches
    the top, in the free parameters only, onto a bound where the top is past it, one estimate
    or a batch, and the Newton polish then accepts it."""
    centre = jnp.array([0.3, -0.2, 0.0])

    def bump(x):
        return jnp.exp(-jnp.sum((x - centre) ** 2, axis=-1))

    derivatives = jax.jit(jax.vmap(lambda v: (jax.grad(bump)(v), jax.hessian(bump)(v))))
    bumps = jax.jit(bump)

    def value(x, data):
        return bumps(x)

    def grad_hessian(x, data):
        g, h = derivatives(jnp.atleast_2d(x))
        return (g, h) if x.ndim == 2 else (g[0], h[0])

    start = np.array([2.0, 1.5, 0.7])
    lower = np.full(3, -np.inf)
    stuck = newton_polish(grad_hessian, start, None, gtol=1e-8, lower=lower)
    assert not stuck.ok
    top = climb(value, grad_hessian, start, None, free=[0, 1], lower=lower)
    np.testing.assert_allclose(top[:2], centre[:2], atol=1e-3)
    assert top[2] == 0.7  # not free: held
    bounded = climb(value, grad_hessian, start, None, free=[0, 1], lower=[0.5, -np.inf, -np.inf])
    assert bounded[0] == 0.5 and abs(bounded[1] - centre[1]) < 1e-3
    batch = climb(value, grad_hessian, np.stack([start, -start]), None, free=[0, 1, 2], lower=lower)
    np.testing.assert_allclose(batch, np.stack([centre, centre]), atol=1e-3)
    polished = newton_polish(grad_hessian, batch, None, gtol=1e-8, lower=lower)
    assert polished.ok.all()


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
