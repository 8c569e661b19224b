"""One suite over every model: each engine on lengths, points, and lengths + points.

As jaxlie runs one group test over every group, these tests take the model as a parameter and
never ask which it is: the log-likelihood against an independent computation, simulation,
the starting point, regression (or its refusal), MLE, FSBM, Laplace, NUTS, predictions,
identifiability and the validation suite. Small problems: the paper's 3-joint arm, simulated
lengths (1.5 mm noise; or, under the seating error model, 1 mm per seating coordinate and
50 um per length) and tracker points (20 um) with a known truth.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from scipy.spatial.transform import Rotation

import bayesarm
from bayesarm import (
    DataError,
    Lengths,
    Model,
    NumericalError,
    PointData,
    Points,
    Seating,
    Term,
    _arviz,
    fit_fsbm,
    fit_laplace_map,
    fit_mle,
    fit_nuts,
    fit_pathfinder,
    fit_regression,
    fit_svi,
    make_prior,
    predict,
)
from bayesarm.analysis.agreement import psis_khat
from bayesarm.datasets.simulate import simulate_points
from bayesarm.inference.diagnostics import mcmc_diagnostics
from bayesarm.inference.draws import draws_file, load_draws
from bayesarm.inference.posterior_density import (
    posterior_log_densities_fn,
    posterior_log_density_fn,
)
from bayesarm.model.model import compiled
from bayesarm.model.priors import prior_settings_keys
from bayesarm.validation import Problem, validate

from helpers import NUTS_SHORT, reference_fk

MODELS = (
    "lengths",
    "points",
    "mixed",
    "seating",
    pytest.param("seating-mixed", marks=pytest.mark.slow),
)
BASE = np.r_[Rotation.from_euler("xyz", [10, -20, 135], degrees=True).as_rotvec(), 1.5, -0.7, 0.2]
#: Noise of the simulated measurements: the paper's lengths (its noise level, ~1.5 mm) and
#: tracker points at 20 um; per seating coordinate 1 mm and per length 50 um (seating model).
LENGTH_NOISE, POINT_NOISE = 1.5e-3, 20e-6
SEATING_NOISE, OWN_NOISE = 1e-3, 50e-6
POINT_PRIOR = dict(sigma_points_mm=0.02, sigma_points_halfrange_mm=0.01)


class Case:
    """A model of the paper's arm, its calibration and held-out data (simulated at the paper's
    own encoder pairs, so that the lengths model shares its compiled programs with the paper's),
    prior and truth."""

    def __init__(self, kind: str):
        paper = bayesarm.paper_dataset()
        self.kind = kind
        terms = {
            "lengths": (Term(Lengths()),),
            "points": (Term(Points()),),
            "mixed": (Term(Lengths()), Term(Points())),
            "seating": (Term(Lengths(), Seating()),),
            "seating-mixed": (Term(Lengths(), Seating()), Term(Points())),
        }
        self.model = Model(paper.arm, terms[kind])
        keys = self.model.keys
        declared = {**paper.prior_settings, **POINT_PRIOR}
        self.settings = {k: v for k, v in declared.items() if k in prior_settings_keys(self.model)}
        self.prior = make_prior(self.model, **self.settings)
        rng = np.random.default_rng(11)
        sd = self.prior.to_posterior().block("deviation").sd
        self.deviation = sd * rng.standard_normal(self.model.arm.num_free)
        noise = {"lambda": np.log(LENGTH_NOISE), "lambda_points": np.log(POINT_NOISE)}
        if kind.startswith("seating"):
            noise["lambda"] = np.log([OWN_NOISE, SEATING_NOISE])
        blocks = {"deviation": self.deviation, "base": BASE, **noise}
        self.truth = self.model.layout.join(
            {b.name: blocks[b.name] for b in self.model.layout.blocks}
        )
        self.data, self.held = {}, {}
        for split, store, seed in (("calibration", self.data, 1), ("verification", self.held, 2)):
            design = {"lengths": paper.lengths(split)}
            q, xyz = simulate_points(
                paper.arm, self.deviation, BASE, 40 if seed == 1 else 20, POINT_NOISE, seed=seed
            )
            design["points"] = PointData.from_arrays(q, xyz)
            design = self.model.check_data({k: design[k] for k in keys})
            sim = self.model.simulate(jax.random.PRNGKey(seed), jnp.asarray(self.truth), design)
            store.update(sim if "lengths" in keys else design)
            if "points" in keys:  # the points keep the independent 4x4-transform simulation
                store["points"] = design["points"]


@pytest.fixture(scope="module", params=MODELS)
def case(request):
    return Case(request.param)


@pytest.fixture(scope="module")
def fitted(case):
    mle = fit_mle(case.model, case.data)
    return mle, fit_fsbm(case.model, case.data, case.prior, mle=mle)


def _seating_moments(data, own_sd, seat_sd):
    """Every configuration's residual mean and covariance under seating errors, to second order
    (independently of bayesarm.model.seating): with ``x`` the configuration's seating errors
    (N(0, seat_sd^2 I)) stacked, a length's error is ``B_i x + x^T A_i x`` (``B_i`` the unit
    vectors with signs, ``A_i = S_i^T P_perp S_i / 2L``), whose mean is ``seat_sd^2 tr A_i`` and
    covariance ``seat_sd^2 B B^T + 2 seat_sd^4 tr(A_i A_j)`` (Gaussian quadratic forms); the
    residual is minus it, plus the per-length noise."""
    config, seats = np.asarray(data.config), np.c_[data.seat_a, data.seat_b]
    u, length = np.asarray(data.direction), np.asarray(data.seatings.length)  # certified
    out = {}
    for c in np.unique(config):
        rows = np.flatnonzero(config == c)
        ids = np.unique(seats[rows])
        b = np.zeros((rows.size, 3 * ids.size))
        quad = []
        for i, r in enumerate(rows):
            ia, ib = np.searchsorted(ids, seats[r])
            select = np.zeros((3, 3 * ids.size))
            select[:, 3 * ia : 3 * ia + 3] = np.eye(3)
            select[:, 3 * ib : 3 * ib + 3] = -np.eye(3)
            b[i] = u[r] @ select
            perp = np.eye(3) - np.outer(u[r], u[r])
            quad.append(select.T @ perp @ select / (2 * length[r]))
        mean = -(seat_sd**2) * np.array([np.trace(a) for a in quad])
        second = np.array([[2 * np.trace(ai @ aj) for aj in quad] for ai in quad])
        cov = seat_sd**2 * b @ b.T + seat_sd**4 * second + own_sd**2 * np.eye(rows.size)
        out[c] = (rows, mean, cov)
    return out


def test_log_likelihood_is_the_normal_density_of_the_residuals(case):
    """Against residuals from the independent 4x4-transform kinematics (pytransform3d), and for
    seating errors a dense normal density per configuration."""
    x = case.truth + 1e-4 * np.random.default_rng(3).standard_normal(case.model.num_params)
    params = case.model.split(x)
    table = np.asarray(case.model.arm.table(params["deviation"]))
    expected = 0.0
    for key, data in case.data.items():
        term = case.model.term(key)
        if key == "lengths":
            a = np.array([reference_fk(table, q)[:3, 3] for q in np.asarray(data.angles_a)])
            b = np.array([reference_fk(table, q)[:3, 3] for q in np.asarray(data.angles_b)])
            resid = np.asarray(data.length) - np.linalg.norm(a - b, axis=1)
            sd = np.exp(params["lambda"][0])
        else:
            p = np.array([reference_fk(table, q)[:3, 3] for q in np.asarray(data.angles)])
            rot = Rotation.from_rotvec(params["base"][:3]).as_matrix()
            resid = np.asarray(data.xyz) - (p @ rot.T + params["base"][3:])
            sd = np.exp(params["lambda_points"][0])
        if term.error_model == "seating":
            own = np.hypot(term.noise_model.floor_mm * 1e-3, np.exp(params["lambda"][0]))
            moments = _seating_moments(data, own, np.exp(params["lambda"][1]))
            for rows, mean, cov in moments.values():
                expected += scipy.stats.multivariate_normal(mean, cov).logpdf(resid[rows])
        else:
            expected += scipy.stats.norm.logpdf(resid, scale=sd).sum()
    got = float(compiled(case.model).log_likelihood(jnp.asarray(x), case.data))
    assert got == pytest.approx(expected, rel=1e-10)


def test_simulation_draws_each_kind_at_its_noise(case):
    """Residuals of simulated data at the truth, whitened by the error model, are standard
    normal (the seating model simulates exactly, the whitening is linearised: the difference is
    second order, ~ sigma_p / L ~ 1e-3 here)."""
    sim = case.model.simulate(jax.random.PRNGKey(0), jnp.asarray(case.truth), case.data)
    white = case.model.whitened_residuals(jnp.asarray(case.truth), sim)
    for term in case.model.terms:
        r = np.concatenate([np.asarray(v) for v in white[term.key]])
        r = r[r != 0.0]  # padding
        # The sample sd of n normal values lies within 4 of its standard errors 1 / sqrt(2n).
        assert np.std(r) == pytest.approx(1.0, rel=4 / np.sqrt(2 * r.size))
        assert abs(np.mean(r)) < 4 / np.sqrt(r.size)


def test_initial_point_places_the_instrument_and_profiles_the_noise(case):
    x0 = case.model.initial_point(case.data)
    blocks = case.model.split(x0)
    assert np.all(blocks["deviation"] == 0)
    if "base" in blocks:  # Kabsch on the nominal arm: within the nominal arm's error (mm)
        np.testing.assert_allclose(blocks["base"][3:], BASE[3:], atol=0.02)
    # Every noise level at its maximum given the rest: a zero gradient (scaled by curvature).
    g, h = compiled(case.model).grad_hessian(jnp.asarray(x0), case.data)
    noise = case.model.layout.kind_indices("noise")
    g, h = np.asarray(g)[noise], np.asarray(h)[np.ix_(noise, noise)]
    assert np.linalg.eigvalsh(-h)[0] > 0
    assert np.max(np.abs(g / np.sqrt(-np.diag(h)))) < 1e-6


def test_regression_or_a_clear_refusal(case):
    if not case.model.closed_form_profile:
        with pytest.raises(DataError, match="regression needs one kind of measurement"):
            fit_regression(case.model, case.data)
        return
    reg = fit_regression(case.model, case.data)
    moving = case.model.layout.kind_indices("kinematic", "placement")
    assert reg.diagnostics["jacobian_rank"] == len(moving)
    # The least-squares solution is the MLE's non-noise part (eq. (B2)).
    mle = fit_mle(case.model, case.data, init=reg)
    np.testing.assert_allclose(reg.mean[moving], mle.mean[moving], rtol=0, atol=1e-10)


def test_mle_is_a_maximum(case, fitted):
    mle, _ = fitted
    _, h = compiled(case.model).grad_hessian(jnp.asarray(mle.mean), case.data)
    assert mle.diagnostics["scaled_gradient_max"] < 1e-6
    assert np.linalg.eigvalsh(-np.asarray(h))[0] > 0
    assert mle.cov is not None and mle.diagnostics["information"] == "positive definite"
    z = (mle.mean - case.truth) / mle.sd
    assert np.max(np.abs(z)) < 4.5, dict(zip(mle.names, z.round(2), strict=True))


def test_fsbm_recovers_the_truth(case, fitted):
    _, fsbm = fitted
    assert fsbm.names == case.model.names and fsbm.layout == case.model.layout
    z = (fsbm.mean - case.truth) / fsbm.sd
    assert np.max(np.abs(z)) < 4.5, dict(zip(fsbm.names, z.round(2), strict=True))


@pytest.mark.slow  # every case: the default tier keeps the cheaper engines
def test_marginal_expansion_accounts_for_the_fitted_parameters(case, fitted):
    """fsbm-marginal: the noise levels rise by about 1/2 ln(n / (n - p)) over the MLE's (REML's
    correction; exactly so for a flat prior), the kinematic parameters barely move."""
    from bayesarm.inference.fsbm import (
        kinematic_prior_precision,
        marginal_grad_hessian_fn,
        marginal_log_likelihood,
    )

    mle, fsbm = fitted
    marg = fit_fsbm(case.model, case.data, case.prior, mle=mle, expansion="marginal")
    assert marg.engine == "fsbm-marginal"
    x_star = np.asarray(marg.diagnostics["expansion_point"])
    kin = case.model.layout.kind_indices("kinematic", "placement")
    assert np.max(np.abs((marg.mean[kin] - fsbm.mean[kin]) / fsbm.sd[kin])) < 0.2
    if case.model.closed_form_profile:
        (term,) = case.model.terms
        n, p = term.kind.num_values(case.data[term.key]), len(case.model.reads(term))
        lift = x_star[case.model.names.index(term.noise)] - mle.value(term.noise)
        assert lift == pytest.approx(0.5 * np.log(n / (n - p)), rel=0.3)
    # Its derivatives: the log-likelihood's in theta, the correction's added in the noise block
    # (central differences of the value).
    precision = jnp.asarray(kinematic_prior_precision(case.model, case.prior))
    g, _ = marginal_grad_hessian_fn(case.model)(jnp.asarray(x_star), case.data, precision)
    g_ll, _ = compiled(case.model).grad_hessian(jnp.asarray(x_star), case.data)
    np.testing.assert_allclose(np.asarray(g)[kin], np.asarray(g_ll)[kin], rtol=1e-9, atol=1e-6)
    for i in case.model.layout.kind_indices("noise"):
        step = np.zeros_like(x_star)
        step[i] = 1e-5
        up, down = (
            float(marginal_log_likelihood(case.model, x_star + s, case.data, precision))
            for s in (step, -step)
        )
        assert float(g[i]) == pytest.approx((up - down) / 2e-5, rel=1e-5, abs=1e-4)


@pytest.mark.slow_for("points", "mixed", "seating")
def test_laplace_is_the_posterior_mode(case, fitted):
    _, fsbm = fitted
    lap = fit_laplace_map(case.model, case.data, case.prior, init=fsbm)
    g, _ = compiled(case.model).grad_hessian(jnp.asarray(lap.mean), case.data)
    grad_post = np.asarray(g) - case.prior.precision @ (lap.mean - case.prior.mean)
    assert np.max(np.abs(grad_post * lap.sd)) < 1e-6
    # Near FSBM's result: a fraction of a posterior sd (most for the noise levels).
    assert np.max(np.abs((lap.mean - fsbm.mean) / fsbm.sd)) < 1.0


@pytest.fixture(scope="module")
def nuts_run(case, fitted):
    # seating-mixed (slow tier): 2 x 150 draws gave R-hat 1.068 in the slow run of 2026-12-17,
    # once FSBM (which NUTS starts at and whitens by) moved its floored noise levels to their
    # conditional mode; twice the draws there
    options = NUTS_SHORT if case.kind != "seating-mixed" else {**NUTS_SHORT, "num_samples": 300}
    return fit_nuts(
        jax.random.PRNGKey(1), case.model, case.data, case.prior, fsbm=fitted[1], **options
    )


@pytest.mark.slow  # every case: the default tier keeps the cheaper engines
def test_nuts_samples_the_posterior_fsbm_approximates(case, fitted, nuts_run):
    _, fsbm = fitted
    run = nuts_run
    diag = mcmc_diagnostics(run)
    assert diag["divergences"] == 0 and diag["rhat_max"] < 1.05
    assert run.layout == case.model.layout
    kin = case.model.layout.kind_indices("kinematic", "placement")
    z = (fsbm.mean[kin] - run.mean[kin]) / run.sd[kin]
    assert np.max(np.abs(z)) < 0.5, z
    assert np.all(np.abs(fsbm.sd[kin] / run.sd[kin] - 1) < 0.3)
    # FSBM as an importance proposal for the same posterior (what `compare` reports): its
    # covariance spans many orders of magnitude (um and rad), which k-hat must survive.
    density = posterior_log_density_fn(case.model, case.prior)
    khat = psis_khat(jax.random.PRNGKey(2), lambda x: density(x, case.data), fsbm, num_draws=500)
    assert np.isfinite(khat) and khat < 1.0


def _importance_moments(case, gaussian, num_draws=20000):
    """The exact posterior's mean and sds by self-normalised importance sampling from
    ``gaussian`` (an oracle independent of SVI and NUTS; reliable where k-hat is small)."""
    density = posterior_log_density_fn(case.model, case.prior)
    chol = np.linalg.cholesky(gaussian.cov)
    e = np.random.default_rng(5).standard_normal((num_draws, case.model.num_params))
    xs = gaussian.mean + e @ chol.T
    log_w = np.asarray(jax.jit(jax.vmap(lambda x: density(x, case.data)))(jnp.asarray(xs)))
    w = np.exp(log_w + 0.5 * np.sum(e * e, axis=1) - np.max(log_w + 0.5 * np.sum(e * e, axis=1)))
    w /= w.sum()
    mean = w @ xs
    return mean, np.sqrt(w @ (xs - mean) ** 2)


@pytest.mark.slow_for("points", "mixed", "seating")
def test_svi_is_the_gaussian_of_the_exact_posterior(case, request):
    """SVI from FSBM's Gaussian: converged by its own stationarity check, accepted by its k-hat,
    and its moments the exact posterior's (importance-sampled from FSBM's Gaussian). SVI never
    asks which model it fits: the lengths (default tier) and the points (slow) stand for all
    (tests/datasets/test_point_datasets.py compares it with NUTS on tracker points)."""
    if case.kind not in ("lengths", "points"):
        pytest.skip("SVI is model-blind: the lengths and points cases stand for every model")
    _, fsbm = request.getfixturevalue("fitted")  # not fitted for the cases skipped
    svi = fit_svi(jax.random.PRNGKey(3), case.model, case.data, case.prior, init=fsbm)
    d = svi.diagnostics
    assert svi.engine == "svi" and svi.layout == case.model.layout
    assert d["elbo"].shape == (d["num_steps"],) and abs(d["elbo_drift"]) < 3 * d["elbo_noise"]
    assert d["mean_offset_sd"] < 0.1 and d["scale_offset"] < 0.1
    assert d["psis_khat"] < 0.5, d["psis_khat"]
    mean, sd = _importance_moments(case, fsbm)
    np.testing.assert_array_less(np.abs(svi.mean - mean) / sd, 0.15)
    np.testing.assert_array_less(np.abs(svi.sd / sd - 1), 0.1)


@pytest.mark.slow_for("points", "mixed", "seating")
def test_a_flow_fits_the_exact_posterior_and_scores_itself_by_its_own_density(case, request):
    """The normalising flow from FSBM's Gaussian: its ELBO settled, its k-hat (over its own
    draws, by its own density) accepted, and the moments of its draws the exact posterior's
    (importance-sampled from FSBM's Gaussian). Model-blind as SVI: lengths and points stand for
    all."""
    if case.kind not in ("lengths", "points"):
        pytest.skip("the flow is model-blind: the lengths and points cases stand for every model")
    _, fsbm = request.getfixturevalue("fitted")
    flow = bayesarm.fit_flow(jax.random.PRNGKey(3), case.model, case.data, case.prior, init=fsbm)
    d = flow.diagnostics
    assert flow.engine == "flow" and flow.layout == case.model.layout
    assert flow.draws.shape == (1, 4000, case.model.num_params) and flow.cov is not None
    assert d["elbo"].shape == (d["num_steps"],) and abs(d["elbo_drift"]) < 3 * d["elbo_noise"]
    assert d["psis_khat"] < 0.5, d["psis_khat"]
    mean, sd = _importance_moments(case, fsbm)
    np.testing.assert_array_less(np.abs(flow.mean - mean) / sd, 0.15)
    np.testing.assert_array_less(np.abs(flow.sd / sd - 1), 0.1)


@pytest.mark.slow_for("points", "mixed", "seating")
def test_pathfinder_finds_a_gaussian_and_reports_its_khat_honestly(case, request):
    """Pathfinder's paths started 2 sds about FSBM's mean: converged well inside ``maxiter``,
    the paths' best ELBOs within a nat, and its k-hat the exact posterior's against its
    Gaussian (as ``compare`` computes it, another seed). On the lengths its Gaussian is
    accepted and its moments are the exact posterior's (the importance-sampled oracle) to a
    fraction of an sd; on the points (few values per parameter) its L-BFGS curvature
    under-states the noise level's sd and k-hat is at the limit (0.73 measured): reported,
    not asserted accurate (docs/compare.md). Model-blind as SVI: the lengths (default tier)
    and the points (slow) stand for all."""
    if case.kind not in ("lengths", "points"):
        pytest.skip("Pathfinder is model-blind: the lengths and points cases stand for all")
    _, fsbm = request.getfixturevalue("fitted")
    found = fit_pathfinder(jax.random.PRNGKey(3), case.model, case.data, case.prior, init=fsbm)
    d = found.diagnostics
    assert found.engine == "pathfinder" and found.layout == case.model.layout
    assert len(d["elbo"]) == len(d["iterations"]) == d["num_paths"] == 4
    assert d["paths_at_maxiter"] == 0 and 2 <= min(d["iterations"]), d["iterations"]
    assert d["elbo_spread"] < 1.0 and np.isfinite(d["psis_khat"]), d
    densities = posterior_log_densities_fn(case.model, case.prior)
    again = psis_khat(
        jax.random.PRNGKey(9), lambda xs: densities(xs, case.data), found, over_draws=True
    )
    assert abs(again - d["psis_khat"]) < 0.2, (again, d["psis_khat"])
    if case.kind == "points":
        return
    assert d["psis_khat"] < 0.7, d
    mean, sd = _importance_moments(case, fsbm)
    np.testing.assert_array_less(np.abs(found.mean - mean) / sd, 0.3)
    np.testing.assert_array_less(np.abs(found.sd / sd - 1), 0.2)


def test_svi_that_has_not_converged_is_refused():
    """Started 4 sds off with a small step: far from stationary at the end, a NumericalError
    (the decaying step has flattened its ELBO trace: the check does not read the trace). One
    model: the check does not ask which."""
    case = Case("lengths")
    fsbm = fit_fsbm(case.model, case.data, case.prior, mle=fit_mle(case.model, case.data))
    off = dataclasses.replace(fsbm, mean=fsbm.mean + 4 * fsbm.sd)
    with pytest.raises(
        NumericalError, match="SVI did not converge in 100 steps: its Gaussian's mean lies"
    ):
        fit_svi(
            jax.random.PRNGKey(3), case.model, case.data, case.prior, init=off,
            num_steps=100, learning_rate=0.01,
        )  # fmt: skip


@pytest.mark.slow  # every case: the default tier keeps the cheaper engines
def test_draws_file_holds_the_posterior_and_the_pointwise_log_likelihood(case, nuts_run, tmp_path):
    """posterior.nc: an InferenceData file ArviZ reads, read back by load_draws as it was."""
    path = tmp_path / "posterior.nc"
    path.write_bytes(draws_file(nuts_run, model=case.model, data=case.data, prior=case.prior))
    back = load_draws(path)
    assert back.names == nuts_run.names and back.layout == case.model.layout
    np.testing.assert_array_equal(back.draws, nuts_run.draws)
    for name, values in nuts_run.diagnostics["sample_stats"].items():
        np.testing.assert_array_equal(back.diagnostics["sample_stats"][name], values)
    idata = _arviz.read_netcdf(path)
    assert {"posterior", "sample_stats", "log_likelihood", "observed_data", "prior"} <= set(
        _arviz.group_names(idata)
    )
    stats = _arviz.group(idata, "sample_stats")
    assert {"diverging", "tree_depth", "energy", "step_size"} <= set(stats.data_vars)
    pointwise = _arviz.group(idata, "log_likelihood")
    observed = _arviz.group(idata, "observed_data")
    total = 0.0
    for term in case.model.terms:
        own = term.pointwise_units(case.data[term.key])
        units, ids = own or (term.kind.dim, term.kind.ids(case.data[term.key]))
        name = term.key if own is None else f"{term.key}_{units}"
        values = pointwise[name].isel(chain=1, draw=7)
        assert values.dims[0] == units
        assert values.shape[0] == len(ids)
        assert len(set(values[units].values.tolist())) == values.shape[0]  # unique ids
        total += float(values.sum())
        flat = term.kind.flat(term.kind.observed(case.data[term.key]))
        np.testing.assert_array_equal(observed[term.key].values, flat)
    x = jnp.asarray(nuts_run.draws[1, 7])
    assert total == pytest.approx(
        float(compiled(case.model).log_likelihood(x, case.data)), rel=1e-12
    )
    prior_draws = _arviz.group(idata, "prior")
    for i, name in enumerate(case.prior.names):
        sd = np.sqrt(case.prior.cov[i, i])
        mean = float(prior_draws[name].mean())
        assert abs(mean - case.prior.mean[i]) < 5 * sd / np.sqrt(prior_draws[name].size)


def test_predictions_of_held_out_measurements_hold(case, fitted):
    _, fsbm = fitted
    preds = predict(case.model, fsbm, case.held)
    assert set(preds) == set(case.model.keys)
    for key, pred in preds.items():
        term = case.model.term(key)
        assert pred.mean.shape[1:] == (() if len(term.kind.components) == 1 else (3,))
        assert pred.coverage() > 0.85, key  # +-2 sd: 95.4 % expected
    # Draws from the Gaussian give the same moments within Monte Carlo error.
    rng = np.random.default_rng(4)
    draws = rng.multivariate_normal(fsbm.mean, fsbm.cov, size=(2, 2000))
    sampled = bayesarm.Posterior(
        fsbm.names, draws.mean(axis=(0, 1)), draws=draws, layout=fsbm.layout
    )
    for key, pred in predict(case.model, sampled, case.held).items():
        np.testing.assert_allclose(pred.s3, preds[key].s3, rtol=5 * np.sqrt(2 / 4000))


def _head(data, n):
    """The first ``n`` measurements (a design's derived structure dropped, to be rebuilt)."""
    if getattr(data, "seatings", None) is not None:
        data = data._replace(seatings=None)
    return jax.tree_util.tree_map(lambda a: a[:n], data)


@pytest.mark.slow_for("points", "mixed", "seating")
def test_predictive_covariance_of_new_measurements(case, fitted):
    """The full first-order covariance: its diagonal is eq. (27)'s sd^2, and its parameter part
    is the covariance of the predictions over draws from the Gaussian (Monte Carlo)."""
    from bayesarm.analysis.prediction import predictive_covariance

    _, fsbm = fitted
    held = case.model.check_data({k: _head(v, 12) for k, v in case.held.items()})
    cov = predictive_covariance(case.model, jnp.asarray(fsbm.mean), jnp.asarray(fsbm.cov), held)
    preds = predict(case.model, fsbm, held)
    draws = np.random.default_rng(6).multivariate_normal(fsbm.mean, fsbm.cov, size=4000)
    values = jax.vmap(lambda x: case.model.predict(x, held))(jnp.asarray(draws))
    for key, (c, mean) in cov.items():
        c = np.asarray(c)
        sd = preds[key].sd.T.ravel() if preds[key].sd.ndim == 2 else preds[key].sd
        np.testing.assert_allclose(np.sqrt(np.diag(c)), sd, rtol=1e-10)
        np.testing.assert_allclose(np.asarray(mean), np.ravel(preds[key].mean.T), rtol=1e-12)
        sampled = np.cov(np.concatenate([np.asarray(v) for v in values[key]], axis=1), rowvar=False)
        noise = np.asarray(case.model.noise_covariance(jnp.asarray(fsbm.mean), held)[key])
        np.testing.assert_allclose(np.sqrt(np.diag(noise)), np.ravel(preds[key].s1.T), rtol=1e-12)
        arm = c - noise - np.diag(np.ravel(preds[key].s2.T))  # J Sigma J^T
        scale = np.sqrt(np.outer(np.diag(arm), np.diag(arm)))
        # Sample covariances of 4000 draws: correlation errors ~ 1 / sqrt(4000) = 0.016.
        np.testing.assert_allclose(sampled / scale, arm / scale, atol=0.08)


def test_every_parameter_is_identifiable(case):
    from bayesarm.analysis.identifiability import _jacobian_fn

    x0 = case.model.initial_point(case.data)
    jac = np.asarray(_jacobian_fn(case.model)(jnp.asarray(x0), case.data))
    assert np.linalg.matrix_rank(jac) == jac.shape[1]


@pytest.mark.slow  # every case: the default tier keeps the cheaper engines
def test_validation_runs_on_every_model(case):
    # A placement's prior about the design's placement (as problem_from_dataset makes it).
    placed = {"base_mean": BASE, "base_rotation_sd_rad": 0.05, "base_translation_sd_m": 0.05}
    settings = {**case.settings, **(placed if "points" in case.model.keys else {})}
    prior = make_prior(case.model, **settings)
    problem = Problem(case.kind, case.model, case.data, case.held, prior)
    run = validate(
        problem,
        engines=("fsbm", "fsbm-marginal"),
        num_simulations=16,  # 24 until 2026-12-23: the slow tier's share of CI's 90 minutes
        num_khat_simulations=0,
        num_rank_draws=19,
    )
    for engine in ("fsbm", "fsbm-marginal"):
        s = run.summary["engines"][engine]
        assert s["num_failed"] == 0
        assert set(s["coverage"]) == {"parameters", *case.model.keys, "per_parameter"}
        for key in case.model.keys:
            c = s["coverage"][key]["0.95"]
            assert c["lo"] <= 0.95 <= c["hi"], (engine, key, c)


def test_too_few_measurements_are_refused_before_any_fit(case):
    """Fewer values than fitted parameters (or than a placement's own): one clear DataError
    from every fit from data alone, not a failure inside the optimiser."""
    few = {k: _head(d, 2) for k, d in case.data.items()}
    for fit in (fit_mle, fit_regression):
        if fit is fit_regression and not case.model.closed_form_profile:
            continue
        with pytest.raises(DataError, match=r"fitted parameters|its placement"):
            fit(case.model, few)
    with pytest.raises(DataError, match=r"design: .*(fitted parameters|its placement)"):
        Problem(case.kind, case.model, few, case.held, case.prior)
    if "points" in case.model.keys and "lengths" in case.model.keys:
        # Enough values in all, but two points cannot fix the base and leave residuals.
        two_points = {**case.data, "points": few["points"]}
        with pytest.raises(DataError, match=r"6 coordinate values cannot fix the 6 parameters"):
            fit_mle(case.model, two_points)
