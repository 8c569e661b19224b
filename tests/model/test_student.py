"""The Student-t error model: heavy tails per measurement, for lengths and points."""

import dataclasses
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize
import scipy.stats

from bayesarm import DataError, calibrate, load_dataset, model_for
from bayesarm.cli import main
from bayesarm.datasets.recipes import TRACKER_BASE, TRACKER_TRUE_DEVIATION, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_points
from bayesarm.model.lengths import Lengths
from bayesarm.model.points import Points
from bayesarm.model.registry import error_models_for
from bayesarm.model.student import StudentT
from bayesarm.report import calibration_report, format_summary

NOISE_M = 20e-6
OUTLIERS = (0.1, 1e-3)  # a tenth of the points off by a further 1 mm per coordinate
PRIOR = "sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.015\n"


def _residuals(rng, n, d, scale):
    return tuple(jnp.asarray(scale * rng.standard_t(3, n)) for _ in range(d))


@pytest.mark.parametrize("kind", [Lengths(), Points()], ids=["lengths", "points"])
def test_log_density_is_the_multivariate_t(kind):
    """Per measurement, scipy's (multivariate) t of scale s: a point's coordinates together."""
    rng = np.random.default_rng(0)
    d, s, nu = len(kind.components), 3e-5, 5.0
    r = _residuals(rng, 7, d, s)
    got = StudentT(nu).pointwise_log_likelihood(kind, r, jnp.log(jnp.array([s])), None, "gaussian")
    e = np.stack([np.asarray(v) for v in r], -1)
    want = scipy.stats.multivariate_t(np.zeros(d), s**2 * np.eye(d), df=nu).logpdf(e)
    np.testing.assert_allclose(np.asarray(got[0]), want, rtol=1e-12)


@pytest.mark.parametrize("kind", [Lengths(), Points()], ids=["lengths", "points"])
def test_simulation_draws_the_model(kind):
    """|e|^2 / (d s^2) of simulated measurements is F(d, nu) (KS test), every component's sd
    s sqrt(nu / (nu - 2)) as :meth:`sd` says."""
    import jax

    d, s, nu, n = len(kind.components), 2e-5, 4.0, 20000
    model = StudentT(nu)
    zeros = tuple(jnp.zeros(n) for _ in range(d))
    lam = jnp.log(jnp.array([s]))
    draws = model.simulate(jax.random.PRNGKey(1), kind, zeros, lam, None)
    q = sum(np.asarray(v) ** 2 for v in draws) / (d * s**2)
    assert scipy.stats.kstest(q, scipy.stats.f(d, nu).cdf).pvalue > 1e-3
    sd = model.describe_levels(np.asarray(lam))["sigma_mm"] * 1e-3
    assert sd == pytest.approx(s * np.sqrt(2.0))
    # the sd of a t4 draw converges slowly (infinite kurtosis): a loose check
    assert np.std(np.asarray(draws[0])) == pytest.approx(sd, rel=0.15)


def test_profile_is_the_scales_maximum():
    rng = np.random.default_rng(2)
    kind, model = Points(), StudentT(4.0)
    r = _residuals(rng, 50, 3, 1e-5)

    def nll(v):
        return -float(jnp.sum(model.pointwise_log_likelihood(kind, r, jnp.array([v]), None, "")[0]))

    best = scipy.optimize.minimize_scalar(nll, bracket=(-13.0, -10.0), tol=1e-12).x
    assert float(model.profile(kind, r, None, "gaussian")[0]) == pytest.approx(best, abs=1e-6)


def test_weights_and_whitening():
    """The reweighting is E[w | e] = (nu + d) / (nu + |e|^2 / s^2), held (not differentiated);
    the linear whitening the expected information's, sqrt((nu + d) / (nu + d + 2)) / s."""
    import jax

    kind, model, s = Points(), StudentT(4.0), 1e-5
    r = (jnp.array([0.0, 1e-5, 1e-3]), jnp.zeros(3), jnp.zeros(3))
    lam = jnp.log(jnp.array([s]))
    w = np.asarray(model.weights(kind, r, lam, None))
    np.testing.assert_allclose(w, [7 / 4, 7 / 5, 7 / (4 + 1e4)], rtol=1e-12)
    np.testing.assert_allclose(
        np.asarray(model.whitener(kind, lam, None, r)), np.sqrt(w) / s, rtol=1e-12
    )
    grad = jax.grad(lambda v: jnp.sum(model.whitener(kind, jnp.array([v]), None, r)))(lam[0])
    assert float(grad) == 0.0
    white = model.whiten(kind, r, lam, None)
    np.testing.assert_allclose(np.asarray(white[0]), np.asarray(r[0]) * np.sqrt(7 / 9) / s)


def test_error_models_that_fit_the_kinds(paper):
    """What compare-models compares by default: the models that fit the kinds and find what
    they need (the anisotropic seating model the holes' axes)."""
    points = load_dataset("six-dof-tracker")
    assert error_models_for(points) == ("iid", "student-t")
    assert error_models_for(paper) == ("iid", "seating", "seating-scale", "student-t")
    axes = np.tile([0.0, 0.0, 1.0], (len(paper.hole_ids), 1))
    assert error_models_for(dataclasses.replace(paper, hole_axes=axes)) == (
        "iid", "seating", "seating-scale", "seating-anisotropic", "student-t"
    )  # fmt: skip


def _write(folder: Path, outliers=OUTLIERS, seed=5) -> Path:
    write_simulated_points(
        folder, six_dof_arm(), TRACKER_TRUE_DEVIATION, TRACKER_BASE, num_points=100,
        num_verification=40, noise_m=NOISE_M if outliers is not None else 0.0, seed=seed,
        prior_toml=PRIOR, outliers=outliers,
    )  # fmt: skip
    return folder


def _truth(tmp_path: Path, seed=5) -> np.ndarray:
    """The verification points' true positions: the same draws without noise or outliers."""
    ds = load_dataset(_write(tmp_path / "truth", None, seed))
    return np.asarray(ds.measurements("verification")["points"].xyz)


def _arm_error(cal, truth) -> float:
    """RMS 3-D distance (m) of the calibrated arm's predictions from the true positions."""
    pred = cal.predict(cal.fsbm, "fsbm")["points"]["verification"]
    return float(np.sqrt(np.mean(np.sum((pred.mean - truth) ** 2, -1))))


@pytest.mark.slow
def test_outliers_do_not_pull_the_arm(tmp_path):
    """A tenth of the points off by ~1.7 mm (1 mm per coordinate) on 20 um noise: the Student-t
    calibration predicts the true positions to ~the noise level (the iid one, slow test below,
    to 0.2 mm), its scale is the good points' noise, its deviations' z-scores are honest, and
    the outliers are named in the report."""
    ds = load_dataset(_write(tmp_path / "data")).with_error_model("student-t")
    cal = calibrate(ds)
    assert cal.model.error_models == {"points": "student-t"}
    assert _arm_error(cal, _truth(tmp_path)) < 25e-6
    lam = cal.fsbm.block("lambda_points").mean[0]
    assert 15e-6 < np.exp(lam) < 27e-6
    idx = cal.model.layout.slice("deviation")
    z = (cal.fsbm.mean[idx] - np.asarray(TRACKER_TRUE_DEVIATION)) / cal.fsbm.sd[idx]
    assert np.sqrt(np.mean(z**2)) < 1.6, z
    found = cal.outliers(cal.fsbm)["points"]
    # the simulated outliers: the points 1 mm or more from where they were measured
    errors = np.linalg.norm(
        np.asarray(ds.measurements("calibration")["points"].xyz)
        - np.asarray(load_dataset(tmp_path / "truth").measurements("calibration")["points"].xyz),
        axis=-1,
    )
    ids = model_for(ds).terms[0].kind.ids(ds.measurements("calibration")["points"])
    simulated = {i for i, e in zip(ids, errors, strict=True) if e > 0.3e-3}
    cal_found = found["calibration"]
    assert cal_found.num == 60 and found["verification"].num == 40
    assert {cal_found.ids[i] for i in cal_found.found} == simulated and len(simulated) >= 4
    assert np.all(cal_found.weights[cal_found.found] < 0.01)
    assert np.all(np.delete(cal_found.weights, cal_found.found) > 0.1)  # the others weigh
    text = format_summary(cal)
    assert "outliers (FSBM; errors beyond" in text, text
    assert f"calibration: {len(simulated)} of 60 points: " in text, text
    report = calibration_report(cal)["fsbm"]["points"]["outliers"]["calibration"]
    assert {o["id"] for o in report["outliers"]} == simulated and report["num"] == 60


@pytest.mark.slow
def test_iid_errors_on_the_same_data_are_pulled_and_compare_models_knows(tmp_path, capsys):
    """The same data under iid errors: the arm 8x further from the truth; compare-models (CLI)
    prefers the Student-t by PSIS-LOO and by the evidence."""
    folder = _write(tmp_path / "data")
    truth = _truth(tmp_path)
    iid = calibrate(load_dataset(folder))
    assert _arm_error(iid, truth) > 8 * 25e-6
    out = tmp_path / "models"
    argv = ["compare-models", str(folder), "--chains", "2", "--warmup", "300", "--draws", "300"]
    # the two error models (the default list adds iid+encoder: tests/model/test_encoders.py)
    models = ["--error-models", "iid,student-t", "--loo-refits", "0"]  # refits: test_seating
    assert main([*argv, *models, "--out", str(out)]) == 0
    rep = json.loads((out / "models.json").read_text())
    assert set(rep["models"]) == {"iid", "student-t"} and rep["best"] == "student-t"
    diff = next(d for d in rep["differences"] if (d["model"], d["against"]) == ("student-t", "iid"))
    assert diff["elpd_diff"] > 5 * diff["se"], diff  # +305 +- 37 at 2 x 300 draws
    assert diff["log_evidence_diff"] > 100, diff  # +277


@pytest.mark.parametrize(
    ("value", "message"),
    [("2", "nu must be a number > 2"), ('"four"', "nu must be a number > 2"), ("-1", "> 2")],
)
def test_bad_degrees_of_freedom_are_one_line_errors(tmp_path, capsys, value, message):
    folder = _write(tmp_path / "data")
    path = folder / "dataset.toml"
    path.write_text(path.read_text() + f'[errors]\nmodel = "student-t"\nnu = {value}\n')
    with pytest.raises(DataError, match=r"\[errors\] nu"):
        load_dataset(folder)
    code = main(["calibrate", str(folder), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err and "[errors] nu" in err, err
    assert not (tmp_path / "out").exists()
    with pytest.raises(DataError, match="nu must be a number > 2"):
        StudentT(nu=1.5)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["six-dof", "six-dof-mixed"])
def test_bundled_datasets_calibrate_under_student_t(name, tmp_path):
    """Lengths on quantised encoders, and lengths with points (two kinds, each its own t): the
    calibration runs, applies the model to every kind, and its bounds hold on clean data
    (there, over-cover: the t's sd is sqrt(2) scales)."""
    out = tmp_path / "out"
    assert main(["calibrate", name, "--error-model", "student-t", "--out", str(out)]) == 0
    report = json.loads((out / "report.json").read_text())
    for kind, noise in report["fsbm"]["noise"].items():
        assert noise["error_model"] == "student-t" and noise["nu"] == 4.0, kind
        assert report["fsbm"][kind]["coverage"]["verification"] >= 0.9, kind
        assert report["fsbm"][kind]["outliers"]["calibration"]["num"] > 0
