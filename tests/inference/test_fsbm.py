"""FSBM (eqs. (15)-(20)): exact on a linear-Gaussian model, eq. (34) on the paper data."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesarm import NumericalError, Prior, fsbm_update
from bayesarm.model.model import compiled

from helpers import EQ34, MIRRORED, half_unit


def _linear_gaussian(seed=0, p=5, m=40):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(m, p))
    noise = 0.3
    y = a @ rng.normal(size=p) + noise * rng.normal(size=m)
    l0 = rng.normal(size=(p, p))
    prior = Prior(
        names=tuple(f"x{i}" for i in range(p)),
        mean=rng.normal(size=p),
        cov=l0 @ l0.T + p * np.eye(p),
    )

    def loglik(x):
        r = y - a @ x
        return -0.5 * jnp.sum(r * r) / noise**2

    grad_hess = jax.jit(lambda x: (jax.grad(loglik)(x), jax.hessian(loglik)(x)))
    precision = np.linalg.inv(prior.cov) + a.T @ a / noise**2
    cov = np.linalg.inv(precision)
    mean = cov @ (np.linalg.solve(prior.cov, prior.mean) + a.T @ y / noise**2)
    mle = np.linalg.lstsq(a, y, rcond=None)[0]
    return grad_hess, prior, mean, cov, mle


@pytest.mark.parametrize("where", ["mle", "elsewhere"])
def test_fsbm_is_exact_for_a_linear_gaussian_model(where):
    grad_hess, prior, mean, cov, mle = _linear_gaussian()
    point = mle if where == "mle" else mle + np.linspace(-2, 3, mle.size)
    post = fsbm_update(grad_hess, prior, point)
    np.testing.assert_allclose(post.cov, cov, rtol=1e-10, atol=0)
    np.testing.assert_allclose(post.mean, mean, rtol=1e-10, atol=1e-12)


def test_fsbm_refuses_an_expansion_at_a_minimum():
    prior = Prior(names=("x", "y"), mean=np.zeros(2), cov=np.eye(2))

    def grad_hess(x):
        return np.zeros(2), np.diag([-1.0, 5.0])  # curvature upwards in y: not a maximum

    with pytest.raises(NumericalError, match="not positive definite"):
        fsbm_update(grad_hess, prior, np.zeros(2))


def test_fsbm_refuses_non_finite_derivatives():
    prior = Prior(names=("x",), mean=np.zeros(1), cov=np.eye(1))
    with pytest.raises(NumericalError, match="not finite"):
        fsbm_update(lambda x: (np.zeros(1), np.full((1, 1), np.nan)), prior, np.zeros(1))


def test_fsbm_paper_likelihood_reproduces_eq34(cal_paper):
    post = cal_paper.fsbm
    sd = post.sd
    for i, name in enumerate(post.names):
        mean_ref, sd_ref = EQ34[name]
        # Every sd to the digits the paper prints.
        assert abs(sd[i] - sd_ref) <= half_unit(repr(sd_ref)), (name, sd[i])
        # Means: 3-4 significant digits (shared/REPRODUCTION.md); mirrored signs where expected.
        sign = -1.0 if name in MIRRORED else 1.0
        np.testing.assert_allclose(post.mean[i], sign * mean_ref, rtol=1.6e-3, err_msg=name)
    assert round(post.lam, 5) == EQ34["lambda"][0]
    gamma2, gamma3 = post.names.index("gamma2"), post.names.index("gamma3")
    assert round(post.corr[gamma2, gamma3], 3) == -0.559  # sec. 6.2.2
    lam = post.names.index("lambda")
    assert np.max(np.abs(post.corr[lam, :lam])) < 1e-3  # "zero" correlation with lambda


def test_fsbm_gaussian_likelihood_gives_its_own_posterior(cal_gaussian, cal_paper):
    post = cal_gaussian.fsbm
    assert round(post.lam, 3) == -6.484  # sigma' = 1.53 mm (shared/REPRODUCTION.md)
    assert round(np.exp(post.lam) * 1e3, 2) == 1.53
    # The paper variant halves the information about every parameter: at the two MLEs (same
    # deviations, sigma* larger by sqrt 2) its log-likelihood Hessian is exactly half.
    np.testing.assert_allclose(cal_paper.mle.deviation, cal_gaussian.mle.deviation, atol=1e-9)
    h = {}
    for cal in (cal_gaussian, cal_paper):
        h[cal.model.normalisation] = np.asarray(
            compiled(cal.model).grad_hessian(jnp.asarray(cal.mle.mean), cal.data)[1]
        )
    np.testing.assert_allclose(
        h["paper"], 0.5 * h["gaussian"], rtol=1e-6, atol=1e-6 * np.abs(h["gaussian"]).max()
    )


def test_marginal_correction_is_reml_for_one_kind_of_iid_errors(cal_gaussian):
    """With no prior on the kinematic parameters, the marginal expansion's noise level for the
    paper's lengths is REML's: exp(2 lambda) = S / (m - p), S the MLE's residual sum of squares,
    p = 8 (the correction is -1/2 log det(exp(-2 lambda) J^T J) = p lambda + const)."""
    from bayesarm.inference.fsbm import marginal_grad_hessian_fn

    cal = cal_gaussian
    model, data = cal.model, cal.data
    x = np.asarray(cal.mle.mean).copy()
    r = np.asarray(model.residuals(jnp.asarray(x), data)["lengths"][0])
    m, p = r.size, model.arm.num_free
    i = model.names.index("lambda")
    x[i] = 0.5 * np.log(np.sum(r**2) / (m - p))
    g, h = marginal_grad_hessian_fn(model)(jnp.asarray(x), data, jnp.zeros((p, p)))
    scale = 1.0 / np.sqrt(-float(h[i, i]))
    assert abs(float(g[i])) * scale < 1e-6  # a maximum of the adjusted log-likelihood in lambda
    # ... where the MLE's own lambda is not (it is low by 1/2 ln(m / (m - p))).
    g0, _ = marginal_grad_hessian_fn(model)(jnp.asarray(cal.mle.mean), data, jnp.zeros((p, p)))
    assert float(g0[i]) * scale > 0.1


@pytest.mark.parametrize(
    ("dataset", "error_model", "normalisation", "expected", "why"),
    [
        ("paper", None, "gaussian", "mle", "independent errors and many values"),
        ("paper", None, "paper", "mle", "normalisation"),
        ("paper", "seating", "gaussian", "marginal", "seating errors of lengths"),
        ("six-dof-tracker", None, "gaussian", "marginal", "120 points values for 15 parameters"),
    ],
)
def test_auto_expansion_is_marginal_for_correlated_errors_or_few_values(
    dataset, error_model, normalisation, expected, why
):
    import bayesarm
    from bayesarm.inference.expansion import choose_expansion

    ds = bayesarm.load_dataset(dataset)
    model = bayesarm.model_for(ds.with_error_model(error_model), normalisation)
    data = model.check_data(ds.measurements("calibration"))
    used, reason = choose_expansion(model, data)
    assert used == expected and why in reason


def test_auto_expansion_falls_back_to_the_mle_with_a_warning(paper, monkeypatch):
    import bayesarm
    from bayesarm.workflows import calibration

    real = calibration.fit_fsbm

    def failing(model, data, prior, *, mle=None, expansion="mle"):
        if expansion == "marginal":
            raise NumericalError("the adjusted log-likelihood's maximum was not found")
        return real(model, data, prior, mle=mle, expansion=expansion)

    monkeypatch.setattr(calibration, "fit_fsbm", failing)
    cal = bayesarm.calibrate(paper.with_error_model("seating"))
    assert cal.fsbm.engine == "fsbm"
    assert cal.fsbm.diagnostics["expansion"]["used"] == "mle"
    assert any("the marginal expansion (seating errors" in w for w in cal.warnings)
    with pytest.raises(NumericalError, match="maximum was not found"):  # asked for: no fallback
        bayesarm.calibrate(paper.with_error_model("seating"), expansion="marginal")
