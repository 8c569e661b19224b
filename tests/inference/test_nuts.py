"""NUTS on a known posterior, its diagnostics, and the comparison metrics."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesarm import NumericalError, Posterior, Prior, fsbm_update
from bayesarm.analysis.agreement import agreement, gaussian_metrics, psis_khat
from bayesarm.inference.diagnostics import mcmc_diagnostics
from bayesarm.inference.nuts import sample_nuts

P = 4
NAMES = ("x0", "x1", "x2", "lambda")


@pytest.fixture(scope="module")
def linear_gaussian():
    """y = A x + noise: the exact posterior is Gaussian, so FSBM is exact (shown in test_fsbm)."""
    rng = np.random.default_rng(11)
    a = rng.normal(size=(30, P))
    y = a @ rng.normal(size=P) + 0.5 * rng.normal(size=30)
    prior = Prior(names=NAMES, mean=np.zeros(P), cov=np.diag([4.0, 1.0, 9.0, 2.0]))
    prior_prec = np.linalg.inv(prior.cov)

    def log_density(x, data):
        r = data - jnp.asarray(a) @ x
        return -0.5 * jnp.sum(r * r) / 0.25 - 0.5 * x @ jnp.asarray(prior_prec) @ x

    cov = np.linalg.inv(prior_prec + a.T @ a / 0.25)
    mean = cov @ (a.T @ y / 0.25)
    exact = Posterior(names=NAMES, mean=mean, cov=cov, engine="exact")

    def grad_hess(x):
        def loglik(v):
            r = jnp.asarray(y) - jnp.asarray(a) @ v
            return -0.5 * jnp.sum(r * r) / 0.25

        return jax.grad(loglik)(x), jax.hessian(loglik)(x)

    fsbm = fsbm_update(grad_hess, prior, np.zeros(P))
    # Whiten by the prior, deliberately not by the answer: NUTS must find the posterior itself.
    draws = sample_nuts(
        jax.random.PRNGKey(0),
        log_density,
        jnp.asarray(y),
        NAMES,
        shift=prior.mean,
        chol=np.linalg.cholesky(prior.cov),
        num_chains=4,
        num_warmup=500,
        num_samples=1000,
    )
    return {
        "exact": exact,
        "fsbm": fsbm,
        "nuts": draws,
        "log_density": log_density,
        "data": jnp.asarray(y),
    }


def test_nuts_recovers_known_posterior_within_monte_carlo_error(linear_gaussian):
    exact, nuts = linear_gaussian["exact"], linear_gaussian["nuts"]
    diag = mcmc_diagnostics(nuts)
    assert diag["trustworthy"], diag["problems"]
    assert diag["divergences"] == 0
    for i, name in enumerate(NAMES):
        # 4 MCSE: a two-sided 6e-5 chance per quantity if the sampler is right.
        assert abs(nuts.mean[i] - exact.mean[i]) < 4 * diag["mcse_mean"][name], name
        assert abs(nuts.sd[i] - exact.sd[i]) < 4 * diag["mcse_sd"][name], name
    np.testing.assert_allclose(linear_gaussian["fsbm"].cov, exact.cov, rtol=1e-10)


def test_metrics_pass_the_right_gaussian_and_flag_wrong_ones(linear_gaussian):
    exact, nuts = linear_gaussian["exact"], linear_gaussian["nuts"]

    def density(x):
        return linear_gaussian["log_density"](x, linear_gaussian["data"])

    def judged(gaussian):
        m = gaussian_metrics(gaussian, nuts)
        m["psis_khat"] = psis_khat(jax.random.PRNGKey(3), density, gaussian, num_draws=16000)
        return m, agreement(m)["agrees"]

    m, ok = judged(exact)
    assert all(ok["z_error"].values()) and all(ok["sd_ratio"].values()), m
    assert ok["corr_diff_max"] and ok["psis_khat"], m
    assert m["w2"] < 0.1 and m["kl"] < 0.01

    shifted = Posterior(
        names=NAMES,
        mean=exact.mean + np.array([0, 1.0, 0, 0]) * exact.sd,
        cov=exact.cov,
        engine="shifted",
    )
    m, ok = judged(shifted)
    assert not ok["z_error"]["x1"] and ok["z_error"]["x0"]
    assert m["z_error"]["x1"] == pytest.approx(1.0, abs=0.1)

    # Half the sds: for a proposal with variance ratio r the weights p/q have a Pareto tail
    # with k = 1 - r = 0.75 (r = 0.5 would give k = 0.5, the "good" boundary); 16000 draws
    # give 0.759 (ArviZ 0.x) and 0.763 (1.x); 4000 gave 0.701 and 0.695, too close to call.
    shrunk = Posterior(names=NAMES, mean=exact.mean, cov=0.25 * exact.cov, engine="shrunk")
    m, ok = judged(shrunk)
    assert not any(ok["sd_ratio"].values())
    assert m["psis_khat"] > 0.7 and not ok["psis_khat"]
    assert all(v == pytest.approx(0.5, rel=0.05) for v in m["sd_ratio"].values())


def _sample_2d(log_density, *, seed, **options):
    """NUTS on a 2-parameter density, unwhitened, started at the origin."""
    return sample_nuts(
        jax.random.PRNGKey(seed),
        log_density,
        None,
        ("v", "z"),
        shift=np.zeros(2),
        chol=np.eye(2),
        **options,
    )


def test_nan_log_density_is_an_error():
    def log_density(x, data):
        return jnp.sum(x) * jnp.nan

    with pytest.raises(NumericalError, match="log density is nan at the starting point"):
        _sample_2d(log_density, seed=0, num_chains=1, num_warmup=10, num_samples=10)


def test_divergences_make_a_run_untrustworthy():
    """Neal's funnel: NUTS diverges in the neck; the diagnostics must say so in words."""

    def funnel(x, data):
        v, z = x[0], x[1]
        return -0.5 * v**2 / 9.0 - 0.5 * z**2 * jnp.exp(-v) - 0.5 * v

    run = _sample_2d(funnel, seed=1, num_chains=2, num_warmup=200, num_samples=500)
    diag = mcmc_diagnostics(run)
    assert diag["divergences"] > 0
    assert not diag["trustworthy"]
    assert any("divergent transitions" in p for p in diag["problems"])


def test_disagreeing_chains_fail_rhat():
    rng = np.random.default_rng(2)
    draws = rng.normal(size=(4, 500, 2))
    draws[0] += 3.0
    run = Posterior(
        names=("a", "lambda"), mean=draws.reshape(-1, 2).mean(0), draws=draws, engine="nuts"
    )
    diag = mcmc_diagnostics(run)
    assert not diag["trustworthy"]
    assert any(p.startswith("R-hat") and "chains disagree" in p for p in diag["problems"])
    assert diag["divergences"] is None  # no sampler statistics given


def test_a_single_chain_is_never_trustworthy(linear_gaussian):
    one = linear_gaussian["nuts"]
    single = Posterior(
        names=one.names,
        mean=one.mean,
        draws=one.draws[:1],
        engine="nuts",
        diagnostics={
            "sample_stats": {k: v[:1] for k, v in one.diagnostics["sample_stats"].items()}
        },
    )
    diag = mcmc_diagnostics(single)
    assert not diag["trustworthy"] and any("one chain" in p for p in diag["problems"])
