"""The one log-likelihood: its value, its two normalisations, and its refusal of float32."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from bayesarm import DataError, LengthModel, NumericalError, log_likelihood, predicted_lengths

from helpers import simulate_lengths, six_joint_arm


def test_gaussian_normalisation_is_the_normal_log_density():
    arm = six_joint_arm()
    truth = np.append(np.full(arm.num_free, 1e-3), np.log(2e-4))
    data = simulate_lengths(arm, truth, num_lengths=50)
    params = truth + 1e-4
    resid = np.asarray(data.length) - np.asarray(predicted_lengths(params[:-1], arm, data))
    expected = scipy.stats.norm.logpdf(resid, scale=np.exp(params[-1])).sum()
    got = float(log_likelihood(jnp.asarray(params), arm, data, "gaussian"))
    np.testing.assert_allclose(got, expected, rtol=1e-12)


def test_paper_normalisation_differs_by_half_m_lambda():
    arm = six_joint_arm()
    truth = np.append(np.zeros(arm.num_free), np.log(1e-3))
    data = simulate_lengths(arm, truth, num_lengths=30)
    for lam in (-7.0, -5.0):
        p = jnp.asarray(np.append(np.zeros(arm.num_free), lam))
        diff = log_likelihood(p, arm, data, "paper") - log_likelihood(p, arm, data, "gaussian")
        np.testing.assert_allclose(float(diff), 0.5 * 30 * lam, rtol=1e-12)


def test_model_validation(paper):
    data = paper.lengths("calibration")
    with pytest.raises(DataError, match="unknown likelihood normalisation 'gauss'"):
        LengthModel(paper.arm, data, "gauss")
    with pytest.raises(DataError, match="readings have 3 joints, the arm 6"):
        LengthModel(six_joint_arm(), data)


def test_float32_jax_is_refused(paper):
    jax.config.update("jax_enable_x64", False)
    try:
        with pytest.raises(NumericalError, match="float32"):
            LengthModel(paper.arm, paper.lengths("calibration"))
    finally:
        jax.config.update("jax_enable_x64", True)
    assert jnp.zeros(1).dtype == jnp.float64


def test_fast_derivatives_equal_plain_autodiff_and_finite_differences(paper):
    """predicted_lengths' custom JVP (forward-mode Jacobian) changes speed, not values."""
    from bayesarm.likelihood import _lengths

    arm, data = paper.arm, paper.lengths("calibration")
    x = jnp.asarray(np.append(np.random.default_rng(4).normal(scale=2e-3, size=8), -6.3))

    def plain(p):
        y = data.length - _lengths(p[:-1], arm, data)
        return -0.5 * jnp.exp(-2 * p[-1]) * jnp.sum(y * y) - data.num_lengths * p[-1]

    def fast(p):
        return log_likelihood(p, arm, data, "gaussian")

    fast, plain = jax.jit(fast), jax.jit(plain)
    g, h = jax.jit(jax.grad(fast))(x), jax.jit(jax.hessian(fast))(x)
    g_ref, h_ref = jax.jit(jax.grad(plain))(x), jax.jit(jax.hessian(plain))(x)
    np.testing.assert_allclose(g, g_ref, rtol=1e-9, atol=1e-9 * np.abs(g).max())
    np.testing.assert_allclose(h, h_ref, rtol=1e-9, atol=1e-9 * np.abs(h).max())
    step = 1e-7
    fd = np.array([(fast(x + step * e) - fast(x - step * e)) / (2 * step) for e in np.eye(9)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * np.abs(g).max())
    with pytest.raises(NotImplementedError, match="deviations only"):
        jax.jvp(
            lambda ca: predicted_lengths(x[:-1], arm, data._replace(cos_a=ca)),
            (data.cos_a,),
            (jnp.ones_like(data.cos_a),),
        )
