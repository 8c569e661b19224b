"""Regression (eqs. (7)-(8)) and MLE (appendix A) on the paper data."""

import numpy as np
import pytest

from bayesarm import NumericalError, fit_mle, fit_regression, model_for

from helpers import NOMINAL_RMS, REGRESSION_DEVIATION, REGRESSION_RMS


def test_nominal_and_regression_rms_reproduce_table_iv(cal_gaussian):
    for split in ("calibration", "verification"):
        nominal = cal_gaussian.predictions["nominal"]["lengths"][split].rms_error() * 1e3
        reg = cal_gaussian.predictions["regression"]["lengths"][split].rms_error() * 1e3
        assert round(nominal, 3) == NOMINAL_RMS[split]
        assert round(reg, 3) == REGRESSION_RMS[split]


def test_regression_deviations(cal_gaussian):
    reg = cal_gaussian.regression
    assert reg.converged and reg.diagnostics["jacobian_rank"] == 8
    for name, value in REGRESSION_DEVIATION.items():
        assert abs(reg.deviation[reg.names.index(name)] - value) <= 5e-6, name


def test_regression_reports_non_convergence(paper):
    with pytest.raises(NumericalError, match="regression did not converge after 2 steps"):
        fit_regression(model_for(paper), paper.measurements(), max_steps=2)


@pytest.mark.parametrize("normalisation", ["gaussian", "paper"])
def test_mle_kinematics_equal_regression_and_lambda_is_profile(
    paper, cal_gaussian, cal_paper, normalisation
):
    # Eq. (B2): the kinematic MLE is the regression solution; lambda* from d l / d lambda = 0.
    cal = cal_gaussian if normalisation == "gaussian" else cal_paper
    np.testing.assert_allclose(cal.mle.deviation, cal.regression.deviation, rtol=0, atol=1e-9)
    # d l / d lambda = 0: exp(lambda) = RMS ("gaussian") or sqrt(2) RMS ("paper").
    rms = cal.regression.diagnostics["rms"]
    factor = 1.0 if normalisation == "gaussian" else np.sqrt(2.0)
    np.testing.assert_allclose(np.exp(cal.mle.lam), factor * rms, rtol=1e-7)
    assert cal.regression.lam == pytest.approx(np.log(rms), abs=1e-12)
    assert cal.mle.cov is not None and cal.mle.diagnostics["information"] == "positive definite"


def test_mle_reports_non_convergence(paper):
    with pytest.raises(NumericalError, match="maximum-likelihood fit did not converge"):
        fit_mle(model_for(paper), paper.measurements(), gtol=1e-30)


def test_newton_polish_recovers_where_the_newton_step_overshoots():
    """``l(x) = -sqrt(1 + x^2)`` is concave but flattens far out: from x = 2 the Newton step
    lands at -8, further from the maximum; the polish then takes shorter ascent steps and
    converges (it used to stop there, unaccepted: what failed 6 of 100 marginal expansions of
    simulated seating-scale data, where two noise levels trade off). A batch polishes each
    row on its own."""
    import jax.numpy as jnp

    from bayesarm.inference.mle import _ascent_step, newton_polish

    def grad_hessian(x, data):
        r = jnp.sqrt(1.0 + x**2)
        return -x / r, (-1.0 / r**3)[..., None] * jnp.eye(1)

    one = newton_polish(grad_hessian, np.array([2.0]), None, gtol=1e-9)
    assert one.ok and abs(one.x[0]) < 1e-6
    batch = newton_polish(grad_hessian, np.array([[2.0], [0.1], [-3.0]]), None, gtol=1e-9)
    assert batch.ok.all() and np.abs(batch.x).max() < 1e-6
    # the modified step: Newton's where H is negative definite, uphill where it is not
    h = np.array([[-2.0, 0.0], [0.0, 0.5]])
    g = np.array([1.0, 1.0])
    np.testing.assert_allclose(_ascent_step(-np.eye(2) * 4.0, g), g / 4.0)
    step = _ascent_step(h, g)
    np.testing.assert_allclose(step, [0.5, 2.0])
    assert step @ g > 0
