"""The per-seating error model (bayesarm.model.seating): its structure, likelihood, simulation, the
paper data under it, the model comparison and the refusals of bad settings."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bayesarm
from bayesarm import DataError, Lengths, Model, Seating, Term, fit_mle, make_prior
from bayesarm.cli import main
from bayesarm.inference.diagnostics import mcmc_diagnostics
from bayesarm.model.derivatives import chain_rule_grad_hessian
from bayesarm.model.model import compiled
from bayesarm.model.registry import model_for
from bayesarm.model.seatings import seatings_of
from bayesarm.report import calibration_report
from bayesarm.validation import Problem, validate
from bayesarm.workflows.model_selection import group_log_likelihood

from helpers import copy_paper_dataset


@pytest.fixture(scope="module")
def seating_paper(paper):
    return paper.with_error_model("seating")


@pytest.fixture(scope="module")
def seating_cal(seating_paper):
    return bayesarm.calibrate(seating_paper)


def test_seating_structure_of_the_paper_design(paper):
    """44 configurations of 10 calibration lengths between 5 coplanar holes: G_c = B B^T has
    rank 7 (in-plane seating errors less the plate's rigid in-plane motion), trace 20 (each
    length's two ends), and entries +-u_i . u_j where two lengths share a seating."""
    data = paper.lengths("calibration")
    s = seatings_of(data)
    assert s.index.shape == (44, 10) and s.mask.all()
    gram = np.asarray(s.gram[0])
    w = np.linalg.eigvalsh(gram)
    assert np.all(np.sum(w > 1e-6, axis=1) == 7)
    assert np.allclose(np.trace(gram, axis1=1, axis2=2), 20.0)
    u = np.asarray(data.direction)[s.index[0]]
    a, b = np.asarray(data.seat_a)[s.index[0]], np.asarray(data.seat_b)[s.index[0]]
    for i in range(10):
        for j in range(10):
            same = [
                int(x == y) for x, y in ((a[i], a[j]), (a[i], b[j]), (b[i], a[j]), (b[i], b[j]))
            ]
            sign = same[0] - same[1] - same[2] + same[3]
            assert gram[0, i, j] == pytest.approx(sign * u[i] @ u[j], abs=1e-12)


def test_uneven_configurations_are_padded():
    """Configurations with different numbers of lengths: padding contributes nothing."""
    rng = np.random.default_rng(0)
    holes = rng.normal(size=(4, 3))
    pairs = [(0, 1), (0, 2), (1, 2), (0, 1)]  # config 1: three lengths; config 2: one
    config = np.array([1, 1, 1, 2])
    seat = {(1, h): h for h in range(3)} | {(2, 0): 3, (2, 1): 4}
    d = np.array([holes[a] - holes[b] for a, b in pairs])
    data = bayesarm.LengthData.create(
        np.zeros((4, 3)),
        np.zeros((4, 3)),
        np.linalg.norm(d, axis=1),
        config=config,
        seat_a=[seat[(c, a)] for c, (a, _) in zip(config, pairs, strict=True)],
        seat_b=[seat[(c, b)] for c, (_, b) in zip(config, pairs, strict=True)],
        direction=d / np.linalg.norm(d, axis=1)[:, None],
    )
    s = seatings_of(data)
    assert s.index.shape == (2, 3) and s.mask.sum() == 4
    np.testing.assert_allclose(np.asarray(s.gram[0])[1], np.diag([2.0, 0.0, 0.0]), atol=1e-15)
    residual = jnp.asarray(rng.normal(size=4) * 1e-3)
    own, seat = 1e-8, 1e-6
    got = Seating._group_log_likelihood(residual, s, (own, jnp.array([seat]), jnp.zeros(0)))
    # Configuration 2 alone: one length of variance 2 seat + 4 seat^2 / L^2 + own.
    var = 2 * seat + 4 * seat**2 / np.linalg.norm(d[3]) ** 2 + own
    mean = -2 * seat / np.linalg.norm(d[3])
    expected = -0.5 * ((residual[3] - mean) ** 2 / var + np.log(2 * np.pi * var))
    assert float(got[1]) == pytest.approx(float(expected), rel=1e-12)


def test_likelihood_stays_defined_as_the_per_length_noise_vanishes(paper):
    """The floor keeps Sigma_c positive definite where G_c is singular."""
    model = Model(paper.arm, (Term(Lengths(), Seating(floor_mm=0.002)),))
    data = model.check_data(paper.measurements())
    x = np.zeros(model.num_params)
    for lam in (-8.0, -20.0, -60.0):
        x[-2:] = lam, np.log(1e-3)
        value = float(compiled(model).log_likelihood(jnp.asarray(x), data))
        assert np.isfinite(value)
    with pytest.raises(DataError, match="floor_mm"):
        Seating(floor_mm=0.0)


def test_exact_simulation_has_the_modelled_moments(paper):
    """Simulated from the exact (non-linear) model, one configuration's residuals have the
    modelled mean and covariance to within Monte Carlo error (at 1 mm seating errors the
    second-order part, ~10 um, is what the per-length noise of 20 um is compared with)."""
    model = Model(paper.arm, (Term(Lengths(), Seating()),))
    data = model.check_data(paper.measurements())
    x = np.zeros(model.num_params)
    x[-2:] = np.log(20e-6), np.log(1e-3)
    x = jnp.asarray(x)
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    sims = jax.vmap(lambda k: model.simulate(k, x, data)["lengths"].length)(keys)
    resid = np.asarray(sims - model.predict(x, data)["lengths"][0])[:, :10]
    cov = np.asarray(model.noise_covariance(x, data)["lengths"])[:10, :10]
    sd = np.sqrt(np.diag(cov))
    mean = -2e-6 / np.asarray(data["lengths"].length[:10])
    np.testing.assert_allclose(resid.mean(axis=0), mean, atol=4 * sd.max() / np.sqrt(4000))
    # The second-order part: the three combinations blind to in-plane errors.
    null = np.linalg.eigh(np.asarray(data["lengths"].seatings.gram[0, 0]))[1][:, :3]
    np.testing.assert_allclose(
        np.var(resid @ null, axis=0), np.diag(null.T @ cov @ null), rtol=6 / np.sqrt(2 * 4000)
    )
    np.testing.assert_allclose(
        np.cov(resid.T) / np.outer(sd, sd), cov / np.outer(sd, sd), atol=0.07
    )


@pytest.mark.slow  # with the next: the paper's seating calibration, ~45 s
def test_paper_data_under_the_seating_model(paper, seating_cal, cal_gaussian):
    """The paper's lengths prefer shared seating errors by a wide margin (MLE log-likelihood,
    one more parameter); the seating sd is about 1.1 mm per coordinate."""
    cal = seating_cal
    assert cal.model.error_models == {"lengths": "seating"}
    assert cal.regression is None  # correlated errors: no unweighted least squares
    gain = cal.mle.diagnostics["log_likelihood"] - cal_gaussian.mle.diagnostics["log_likelihood"]
    assert gain > 600
    seat = np.exp(cal.mle.value("lambda_seating")) * 1e3
    assert 0.9 < seat < 1.1
    noise = calibration_report(cal)["fsbm"]["noise"]["lengths"]
    assert noise["error_model"] == "seating"
    assert set(noise) >= {"sigma_mm", "length_noise_mm", "seating_sd_mm", "floor_mm"}
    # The paper's [prior] sigma_mm applies to iid errors: not used, and said so.
    assert any("sigma_mm" in w and "not used" in w for w in cal.warnings)
    # On average the parameters are less certain than under iid errors (10 lengths of a
    # configuration carry fewer than 10 independent errors' worth of information).
    sd_ratio = cal.fsbm.block("deviation").sd / cal_gaussian.fsbm.block("deviation").sd
    assert np.exp(np.mean(np.log(sd_ratio))) > 1.02


@pytest.mark.slow
def test_group_log_likelihood_sums_to_the_log_likelihood(paper, seating_cal, cal_gaussian):
    for cal in (seating_cal, cal_gaussian):
        draws = cal.fsbm.mean + 1e-5 * np.random.default_rng(1).standard_normal((1, 3, 1))
        draws = draws * np.ones((1, 3, cal.model.num_params))
        ll, names = group_log_likelihood(cal.model, draws, cal.data)
        assert ll.shape == (1, 3, 44) and names[:2] == ["lengths:c1", "lengths:c2"]
        total = float(compiled(cal.model).log_likelihood(jnp.asarray(draws[0, 1]), cal.data))
        assert ll[0, 1].sum() == pytest.approx(total, rel=1e-12)


@pytest.mark.slow  # ~60 s
def test_cli_calibrate_the_paper_with_a_scale_error(tmp_path, capsys):
    """The paper's data under seating errors and a scale error per configuration: the scale
    sd about 3 mm/m; the verification lengths' +-2 sd bounds cover 92-98 % (marginal, for a
    new placement: 92.3 %), and more tightly given the calibration lengths of the same
    placements (96.4 %, RMS error 1.17 mm against 2.02 mm marginally); printed and in
    report.json."""
    out = tmp_path / "out"
    assert main(["calibrate", "--error-model", "seating-scale", "--out", str(out)]) == 0
    printed = capsys.readouterr()
    rep = json.loads((out / "report.json").read_text())
    names = ["lambda", "lambda_seating", "lambda_scale"]
    assert rep["param_names"][-3:] == names and rep["model"]["blocks"]["lambda"] == names
    noise = rep["fsbm"]["noise"]["lengths"]
    assert noise["error_model"] == "seating-scale" and 2.5 < noise["scale_mm_per_m"] < 3.8
    assert "regression" not in rep or rep["regression"] is None
    assert "not used" in printed.err
    lengths = rep["fsbm"]["lengths"]
    given = lengths["verification_given_calibration"]
    assert 0.92 <= lengths["coverage"]["verification"] <= 0.98
    assert 0.92 <= given["coverage"] <= 0.98 and given["given"] == 440
    assert given["rms_mm"] < 0.7 * lengths["rms_mm"]["verification"]
    assert "given cal." in printed.out


@pytest.mark.slow
def test_cli_compare_models(tmp_path, capsys):
    out = tmp_path / "out"
    # three of the default four (the Student-t is compared in tests/model/test_student.py, the
    # four in notebook 05: the slow tier's share of CI's 90 minutes)
    argv = ["compare-models", "--chains", "2", "--warmup", "150", "--draws", "150"]
    models = ["--error-models", "iid,seating,seating-scale", "--loo-refits", "1"]
    assert main([*argv, *models, "--out", str(out)]) == 0
    rep = json.loads((out / "models.json").read_text())
    for entry in rep["models"].values():  # one refit each of the groups above k's threshold
        high, refits = entry["num_groups_high_k"], entry["loo_refits"]
        assert len(refits) == min(high, 1)
        assert len(entry["groups_unresolved"]) == high - entry["num_groups_refit"]
        for group, refit in refits.items():
            assert group in rep["groups"] and refit["pareto_k"] > entry["pareto_k_threshold"]
            assert refit["trustworthy"] == (group not in entry["groups_unresolved"])
    assert set(rep["models"]) == {"iid", "seating", "seating-scale"}
    assert rep["best"] == "seating-scale"  # by 18.5 +- 7.1 nats over seating at 4 x 1000
    assert len(rep["groups"]) == 44
    for model in ("seating", "seating-scale"):
        diff = next(d for d in rep["differences"] if (d["model"], d["against"]) == (model, "iid"))
        assert diff["elpd_diff"] > 5 * diff["se"] and diff["log_evidence_diff"] > 300
        # bridge sampling from the NUTS draws says the same, its error a fraction of a nat
        assert diff["log_evidence_bridge_diff"] > 300 and diff["log_evidence_bridge_diff_se"] < 1
    for entry in rep["models"].values():
        assert len(entry["pointwise"]["pareto_k"]) == 44
    scale = rep["models"]["seating-scale"]
    for engine in ("fsbm", "nuts"):
        assert 0.92 <= scale[f"{engine}_bounds_given_calibration"]["lengths"]["coverage"] <= 0.98
        assert set(scale[f"{engine}_bounds"]["lengths"]["coverage"]) == {
            "calibration",
            "verification",
        }
    # no errors shared: nothing to condition on
    assert rep["models"]["iid"]["fsbm_bounds_given_calibration"] == {}
    assert (out / "elpd_by_group.png").read_bytes()[:4] == b"\x89PNG"
    assert "seating-scale predicts left-out groups best" in capsys.readouterr().out


def _one_line_error(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize(
    "errors, message",
    [
        ('model = "gaussian"', r"\[errors\] model: unknown error model 'gaussian'"),
        ("model = 3", r"\[errors\] model: unknown error model 3"),
        ("floor_mm = 0", r"\[errors\] floor_mm must be a positive number"),
        ('floor_mm = "1"', r"\[errors\] floor_mm: expected a number"),
        ("floor = 1", r"unknown key\(s\) floor in \[errors\]"),
    ],
)
def test_bad_error_settings_are_one_line(tmp_path, capsys, errors, message):
    folder = copy_paper_dataset(tmp_path / "ds")
    with (folder / "dataset.toml").open("a") as f:
        f.write(f"\n[errors]\n{errors}\n")
    out = tmp_path / "out"
    err = _one_line_error(["calibrate", str(folder), "--out", str(out)], capsys)
    assert "dataset.toml" in err
    import re

    assert re.search(message, err), err
    assert not out.exists()


def test_bad_error_model_choices_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "--error-model", "bogus", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "invalid choice" in capsys.readouterr().err
    err = _one_line_error(
        ["calibrate", "six-dof-tracker", "--error-model", "seating", "--out", str(tmp_path / "o")],
        capsys,
    )
    assert "seating error model is one of lengths" in err and "points only" in err
    err = _one_line_error(
        ["calibrate", "--error-model", "seating", "--likelihood", "paper", "--out", str(tmp_path)],
        capsys,
    )
    assert "has no 'paper' normalisation" in err
    err = _one_line_error(
        ["calibrate", "--error-model", "seating", "--prior-sigma-mm", "3", "--out", str(tmp_path)],
        capsys,
    )
    assert "sigma_mm" in err and "do not apply" in err
    assert not (tmp_path / "o").exists()


def test_seating_prior_settings_are_checked(paper):
    model = model_for(paper.with_error_model("seating"))
    with pytest.raises(DataError, match="length_noise_mm"):
        make_prior(model, length_noise_mm=0.05, length_noise_halfrange_mm=0.05)
    with pytest.raises(DataError, match="seating_sd_mm"):
        make_prior(model, seating_sd_mm=-1.0)


@pytest.mark.slow  # ~55 s: the seating programs at all 660 lengths, compiled for it alone
def test_seating_mle_recovers_simulated_noise_levels(paper):
    """Exact seating errors (1 mm) and per-length noise (30 um) at the paper's design: the MLE
    finds both levels (the per-length level includes the linearisation's second-order part)."""
    model = model_for(paper.with_error_model("seating"))
    data = model.check_data(paper.measurements())
    truth = np.zeros(model.num_params)
    truth[-2:] = np.log(30e-6), np.log(1e-3)
    sim = model.simulate(jax.random.PRNGKey(5), jnp.asarray(truth), data)
    mle = fit_mle(model, sim)
    own, seat = np.exp(mle.mean[-2:])
    assert seat == pytest.approx(1e-3, rel=0.1)
    assert 20e-6 < own < 60e-6


@pytest.mark.slow_for("seating-scale")
@pytest.mark.parametrize("error_model", ["seating", "seating-scale"])
def test_closed_form_derivatives_of_the_noise_levels(paper, error_model):
    """The seating profile's closed-form gradient and Hessian in the levels equal automatic
    differentiation through the Cholesky factors, about the MLE and far from it (a level in
    the flat tail under the floor)."""
    model = model_for(paper.with_error_model(error_model))
    data = model.check_data(paper.measurements())["lengths"]
    noise_model = model.terms[0].noise_model
    residual = model.terms[0].residuals(model.arm, model.split(jnp.zeros(model.num_params)), data)
    seatings = data.seatings

    def f(v):
        return jnp.sum(
            noise_model._group_log_likelihood(residual[0], seatings, noise_model._variances(v))
        )

    closed = jax.jit(lambda v: noise_model._level_derivatives(residual[0], seatings, v))
    autodiff = jax.jit(lambda v: (f(v), jax.grad(f)(v), jax.hessian(f)(v)))
    scale = [[-5.8], [-9.0], [-20.0]] if noise_model.scale else [[], [], []]
    for v, w in zip(([-8.0, -6.5], [-20.0, -6.0], [-6.0, -9.0]), scale, strict=True):
        v = jnp.asarray(v + w)
        (value, g, h), (value2, g2, h2) = closed(v), autodiff(v)
        assert float(value) == pytest.approx(float(value2), rel=1e-12)
        np.testing.assert_allclose(g, g2, rtol=1e-9, atol=1e-9 * np.abs(g).max())
        np.testing.assert_allclose(h, h2, rtol=1e-9, atol=1e-9 * np.abs(h).max())


@pytest.mark.slow_for("seating-scale")  # ~30 s
@pytest.mark.parametrize("error_model", ["seating-scale", "iid"])
def test_model_hessian_is_the_exact_hessian(paper, error_model):
    """The chain rule through the residuals (what Model.grad_hessian takes where errors are
    correlated; any model) equals jax.hessian of the log-likelihood (seating-scale: every part
    of the seating model's covariance and its scale)."""
    model = model_for(paper.with_error_model(error_model)).rolled()
    data = model.check_data(paper.measurements())
    x = jnp.asarray(np.random.default_rng(3).normal(scale=1e-4, size=model.num_params))
    x = x.at[model.layout.kind_indices("noise")].set(
        np.log([30e-6, 1e-3, 3e-3][: model.layout.kind_indices("noise").size])
    )
    g, h = jax.jit(lambda x, d: chain_rule_grad_hessian(model, x, d))(x, data)
    f = model.log_likelihood
    g2, h2 = jax.jit(lambda x, d: (jax.grad(f)(x, d), jax.hessian(f)(x, d)))(x, data)
    np.testing.assert_allclose(g, g2, rtol=1e-9, atol=1e-9 * np.abs(g).max())
    np.testing.assert_allclose(h, h2, rtol=1e-9, atol=1e-9 * np.abs(h).max())


#: A campaign with quantised encoders: seatings off by 20 um per coordinate, no per-length
#: noise above the 1 um floor (its true level 1 nm), and a prior that knows the regime.
FLOOR_PRIOR = dict(
    length_noise_mm=1e-5,
    length_noise_halfrange_mm=0.9e-5,
    seating_sd_mm=0.02,
    seating_sd_halfrange_mm=0.015,
)


@pytest.fixture(scope="module")
def at_the_floor(paper):
    """Simulated lengths of the paper's design (calibration and verification splits) from the
    exact seating model with the per-length noise under the fitted model's floor (1 um; the
    data's is 1 nm: simulated with a floor of 1 pm); the fitted model, prior, truth."""
    model = model_for(paper.with_error_model("seating"))
    simulating = Model(model.arm, (Term(Lengths(), Seating(floor_mm=1e-9)),))
    prior = make_prior(model, **FLOOR_PRIOR)
    rng = np.random.default_rng(4)
    truth = np.asarray(prior.mean) + rng.standard_normal(model.num_params) * prior.sd
    truth[-2:] = np.log(1e-9), np.log(20e-6)

    def simulate(split, seed):
        design = model.check_data(paper.measurements(split))
        return simulating.simulate(jax.random.PRNGKey(seed), jnp.asarray(truth), design)

    # five independent verification campaigns (new seatings) at the verification design
    splits = {"calibration": simulate("calibration", 0)}
    splits["verification"] = [simulate("verification", seed) for seed in range(1, 6)]
    return model, prior, truth, splits


@pytest.mark.slow
def test_per_length_noise_at_its_floor_is_a_boundary_maximum(at_the_floor):
    """The likelihood is largest with the per-length level at its lower bound (flat below the
    floor): the MLE stops there and is accepted (the KKT test), FSBM expands that level at its
    conditional posterior mode, not at the bound (where it would return the prior), and the
    kinematic parameters and held-out lengths come out as honest as the model allows."""
    model, prior, truth, splits = at_the_floor
    mle = fit_mle(model, splits["calibration"])
    assert mle.diagnostics["at_lower_bound"] == ["lambda"]
    assert mle.mean[-2] == pytest.approx(model.lower_bounds[-2])
    assert mle.cov is None and "lower bound" in mle.diagnostics["information"]
    fsbm = bayesarm.fit_fsbm(model, splits["calibration"], prior, mle=mle)
    assert fsbm.diagnostics["expanded_at_conditional_mode"] == ["lambda", "lambda_seating"]
    lam = model.names.index("lambda")
    # This prior (10 nm) lies under the floor, where the likelihood is flat: the posterior of
    # the level is its prior, and FSBM's is too.
    assert fsbm.mean[lam] == pytest.approx(prior.mean[lam], abs=0.05 * prior.sd[lam])
    assert fsbm.sd[lam] == pytest.approx(prior.sd[lam], rel=0.02)
    # The default prior (0.1 mm +- 0.09 mm) lies far above it: the level is held where the
    # likelihood starts to fall (about the floor), with an sd the data set, not the prior's
    # 0.1 mm (FSBM at the bound would return that prior).
    wide = make_prior(model, seating_sd_mm=0.02, seating_sd_halfrange_mm=0.015)
    pinned = bayesarm.fit_fsbm(model, splits["calibration"], wide, mle=mle)
    assert model.lower_bounds[lam] < pinned.mean[lam] < np.log(2e-6)
    assert pinned.sd[lam] < 0.5 * wide.sd[lam]
    z = (fsbm.mean - truth) / fsbm.sd
    kin = model.layout.kind_indices("kinematic")
    assert np.all(np.abs(z[kin]) < 4) and np.sqrt(np.mean(z[kin] ** 2)) < 2
    assert abs(z[-1]) < 4  # the seating level
    covered = []
    for held in splits["verification"]:
        pred = bayesarm.predict(model, fsbm, held)["lengths"]
        covered.append(np.mean(np.abs(pred.error) <= 2 * pred.sd))
    # 5 x 220 lengths, correlated within a seating: 95 % within about 1.5 % (measured over
    # calibrations: 93.3-97.2 %)
    assert 0.92 <= np.mean(covered) <= 0.98, covered


@pytest.mark.slow
@pytest.mark.parametrize("error_model", ["seating", "seating-scale"])
@pytest.mark.parametrize("name", ["six-dof", "six-dof-mixed"])
def test_bundled_length_datasets_calibrate_under_the_seating_model(
    name, error_model, tmp_path, capsys
):
    """Their readings carry encoder noise only: a seating error (each seating's probe position
    off by the encoder noise at that pose) and no per-length noise above the floor, which used
    to end in "maximum-likelihood fit did not converge" (exit 3). The report says which level is
    at its floor and where FSBM expands it; no far-from-prior warning about an MLE that is only
    an upper limit."""
    out = tmp_path / "out"
    assert main(["calibrate", name, "--error-model", error_model, "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    notes = " ".join(report["warnings"])
    bounded = "lambda, lambda_scale" if error_model == "seating-scale" else "lambda"
    assert f"{bounded} at its lower bound" in notes and "posterior mode" in notes, notes
    if error_model == "seating-scale":  # no scale error in these simulated campaigns
        assert "mm/m)" in notes
    assert "MLE noise level lambda " not in notes


@pytest.mark.slow
def test_sbc_with_the_per_length_noise_about_its_floor(paper):
    """Simulation-based calibration where the per-length level lies under the floor (its prior
    10 nm against a 1 um floor), so that about half the simulations put its MLE at the lower
    bound. Both FSBM expansions hold the level at its conditional mode: its ranks are uniform.
    The marginal expansion is calibrated in every parameter and in held-out lengths; FSBM at
    the MLE is too, but for the seating level, which it puts low by the MLE's bias of a
    variance component (p / 2n in log sd: measured +0.37 +- 0.10 sd over 100 simulations, the
    same the iid model's noise level has with few residuals per parameter)."""
    model = model_for(paper.with_error_model("seating"))
    prior = make_prior(model, **FLOOR_PRIOR)
    problem = Problem(
        "seating-floor",
        model,
        paper.measurements("calibration"),
        paper.measurements("verification"),
        prior,
    )
    run = validate(
        problem, engines=("fsbm", "fsbm-marginal"), num_simulations=100, num_khat_simulations=0
    )
    for engine in ("fsbm", "fsbm-marginal"):
        s = run.summary["engines"][engine]
        assert s["num_failed"] == 0, s["problems"]
        assert 0.2 < s["mle_at_lower_bound"]["lambda"] < 0.8, s["mle_at_lower_bound"]
        assert s["rank_ecdf_ok"]["lambda"], s["truth_z"]["lambda"]
        c = s["coverage"]["lengths"]["0.95"]
        assert c["lo"] <= 0.95 <= c["hi"], c
    assert run.calibrated["fsbm-marginal"], run.summary["engines"]["fsbm-marginal"]["problems"]
    fsbm = run.summary["engines"]["fsbm"]
    assert [p for p in fsbm["problems"] if "lambda_seating" not in p] == []
    assert fsbm["truth_z"]["lambda_seating"]["mean"] > 0  # low, never high


@pytest.mark.slow
def test_exact_posterior_agrees_with_fsbm_at_the_floor(at_the_floor):
    """The default (wide) per-length prior on data under the floor: FSBM expanded at the
    conditional mode against the exact posterior (NUTS) and the Laplace approximation at the
    mode: the kinematic means within 0.3 NUTS sds, sds within 25 %, and the per-length level
    held near the floor by both."""
    model, _, _, splits = at_the_floor
    prior = make_prior(model, seating_sd_mm=0.02, seating_sd_halfrange_mm=0.015)
    data = splits["calibration"]
    fsbm = bayesarm.fit_fsbm(model, data, prior)
    laplace = bayesarm.fit_laplace_map(model, data, prior, init=fsbm)
    nuts = bayesarm.fit_nuts(
        jax.random.PRNGKey(0),
        model,
        data,
        prior,
        fsbm=fsbm,
        num_chains=2,
        num_warmup=400,
        num_samples=400,
    )
    diag = mcmc_diagnostics(nuts)
    assert diag["divergences"] == 0 and diag["rhat_max"] < 1.05, diag["problems"]
    kin = model.layout.kind_indices("kinematic")
    for belief in (fsbm, laplace):
        z = (belief.mean[kin] - nuts.mean[kin]) / nuts.sd[kin]
        assert np.max(np.abs(z)) < 0.3, (belief.engine, z)
        np.testing.assert_allclose(belief.sd[kin] / nuts.sd[kin], 1.0, atol=0.25)
    lam = model.names.index("lambda")
    for belief in (fsbm, laplace, nuts):
        assert belief.mean[lam] < np.log(2e-6), belief.engine


@pytest.mark.slow
def test_a_ur5_like_campaign_with_quantised_encoders(tmp_path):
    """The held-back campaign of the error-model issue, rebuilt: a UR5-like arm, 40 plate
    placements of 5 holes, 20 um seatings, 20-bit encoders (quantised readings, no other
    noise), simulated by the dataset writer (not by the model). The seating model runs (it
    used to stop at "did not converge"), holds the per-length level at its floor, and its
    parameter intervals are honest where the iid model's are too narrow."""
    from bayesarm.datasets.recipes import six_dof_arm
    from bayesarm.datasets.simulate import write_simulated_dataset

    arm = six_dof_arm()
    iid_model = model_for(bayesarm.load_dataset("six-dof"))
    prior = make_prior(iid_model.with_arm(arm), length_sd_mm=1.0, angle_sd_rad=0.002)
    truth = np.random.default_rng(8).multivariate_normal(prior.mean, prior.cov)[:-1]
    folder = write_simulated_dataset(
        tmp_path / "ur5",
        arm,
        truth,
        num_configs=40,
        reading_noise_rad=0.0,
        seating_sd_mm=0.02,
        quantum_rad=2 * np.pi / 2**20,
        prior_toml="length_sd_mm = 1.0\nangle_sd_rad = 0.002\nseating_sd_mm = 0.02\n"
        "seating_sd_halfrange_mm = 0.015\nsigma_mm = 0.03\nsigma_halfrange_mm = 0.02",
        seed=2,
    )
    dataset = bayesarm.load_dataset(folder)
    z_rms = {}
    for name in ("iid", "seating", "seating-scale"):
        cal = bayesarm.calibrate(dataset.with_error_model(name))
        post = cal.fsbm
        z = (post.deviation - truth) / post.block("deviation").sd
        z_rms[name] = float(np.sqrt(np.mean(z**2)))
        if name == "seating-scale":  # no scale error simulated: on the 0.19 m lengths it
            # errs less than the seatings (measured: 0.05 mm/m, 10 um, an interior maximum)
            scale = np.exp(post.value("lambda_scale"))
            assert scale * 0.19 < 2 * 20e-6
        if name.startswith("seating"):
            assert "lambda" in cal.mle.diagnostics["at_lower_bound"]
            seat = np.exp(
                post.mean[model_for(dataset.with_error_model(name)).names.index("lambda_seating")]
            )
            assert seat == pytest.approx(20e-6, rel=0.2)
    # 9 deviations: z RMS of an honest belief is 1 within about +-0.35 (chi with 9 dof)
    assert z_rms["seating"] < 1.5 and z_rms["seating-scale"] < 1.5, z_rms
    assert z_rms["iid"] > z_rms["seating"], z_rms


def test_exact_simulation_of_the_scale_error(paper):
    """Simulated with a configuration's scale error (1 mm/m) besides 0.2 mm seatings, one
    configuration's residuals have the modelled covariance ``... + sigma_s^2 L L^T``: the
    sample correlations match, and the sum of a configuration's residuals (where the scale
    error adds up) has the modelled variance."""
    model = model_for(paper.with_error_model("seating-scale"))
    assert model.names[-3:] == ("lambda", "lambda_seating", "lambda_scale")
    data = model.check_data(paper.measurements())
    x = np.zeros(model.num_params)
    x[-3:] = np.log(20e-6), np.log(0.2e-3), np.log(1e-3)
    x = jnp.asarray(x)
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)
    sims = jax.vmap(lambda k: model.simulate(k, x, data)["lengths"].length)(keys)
    resid = np.asarray(sims - model.predict(x, data)["lengths"][0])[:, :10]
    cov = np.asarray(model.noise_covariance(x, data)["lengths"])[:10, :10]
    length = np.asarray(data["lengths"].length[:10])
    scale_part = 1e-6 * np.outer(length, length)
    assert np.abs(scale_part).max() > 0.5 * np.abs(cov - scale_part).max()  # it matters here
    sd = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(
        np.cov(resid.T) / np.outer(sd, sd), cov / np.outer(sd, sd), atol=0.07
    )
    total = resid.sum(axis=1)
    assert np.var(total) == pytest.approx(cov.sum(), rel=6 / np.sqrt(2 * 4000))
    # Another configuration's residuals: independent of these.
    other = np.asarray(sims - model.predict(x, data)["lengths"][0])[:, 10:20].sum(axis=1)
    assert abs(np.corrcoef(total, other)[0, 1]) < 4 / np.sqrt(4000)


def test_scale_model_refuses_bad_prior_settings(paper):
    """The scale level's prior is checked like the others (a one-line error naming the key)."""
    ds = paper.with_error_model("seating-scale")
    model = model_for(ds)
    with pytest.raises(DataError, match="scale_halfrange_mm_per_m"):
        make_prior(model, scale_mm_per_m=1.0, scale_halfrange_mm_per_m=1.5)


def test_bad_scale_prior_in_a_dataset_is_one_line(tmp_path, capsys):
    """``[prior] scale_mm_per_m`` under seating-scale: checked when the prior is made, one line
    naming the key, exit 2, nothing written."""
    folder = copy_paper_dataset(tmp_path / "ds")
    toml = (folder / "dataset.toml").read_text()
    toml = toml.replace(
        "rho = 0.0", "rho = 0.0\nscale_mm_per_m = 0.5\nscale_halfrange_mm_per_m = 0.6"
    )
    (folder / "dataset.toml").write_text(toml)
    out = tmp_path / "out"
    argv = ["calibrate", str(folder), "--error-model", "seating-scale", "--out", str(out)]
    err = _one_line_error(argv, capsys)
    assert "scale_mm_per_m" in err and "scale_halfrange_mm_per_m" in err, err
    assert not out.exists()
