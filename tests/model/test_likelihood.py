"""The one log-likelihood: its value, its two normalisations, its derivatives, float64 only."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from bayesarm import DataError, Lengths, Model, NumericalError, Term, predicted_lengths
from bayesarm.model.lengths import _distances
from bayesarm.model.likelihood import gaussian_log_likelihood, gaussian_pointwise_log_likelihood

from helpers import length_model, simulate_lengths, six_joint_arm


def _loglik(arm, params, data, normalisation="gaussian"):
    return length_model(arm, normalisation).log_likelihood(jnp.asarray(params), {"lengths": data})


def test_gaussian_normalisation_is_the_normal_log_density():
    arm = six_joint_arm()
    truth = np.append(np.full(arm.num_free, 1e-3), np.log(2e-4))
    data = simulate_lengths(arm, truth, num_lengths=50)
    params = truth + 1e-4
    resid = np.asarray(data.length) - np.asarray(predicted_lengths(params[:-1], arm, data))
    expected = scipy.stats.norm.logpdf(resid, scale=np.exp(params[-1])).sum()
    np.testing.assert_allclose(float(_loglik(arm, params, data)), expected, rtol=1e-12)


def test_paper_normalisation_differs_by_half_m_lambda():
    arm = six_joint_arm()
    truth = np.append(np.zeros(arm.num_free), np.log(1e-3))
    data = simulate_lengths(arm, truth, num_lengths=30)
    for lam in (-7.0, -5.0):
        p = np.append(np.zeros(arm.num_free), lam)
        diff = _loglik(arm, p, data, "paper") - _loglik(arm, p, data, "gaussian")
        np.testing.assert_allclose(float(diff), 0.5 * 30 * lam, rtol=1e-12)


def test_model_validation(paper):
    data = paper.lengths("calibration")
    with pytest.raises(DataError, match="unknown likelihood normalisation 'gauss'"):
        Model(paper.arm, (Term(Lengths()),), "gauss")
    with pytest.raises(DataError, match="readings have 3 joints, the arm 6"):
        length_model(six_joint_arm()).check_data(data)
    with pytest.raises(DataError, match="no lengths measurements given"):
        Model(paper.arm, (Term(Lengths()),)).check_data({})
    with pytest.raises(DataError, match="listed twice"):
        Model(paper.arm, (Term(Lengths()), Term(Lengths())))


def test_float32_jax_is_refused(paper):
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(NumericalError, match="float32"):
            Model(paper.arm, (Term(Lengths()),))
    finally:
        jax.config.update("jax_enable_x64", True)
    assert jnp.zeros(1).dtype == jnp.float64


def test_fast_derivatives_equal_plain_autodiff_and_finite_differences(paper):
    """The forward-Jacobian JVP of every prediction changes speed, not values (per length: 30
    lengths and the rolled joint loop show it, at a fraction of the compilation)."""
    arm, data = paper.arm.rolled(), Lengths().take(paper.lengths("calibration"), range(30))
    x = jnp.asarray(np.append(np.random.default_rng(4).normal(scale=2e-3, size=8), -6.3))

    def plain(p):
        y = data.length - _distances(arm, p[:-1], data)
        return -0.5 * jnp.exp(-2 * p[-1]) * jnp.sum(y * y) - data.num_lengths * p[-1]

    def fast(p):
        return _loglik(arm, p, data) + 0.5 * data.num_lengths * jnp.log(2 * jnp.pi)

    fast, plain = jax.jit(fast), jax.jit(plain)
    g, h = jax.jit(jax.grad(fast))(x), jax.jit(jax.hessian(fast))(x)
    g_ref, h_ref = jax.jit(jax.grad(plain))(x), jax.jit(jax.hessian(plain))(x)
    np.testing.assert_allclose(g, g_ref, rtol=1e-9, atol=1e-9 * np.abs(g).max())
    np.testing.assert_allclose(h, h_ref, rtol=1e-9, atol=1e-9 * np.abs(h).max())
    step = 1e-7
    fd = np.array([(fast(x + step * e) - fast(x - step * e)) / (2 * step) for e in np.eye(9)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(g).max())
    with pytest.raises(NotImplementedError, match="in the parameters only"):
        jax.jvp(
            lambda ca: predicted_lengths(x[:-1], arm, data._replace(cos_a=ca)),
            (data.cos_a,),
            (jnp.ones_like(data.cos_a),),
        )


@pytest.mark.parametrize("normalisation", ["gaussian", "paper"])
def test_pointwise_log_likelihood_sums_to_the_log_likelihood(normalisation):
    """Per value (what PSIS-LOO reads from posterior.nc), summing to the closed form; for the
    gaussian normalisation each is the normal log density."""
    rng = np.random.default_rng(5)
    residuals = (jnp.asarray(rng.normal(size=7) * 1e-3), jnp.asarray(rng.normal(size=(4,)) * 1e-3))
    lam = np.log(1.3e-3)
    pointwise = gaussian_pointwise_log_likelihood(residuals, lam, normalisation)
    total = sum(float(jnp.sum(v)) for v in pointwise)
    assert total == pytest.approx(
        float(gaussian_log_likelihood(residuals, lam, normalisation)), rel=1e-13
    )
    if normalisation == "gaussian":
        expected = scipy.stats.norm.logpdf(np.asarray(residuals[0]), scale=np.exp(lam))
        np.testing.assert_allclose(np.asarray(pointwise[0]), expected, rtol=1e-13)
