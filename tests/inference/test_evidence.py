"""Bridge sampling against normalising constants known in closed form: a Gaussian and a
two-component mixture (not Gaussian: the proposal is), its error against the spread of
repeated estimates, and its refusals."""

import jax
import numpy as np
import pytest
import scipy.stats

from bayesarm import DataError, NumericalError
from bayesarm.inference.evidence import bridge_sampling

CONSTANT = 7.3  # log of the normalising constant the estimates must find
MEAN_A, MEAN_B = np.array([0.0, 0.0, 0.0]), np.array([1.5, -1.0, 0.5])
COV_A = np.array([[1.0, 0.3, 0.0], [0.3, 0.5, 0.1], [0.0, 0.1, 2.0]])
COV_B = np.diag([0.3, 0.8, 0.4])
WEIGHT_A = 0.35


def _mixture_log_density(xs):
    a = scipy.stats.multivariate_normal(MEAN_A, COV_A).logpdf(xs) + np.log(WEIGHT_A)
    b = scipy.stats.multivariate_normal(MEAN_B, COV_B).logpdf(xs) + np.log(1 - WEIGHT_A)
    return CONSTANT + np.logaddexp(a, b)


def _mixture_draws(seed, chains=4, num=1000):
    rng = np.random.default_rng(seed)
    n = chains * num
    first = rng.random(n) < WEIGHT_A
    a = rng.multivariate_normal(MEAN_A, COV_A, n)
    b = rng.multivariate_normal(MEAN_B, COV_B, n)
    return np.where(first[:, None], a, b).reshape(chains, num, 3)


def test_a_gaussian_target_is_found_to_its_error():
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(MEAN_A, COV_A, 4000).reshape(4, 1000, 3)
    out = bridge_sampling(
        jax.random.PRNGKey(0),
        lambda xs: CONSTANT + scipy.stats.multivariate_normal(MEAN_A, COV_A).logpdf(xs),
        draws,
    )
    assert out["se"] < 0.01 and abs(out["log_evidence"] - CONSTANT) < 4 * out["se"], out
    assert out["num_posterior"] == out["num_proposal"] == 2000 and out["iterations"] < 50


def _repeated(repeat: int, num_seeds: int = 40):
    """The estimates and reported errors of ``num_seeds`` independent runs, each chain's draws
    repeated ``repeat`` times (an ESS ``1 / repeat`` of the count, the count unchanged)."""
    estimates, errors = [], []
    for seed in range(num_seeds):
        draws = np.repeat(_mixture_draws(seed, 4, 1000 // repeat), repeat, axis=1)
        out = bridge_sampling(jax.random.PRNGKey(seed), _mixture_log_density, draws)
        estimates.append(out["log_evidence"])
        errors.append(out["se"])
    return np.array(estimates), np.array(errors), out


@pytest.mark.parametrize("repeat", [1, 10])
def test_a_mixture_is_found_and_its_error_is_the_spread_of_repeated_estimates(repeat):
    """The proposal (one Gaussian) is not the target's shape: the estimate is still the
    constant, and the reported se is what repeating the whole estimate shows, with independent
    draws and with autocorrelated ones (MCMC's: their error counts their effective size)."""
    estimates, errors, last = _repeated(repeat)
    spread, reported = estimates.std(ddof=1), errors.mean()
    assert abs(estimates.mean() - CONSTANT) < 4 * spread / np.sqrt(estimates.size)
    assert 0.6 < spread / reported < 1.6, (spread, reported)
    assert 0.005 < reported < 0.1  # a real error: the shapes differ
    if repeat > 1:
        assert last["ess_posterior"] < 2.0 / repeat * last["num_posterior"]
        assert reported > 1.2 * _repeated(1, 10)[1].mean()  # more than the independent draws'


def test_bad_draws_and_densities_are_refused():
    key = jax.random.PRNGKey(0)
    with pytest.raises(DataError, match=r"\(chains, draws >= 20, parameters\)"):
        bridge_sampling(key, _mixture_log_density, np.zeros((100, 3)))
    with pytest.raises(DataError, match="must be finite"):
        bridge_sampling(key, _mixture_log_density, np.full((2, 50, 3), np.nan))
    with pytest.raises(NumericalError, match="singular"):
        bridge_sampling(key, _mixture_log_density, np.zeros((2, 50, 3)))
    with pytest.raises(NumericalError, match="not finite"):
        bridge_sampling(key, lambda xs: np.full(len(xs), -np.inf), _mixture_draws(0, 2, 50))
