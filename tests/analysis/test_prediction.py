"""Bounds (eqs. (21)-(27)) and coverage: Table V (rho = 0), engine-agnostic prediction."""

import math

import numpy as np
import pytest

from bayesarm import (
    DataError,
    LengthData,
    Posterior,
    calibrate,
    fit_fsbm,
    fit_mle,
    k_for_level,
    make_prior,
    model_for,
    predict,
)

from helpers import length_model, reference_fk, simulate_lengths, six_joint_arm


def test_paper_likelihood_reproduces_table_v_rho0(cal_paper):
    pri, pos = cal_paper.predictions["prior"]["lengths"], cal_paper.predictions["fsbm"]["lengths"]
    for split in ("calibration", "verification"):
        s_pri, s_pos = pri[split].summary_mm(), pos[split].summary_mm()
        assert round(s_pri["s1"], 3) == 4.000 and round(s_pos["s1"], 3) == 2.177
        assert round(s_pos["s2"], 3) == 0.101
        # The paper prints 0.789: that follows from its rounded prior mean -5.521 of lambda
        # (4.0018 mm x 0.19711 = 0.7888); the exact ln(0.004) gives 0.78846.
        assert round(s_pri["s2"], 3) == 0.788
    assert round(pos["calibration"].rms_error() * 1e3, 3) == 1.537
    assert round(pos["verification"].rms_error() * 1e3, 3) == 1.927
    assert round(100 * pos["calibration"].coverage(), 1) == 98.9  # as published
    # Not as published (98.4 %): the formulas give 96.8 % (shared/REPRODUCTION.md).
    assert round(100 * pos["verification"].coverage(), 1) == 96.8
    # The paper's average s3 (posterior 0.299 / 0.333) does not follow from eq. (27); the mean of
    # sqrt(s3) is 0.23 / 0.27 mm, its RMS 0.25 / 0.30 mm.
    assert round(pos["calibration"].summary_mm()["s3"], 2) == 0.23
    assert round(pos["verification"].summary_mm()["s3"], 2) == 0.27
    assert round(pos["calibration"].summary_mm()["s3_rms"], 2) == 0.25
    assert round(pos["verification"].summary_mm()["s3_rms"], 2) == 0.30


def test_gaussian_likelihood_coverage(cal_gaussian):
    pos = cal_gaussian.predictions["fsbm"]["lengths"]
    assert round(100 * pos["calibration"].coverage(), 1) == 94.1
    assert round(100 * pos["verification"].coverage(), 1) == 88.2


def test_components_follow_eq_27_independently(cal_gaussian, paper):
    """s1, s2, s3 recomputed without bayesarm's derivatives: finite-difference J of the lengths
    from the independent FK (pytransform3d), then eq. (27)."""
    fsbm, arm = cal_gaussian.fsbm, paper.arm
    data = paper.lengths("verification")
    rows = np.arange(0, data.num_lengths, 37)
    qa, qb = np.asarray(data.angles_a)[rows], np.asarray(data.angles_b)[rows]

    def lengths(dev):
        table = np.asarray(arm.table(dev))
        return np.array(
            [
                np.linalg.norm(reference_fk(table, a)[:3, 3] - reference_fk(table, b)[:3, 3])
                for a, b in zip(qa, qb, strict=True)
            ]
        )

    p, h = arm.num_free, 1e-7
    jac = np.stack(
        [
            (lengths(fsbm.deviation + h * e) - lengths(fsbm.deviation - h * e)) / (2 * h)
            for e in np.eye(p)
        ],
        axis=1,
    )
    s3 = np.einsum("mi,ij,mj->m", jac, fsbm.cov[:p, :p], jac)
    s2 = np.exp(2 * fsbm.lam) * fsbm.cov[p, p]
    pred = cal_gaussian.predictions["fsbm"]["lengths"]["verification"]
    np.testing.assert_allclose(pred.mean[rows], lengths(fsbm.deviation), rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred.s1[rows], np.exp(fsbm.lam), rtol=1e-14)
    np.testing.assert_allclose(pred.s2[rows], s2, rtol=1e-12)
    np.testing.assert_allclose(pred.s3[rows], s3, rtol=1e-5)
    np.testing.assert_allclose(pred.sd[rows], np.sqrt(np.exp(2 * fsbm.lam) + s2 + s3), rtol=1e-6)


def test_draws_reproduce_second_moments_for_a_tight_posterior(cal_gaussian, paper):
    """Draws from the FSBM Gaussian: the sample moments agree with eq. (27) within MC error."""
    fsbm = cal_gaussian.fsbm
    rng = np.random.default_rng(0)
    n = 4000
    draws = rng.multivariate_normal(fsbm.mean, fsbm.cov, size=(2, n))
    sampled = Posterior(names=fsbm.names, mean=draws.mean(axis=(0, 1)), draws=draws, engine="mc")
    data = paper.lengths("verification")
    model = model_for(paper)
    a = predict(model, fsbm, data)
    b = predict(model, sampled, data)
    # s3 is a variance: relative MC sd of a sample variance is sqrt(2 / N).
    rel = math.sqrt(2 / (2 * n))
    np.testing.assert_allclose(b.s3, a.s3, rtol=5 * rel)
    np.testing.assert_allclose(b.mean, a.mean, atol=5 * np.sqrt(a.s3.max() / (2 * n)) + 1e-9)
    # E exp(lambda) = exp(mu + var/2) for draws, exp(mu) in the first-order formula.
    lam_var = fsbm.cov[-1, -1]
    np.testing.assert_allclose(
        b.s1, np.exp(fsbm.lam + lam_var / 2), rtol=5 * np.sqrt(lam_var / (2 * n))
    )


def test_point_estimate_has_only_noise(cal_gaussian, paper):
    pred = predict(model_for(paper), cal_gaussian.regression, paper.lengths("calibration"))
    assert np.all(pred.s2 == 0) and np.all(pred.s3 == 0)
    np.testing.assert_allclose(pred.s1, cal_gaussian.regression.diagnostics["rms"])


def test_predict_new_encoder_pairs(cal_gaussian, paper):
    """The paper's promise: a bound for a future measurement from its two encoder readings."""
    ver = paper.lengths("verification")
    qa, qb = np.asarray(ver.angles_a)[:3], np.asarray(ver.angles_b)[:3]
    new = LengthData.from_pairs(qa, qb, np.asarray(ver.length)[:3])
    pred = predict(model_for(paper), cal_gaussian.fsbm, new, k=k_for_level(0.95))
    ref = cal_gaussian.predictions["fsbm"]["lengths"]["verification"]
    np.testing.assert_allclose(pred.mean, ref.mean[:3], rtol=1e-14)
    np.testing.assert_allclose(pred.sd, ref.sd[:3], rtol=1e-12)
    np.testing.assert_allclose(pred.upper - pred.mean, 1.959963984540054 * pred.sd, rtol=1e-12)


@pytest.mark.slow
def test_recovers_a_six_joint_arm_within_bounds():
    arm = six_joint_arm()
    model = length_model(arm)
    rng = np.random.default_rng(5)
    prior = make_prior(
        model, length_sd_mm=1.0, angle_sd_rad=2e-3, sigma_mm=0.05, sigma_halfrange_mm=0.02
    )
    truth = rng.multivariate_normal(prior.mean, prior.cov)
    # 150 lengths: the shape of the bundled six-joint design (its compiled programs are shared).
    data = simulate_lengths(arm, truth, num_lengths=150, seed=6)
    post = fit_fsbm(model, data, prior, mle=fit_mle(model, data))
    z = (post.mean - truth) / post.sd
    assert np.all(np.abs(z) < 4), z  # 4 sd: a 1-in-16000 event per parameter if calibrated
    fresh = simulate_lengths(arm, truth, num_lengths=150, seed=7)
    assert predict(model, post, fresh).coverage() > 0.88  # +-2 sd: 95.4 % expected, se 1.7 %


def test_bad_arguments(cal_gaussian, paper):
    data = paper.lengths("calibration")
    model = model_for(paper)
    with pytest.raises(DataError, match="confidence level must lie in"):
        k_for_level(1.5)
    with pytest.raises(DataError, match=r"k \(the bounds. number of sds\) must be a positive"):
        predict(model, cal_gaussian.fsbm, data, k=-1)
    with pytest.raises(DataError, match="readings have 3 joints, the arm 6"):
        predict(length_model(six_joint_arm()), cal_gaussian.fsbm, data)
    other = length_model(paper.arm.with_free(("a1", "a2")))
    with pytest.raises(DataError, match=r"needs \['a1'\] too"):
        predict(other, cal_gaussian.fsbm, data)


def test_calibrate_rejects_a_prior_for_other_parameters(paper):
    with pytest.raises(DataError, match="the prior is over"):
        calibrate(paper, prior=make_prior(length_model(six_joint_arm())))


def _scale_problem(paper):
    """The paper design under the seating-scale model at a point (0.1 mm seatings, 2 mm/m
    scale errors, 20 um per length), with its calibration and verification lengths."""
    ds = paper.with_error_model("seating-scale")
    model = model_for(ds)
    x = np.zeros(model.num_params)
    x[-3:] = np.log(20e-6), np.log(0.1e-3), np.log(2e-3)
    return ds, model, x


def test_conditional_prediction_is_the_gaussian_conditional(paper):
    """Given the calibration lengths, a verification length's prediction at a point is the
    normal conditional law of its error given theirs (computed here densely from the joint
    noise covariance): mean and sd to 1e-9."""
    ds, model, x = _scale_problem(paper)
    cal, ver = ds.lengths("calibration"), ds.lengths("verification")
    point = Posterior(names=model.names, mean=x, engine="point", layout=model.layout)
    got = predict(model, point, ver, given=cal)
    assert got.given == cal.num_lengths
    every = ds.lengths("all")
    joint = model.check_data(every)
    cov = np.asarray(model.noise_covariance(x, joint)["lengths"])
    resid = np.asarray(model.residuals(x, joint)["lengths"][0])
    term = model.terms[0]
    mean = np.asarray(term.noise_model.mean(term.kind, x[-3:], joint["lengths"])[0])
    g = ds.split_index("lengths", "calibration")
    n = ds.split_index("lengths", "verification")
    gain = np.linalg.solve(cov[np.ix_(g, g)], cov[np.ix_(g, n)]).T
    pred = np.asarray(model.predict(x, joint)["lengths"][0])[n]
    expected = pred + mean[n] + gain @ (resid[g] - mean[g])
    var = np.diag(cov)[n] - np.sum(gain * cov[np.ix_(n, g)], axis=1)
    np.testing.assert_allclose(got.mean, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.s1, np.sqrt(var), rtol=1e-9)
    assert np.all(got.s2 == 0) and np.all(got.s3 == 0)
    marginal = predict(model, point, ver)
    assert marginal.given == 0 and np.all(got.s1 < marginal.s1)


def test_conditional_bounds_are_calibrated_on_simulated_data(paper):
    """Lengths simulated from the exact seating-scale model: the verification lengths' errors
    given the calibration lengths, in units of the conditional sd, are standard normal (RMS 1
    within its sampling error over 8 x 220 values) and their +-2 sd bounds cover ~95 %; the
    conditional sds are less than half the marginal ones here (the scale error is learnt)."""
    import jax

    ds, model, x = _scale_problem(paper)
    point = Posterior(names=model.names, mean=x, engine="point", layout=model.layout)
    every = model.check_data(ds.lengths("all"))
    g = ds.split_index("lengths", "calibration")
    n = ds.split_index("lengths", "verification")
    kind = model.terms[0].kind
    z, ratio = [], []
    for seed in range(8):
        sim = model.simulate(jax.random.PRNGKey(seed), x, every)["lengths"]
        sim = sim._replace(seatings=None)
        cond = predict(model, point, kind.take(sim, n), given=kind.take(sim, g))
        marg = predict(model, point, kind.take(sim, n))
        z.append(cond.error / cond.sd)
        ratio.append(np.mean(cond.sd) / np.mean(marg.sd))
    z = np.concatenate(z)
    assert np.sqrt(np.mean(z**2)) == pytest.approx(1.0, abs=4 / np.sqrt(2 * z.size))
    assert np.mean(np.abs(z) <= 2) == pytest.approx(0.954, abs=0.025)
    assert max(ratio) < 0.5


def test_conditional_prediction_over_draws_matches_the_gaussian(paper):
    """A belief given by draws from a Gaussian predicts, given the calibration lengths, what
    the Gaussian predicts to first order (means within Monte Carlo error of s3, sds within a
    few percent); independent errors: the conditional prediction is the marginal one."""
    ds, model, x = _scale_problem(paper)
    rng = np.random.default_rng(0)
    sd = np.r_[np.full(model.num_params - 3, 1e-5), 0.05, 0.05, 0.05]
    cov = np.diag(sd**2)
    draws = rng.multivariate_normal(x, cov, size=(2, 500))
    gauss = Posterior(names=model.names, mean=x, cov=cov, engine="g", layout=model.layout)
    sampled = Posterior(names=model.names, mean=x, draws=draws, engine="d", layout=model.layout)
    cal, ver = ds.lengths("calibration"), ds.lengths("verification")
    a = predict(model, gauss, ver, given=cal)
    b = predict(model, sampled, ver, given=cal)
    assert np.all(np.abs(a.mean - b.mean) < 5 * np.sqrt(a.s3) / np.sqrt(1000) + 1e-9)
    np.testing.assert_allclose(b.sd, a.sd, rtol=0.05)
    iid = model_for(paper)
    prior = make_prior(iid)
    belief = Posterior(names=iid.names, mean=prior.mean, cov=prior.cov, engine="p")
    c = predict(iid, belief, ver, given=cal)
    assert c.given == 0
    np.testing.assert_array_equal(c.sd, predict(iid, belief, ver).sd)
