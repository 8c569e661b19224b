"""The plain-JAX dense linear algebra of noise models (bayesarm.model.linalg) and the bounded
maximiser of a noise block (bayesarm.model.noise.maximise_levels)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesarm.model.linalg import cholesky, forward_solve, lower_inverse, solve_pd
from bayesarm.model.noise import maximise_levels


@pytest.fixture(scope="module")
def spd():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 4, 6, 6))
    return a @ np.swapaxes(a, -1, -2) + 0.1 * np.eye(6), rng.normal(size=(3, 4, 6))


def test_factors_and_solves_match_lapack(spd):
    a, b = spd
    low = np.asarray(cholesky(jnp.asarray(a)))
    np.testing.assert_allclose(low, np.linalg.cholesky(a), atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(forward_solve(jnp.asarray(low), jnp.asarray(b))),
        np.linalg.solve(low, b[..., None])[..., 0],
        rtol=1e-10,
    )
    inv = np.asarray(lower_inverse(jnp.asarray(low)))
    np.testing.assert_allclose(inv, np.linalg.inv(low), atol=1e-9 * np.abs(inv).max())
    np.testing.assert_allclose(
        np.asarray(solve_pd(jnp.asarray(a), jnp.asarray(b))),
        np.linalg.solve(a, b[..., None])[..., 0],
        rtol=1e-8,
    )


def test_solve_of_an_indefinite_matrix_is_nan(spd):
    a, b = spd
    assert np.all(np.isnan(np.asarray(solve_pd(jnp.asarray(-a), jnp.asarray(b)))))


def _variance_profile(residuals, floor):
    """The Gaussian log-likelihood of ``residuals`` in its log sd above a floor."""
    r2, n = float(np.sum(residuals**2)), residuals.size

    def f(v):
        var = floor**2 + jnp.exp(2.0 * v[0])
        return -0.5 * (r2 / var + n * jnp.log(var))

    return f, r2 / n


@pytest.mark.parametrize("sd", [1e-4, 3e-3, 0.2])
def test_the_maximum_of_a_variance_above_a_floor(sd):
    """One level above a floor: the maximum is the level whose variance plus the floor's is the
    mean square, from starts far on either side."""
    floor = 1e-5
    residuals = np.random.default_rng(1).normal(scale=sd, size=200)
    f, ms = _variance_profile(residuals, floor)
    lower = np.log(floor) - 8.0
    for start in (-15.0, 0.0, np.log(sd) + 3.0):
        v = maximise_levels(jax.jit(f), jnp.array([start]), jnp.array([lower]))
        # stopped within 1e-7 curvature sds: the variance to ~1e-7 sqrt(2 / n)
        assert float(floor**2 + jnp.exp(2.0 * v[0])) == pytest.approx(ms, rel=1e-7)


def test_a_level_under_its_floor_stops_at_its_bound():
    """Residuals smaller than the floor: the likelihood rises as the level falls and is flat
    below the floor; the maximiser stops at the bound (where BFGS walked on to its step
    limit), from above or below."""
    floor = 1e-3
    residuals = np.random.default_rng(2).normal(scale=1e-5, size=50)
    f, _ = _variance_profile(residuals, floor)
    lower = np.log(floor) - 8.0
    for start in (np.log(floor) - 2.0, 0.0):
        v = maximise_levels(jax.jit(f), jnp.array([start]), jnp.array([lower]))
        assert float(v[0]) == pytest.approx(lower)
