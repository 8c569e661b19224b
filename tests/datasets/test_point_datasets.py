"""Point datasets on disk (issue 6, part 4): the bundled tracker dataset and a mixed one calibrate
end to end, recovering the simulated truth; compare and identify take them; bad files fail with
one line naming the file, row and column."""

import json
import shutil
import tomllib

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesarm import DataError, PointData, calibrate, fit_fsbm, fit_mle, load_dataset, make_prior
from bayesarm.analysis.identifiability import free_set_advice, identifiability
from bayesarm.cli import main
from bayesarm.datasets import BUNDLED
from bayesarm.datasets.recipes import (
    TRACKER_BASE,
    TRACKER_TRUE_DEVIATION,
    six_dof_arm,
    write_six_dof_mixed,
    write_six_dof_tracker,
)
from bayesarm.datasets.simulate import simulate_points
from bayesarm.model.points import BASE_NAMES, predicted_points
from bayesarm.validation import load_problem
from bayesarm.workflows.sensitivity import sensitivity

from helpers import assert_regenerated, edited_dataset, point_model

TRACKER = BUNDLED["six-dof-tracker"]
NOISE_M = 20e-6  # of the bundled tracker dataset, per coordinate


def test_tracker_dataset_is_reproducible(tmp_path):
    write_six_dof_tracker(tmp_path)
    assert_regenerated(tmp_path, TRACKER, ("dataset.toml", "points.csv"))


def test_tracker_dataset_loads_points_only():
    ds = load_dataset(TRACKER)
    assert ds.has_points and not ds.has_lengths and ds.num_configurations == 0
    assert ds.point_data("calibration").num_points == 40
    assert ds.point_data("verification").point.tolist() == list(range(41, 61))
    assert ds.point_data("all").num_points == 60
    with pytest.raises(DataError, match="no artifact lengths"):
        ds.lengths()


@pytest.fixture(scope="module")
def tracker_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("tracker")
    assert main(["calibrate", "six-dof-tracker", "--out", str(out)]) == 0  # a bundled name
    return out, json.loads((out / "report.json").read_text())


@pytest.mark.slow
def test_tracker_calibration_recovers_the_truth(tracker_run):
    _, rep = tracker_run
    names = rep["param_names"]
    assert names == [*six_dof_arm().free, *BASE_NAMES, "lambda_points"]
    truth = dict(zip(names, np.r_[TRACKER_TRUE_DEVIATION, TRACKER_BASE], strict=False))
    z = {n: (rep["fsbm"]["mean"][n] - truth[n]) / rep["fsbm"]["sd"][n] for n in truth}
    assert max(abs(v) for v in z.values()) < 4, z
    # 40 points x 3 coordinates, 16 parameters: the noise sd within ~3 standard errors.
    assert rep["mle"]["noise"]["points"]["sigma_mm"] == pytest.approx(NOISE_M * 1e3, rel=0.25)
    pts = rep["fsbm"]["points"]
    assert rep["nominal"]["points"]["rms_mm"]["verification"] > 1.0
    # Held-out points: the 3-D error is at the noise level (sqrt(3) x 20 um) ...
    assert pts["rms_mm"]["verification"] < 2 * np.sqrt(3) * NOISE_M * 1e3
    # ... and the +-2 sd bounds hold (60 coordinates: 95.4 % expected, 85 % is 3.7 se low).
    assert pts["coverage"]["verification"] >= 0.85
    assert rep["dataset"]["num_points"] == {"calibration": 40, "verification": 20}
    assert "num_lengths" not in rep["dataset"] and rep["model"]["kinds"] == ["points"]
    # One kind of measurement: the regression (deviations and base) exists, and places the
    # held-out points nearly as well as FSBM's mean.
    reg = rep["regression"]["points"]["rms_mm"]["verification"]
    assert reg == pytest.approx(pts["rms_mm"]["verification"], rel=0.2)
    # 120 coordinates for 15 parameters: FSBM at the MLE would be too narrow; calibrate expands
    # at the marginal noise level instead, and says why (no few-values warning then).
    assert rep["fsbm"]["engine"] == "fsbm-marginal"
    assert rep["fsbm"]["expansion"]["why"].startswith("120 points values for 15 parameters")
    assert not [w for w in rep["warnings"] if "coordinate values (points) for" in w]
    np.testing.assert_allclose(rep["base"]["translation_m"], TRACKER_BASE[3:], atol=2e-5)


@pytest.mark.slow
def test_tracker_outputs_and_the_exported_arm_reload(tracker_run, tmp_path):
    out, rep = tracker_run
    # No prior figure: the prior does not know where the tracker stands.
    assert {p.name for p in out.iterdir()} == {
        ".bayesarm-results.json",
        "report.json",
        "calibrated_arm.toml",
        "regression_points.png",
        "fsbm_points.png",
    }
    exported = tomllib.loads((out / "calibrated_arm.toml").read_text())
    base = np.r_[exported["base"]["rotation_vector_rad"], exported["base"]["translation_m"]]
    # The calibrated table and base, reloaded through the dataset format, place the held-out
    # points as the FSBM mean does.
    folder = tmp_path / "reloaded"
    folder.mkdir()
    shutil.copy(TRACKER / "points.csv", folder)
    shutil.copy(out / "calibrated_arm.toml", folder)
    text = (TRACKER / "dataset.toml").read_text()
    start, end = text.index("[arm]"), text.index("[prior]")
    (folder / "dataset.toml").write_text(
        text[:start] + '[arm]\nfile = "calibrated_arm.toml"\n' + text[end:]
    )
    ds = load_dataset(folder)
    ver = ds.point_data("verification")
    xyz = predicted_points(jnp.zeros(ds.arm.num_free), jnp.asarray(base), ds.arm, ver)
    rms = np.sqrt(np.mean(np.sum((np.asarray(ver.xyz) - np.asarray(xyz)) ** 2, axis=-1)))
    assert rms * 1e3 == pytest.approx(rep["fsbm"]["points"]["rms_mm"]["verification"], rel=1e-6)


@pytest.mark.slow
def test_mixed_dataset_is_reproducible_and_calibrates_with_both_noise_levels(tmp_path):
    # Lengths to ~2 um (encoder noise only) and tracker points to 20 um: two noise levels an
    # order apart, each estimated (the MLE needs its Newton finish at this precision).
    write_six_dof_mixed(tmp_path)
    names = ("dataset.toml", "artifact.csv", "readings.csv", "points.csv")
    assert_regenerated(tmp_path, BUNDLED["six-dof-mixed"], names)
    arm = six_dof_arm()
    ds = load_dataset("six-dof-mixed")
    assert ds.has_lengths and ds.has_points
    cal = calibrate(ds)
    names = cal.fsbm.names
    assert names == (*arm.free, "lambda", *BASE_NAMES, "lambda_points")
    truth = np.r_[TRACKER_TRUE_DEVIATION, TRACKER_BASE]
    est = cal.fsbm.marginal((*arm.free, *BASE_NAMES))
    z = (est.mean - truth) / est.sd
    assert np.max(np.abs(z)) < 4, z
    sigma = {n: float(np.exp(cal.mle.marginal([n]).mean[0])) for n in ("lambda", "lambda_points")}
    assert 0.3e-6 < sigma["lambda"] < 3e-6
    assert sigma["lambda_points"] == pytest.approx(NOISE_M, rel=0.3)
    # Lengths and points are both predicted, each with its own bounds.
    lengths, points = cal.predictions["fsbm"]["lengths"], cal.predictions["fsbm"]["points"]
    assert lengths["verification"].coverage() > 0.85
    assert points["verification"].coverage() > 0.8
    # Two noise levels: no regression; the prior predicts the lengths, not the points.
    assert cal.regression is None
    assert {b for b, p in cal.predictions.items() if "points" in p} == {"nominal", "mle", "fsbm"}
    assert set(cal.predictions["prior"]) == {"lengths"}


@pytest.mark.slow
def test_compare_runs_nuts_on_points(tmp_path, capsys):
    """NUTS against FSBM, Laplace, SVI and Pathfinder on tracker points: on 60 points for 16
    parameters the noise level's posterior lies above its MLE (biased low), where Laplace's
    joint mode stays; FSBM's marginal expansion (compare's default here) and SVI's Gaussian find
    it; Pathfinder's (an L-BFGS curvature from a few steps: its sds 0.75-0.99
    NUTS's on this design, k-hat 0.68 at 4 x 1000 draws) is reported beside them."""
    out = tmp_path / "cmp"
    args = ["compare", str(TRACKER), "--chains", "2", "--warmup", "300", "--draws", "300"]
    assert main([*args, "--engines", "laplace,svi,pathfinder,flow", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "SVI (" in printed and "Laplace (" in printed and "Pathfinder (" in printed, printed
    assert "flow (" in printed, printed
    rep = json.loads((out / "compare.json").read_text())
    assert "lambda_points" in rep["param_names"]
    assert rep["nuts"]["diagnostics"]["divergences"] == 0
    # The kinematic and base means agree with FSBM's to a fraction of a posterior sd.
    z = rep["metrics"]["z_error"]
    assert max(abs(z[n]) for n in (*six_dof_arm().free, *BASE_NAMES)) < 0.5, z
    engines = ["fsbm", "laplace", "svi", "pathfinder", "flow"]
    assert set(rep["points"]["coverage"]) == {*engines, "nuts"}
    assert list(rep["engines"]) == engines
    flow = rep["engines"]["flow"]  # scored by its own density over its own draws
    assert flow["metrics"]["psis_khat"] == flow["diagnostics"]["psis_khat"] < 0.7, flow
    assert max(abs(v) for v in flow["metrics"]["z_error"].values()) < 0.3, flow["metrics"]
    pathfinder = rep["engines"]["pathfinder"]
    assert pathfinder["diagnostics"]["paths_at_maxiter"] == 0
    assert len(pathfinder["diagnostics"]["elbo"]) == 4 and pathfinder["seconds"] > 0
    assert np.isfinite(pathfinder["metrics"]["psis_khat"]), pathfinder["metrics"]
    assert rep["engines"]["fsbm"]["metrics"] == rep["metrics"]
    svi = rep["engines"]["svi"]
    assert svi["seconds"] > 0 and svi["diagnostics"]["psis_khat"] < 0.7
    assert svi["metrics"]["psis_khat"] < 0.7
    z_noise = {
        e: abs(rep["engines"][e]["metrics"]["z_error"]["lambda_points"]) for e in rep["engines"]
    }
    assert max(z_noise["svi"], z_noise["fsbm"]) < 0.5 < z_noise["laplace"], z_noise
    assert "lengths" not in rep  # no lengths to cover
    assert (out / "coverage_points.png").is_file()


@pytest.mark.slow
def test_identify_points_sees_the_base():
    ds = load_dataset(TRACKER)
    ident = identifiability(ds)
    assert ident.names[-6:] == BASE_NAMES
    assert "gamma6" in ident.no_effect  # the probe lies on the last joint axis
    advice = free_set_advice(ds, ident)
    assert advice["free_rank"] == 15 and advice["not_identifiable"] == []
    # Points alone have a regression: its RMS 3-D error on held-out points is 20-odd um.
    assert advice["rms_mm"]["verification"] < 2 * np.sqrt(3) * NOISE_M * 1e3
    # d1 moves every point along the base z axis, as base_tz does: not separable.
    with_d1 = ds.with_arm(ds.arm.with_free((*ds.arm.free, "d1")))
    advice = free_set_advice(with_d1, identifiability(with_d1))
    assert {"d1", "base_tz"} <= set(advice["not_identifiable"])


def test_validation_of_a_point_design_centres_the_base_prior(tmp_path):
    problem = load_problem("six-dof-tracker")
    assert problem.model.keys == ("points",)
    base = problem.prior.to_posterior().block("base")
    # About the design's own placement (the truth lies within ~mm of it), 0.05 rad / 0.05 m.
    np.testing.assert_allclose(base.mean[3:], TRACKER_BASE[3:], atol=5e-3)
    np.testing.assert_allclose(base.sd, 0.05)
    wide = _edit(tmp_path, "dataset.toml", "[prior]", "[prior]\nbase_rotation_sd_rad = 1.0")
    with pytest.raises(DataError, match="too wide to validate on"):
        load_problem(str(wide))


def _edit(tmp_path, file, old, new):
    return edited_dataset(tmp_path, "six-dof-tracker", file, old, new)


FIRST = "1,2233.416420304004,"


@pytest.mark.parametrize(
    ("file", "old", "new", "message"),
    [
        ("points.csv", FIRST, "1,nan,", r"points.csv, row 2, column x: nan"),
        ("points.csv", "\n2,", "\n1,", r"points.csv, row 3, column point: point 1 is already"),
        ("points.csv", "q5,q6\n", "q5\n", r"points.csv: header is point,x,y,z,q1,q2,q3,q4,q5;"),
        (
            "dataset.toml",
            'angle_unit = "deg"',
            'angle_unit = "rad"',
            r"points.csv, row 2, column q2: 162.16\d* exceeds 2 pi, but readings are declared in "
            r'rad \(set \[points\] angle_unit = "deg"\?\)',
        ),
        (
            "dataset.toml",
            "verification_points = [41,",
            "verification_points = [99, 41,",
            r"\[split\] verification_points \[99\] are not in points.csv",
        ),
        (
            "dataset.toml",
            "verification_points = [",
            "verification_points = [" + ", ".join(str(i) for i in range(1, 41)) + ", ",
            r"the calibration split of the points is empty",
        ),
        ("dataset.toml", 'unit = "mm"', 'unit = "inch"', r"\[points\]: unit = 'inch'"),
        (
            "dataset.toml",
            'file = "points.csv"',
            'file = "pts.csv"',
            r"\[points\] file = 'pts.csv': .*pts.csv is not a file",
        ),
        ("dataset.toml", "[points]", "[points]\nscale = 2", r"unknown key\(s\) scale in \[points"),
        (
            "dataset.toml",
            "[points]",
            '[artifact]\nfile = "artifact.csv"\n[points]',
            r"\[artifact\] and \[readings\] go together; \[readings\] is missing",
        ),
        (
            "dataset.toml",
            "sigma_points_mm = 0.02",
            "sigma_points_mm = 0.02\nsigma_mm = 1.0",
            r"\[prior\] sigma_mm only apply to \[artifact\] lengths",
        ),
    ],
)
def test_bad_point_files_name_the_place(tmp_path, file, old, new, message):
    folder = _edit(tmp_path, file, old, new)
    with pytest.raises(DataError, match=message):
        load_dataset(folder)


def test_no_measurements_and_stray_point_settings(tmp_path):
    folder = _edit(tmp_path, "dataset.toml", "[points]", "[unused]")
    text = (folder / "dataset.toml").read_text()
    start = text.index("[unused]")
    (folder / "dataset.toml").write_text(text[:start])
    with pytest.raises(DataError, match=r"no measurements: give \[artifact\] \+ \[readings\]"):
        load_dataset(folder)
    paper = tmp_path / "paper"
    shutil.copytree(BUNDLED["paper"], paper)
    text = (paper / "dataset.toml").read_text()
    (paper / "dataset.toml").write_text(text.replace("[prior]", "[prior]\nsigma_points_mm = 1", 1))
    with pytest.raises(DataError, match=r"sigma_points_mm only apply to \[points\]"):
        load_dataset(paper)


def test_cli_bad_points_file_is_one_line(tmp_path, capsys):
    folder = _edit(tmp_path, "points.csv", FIRST, "1,abc,")
    out = tmp_path / "out"
    assert main(["calibrate", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "points.csv, row 2, column x: 'abc' is not a number" in err[0]
    assert not out.exists()
    assert main(["calibrate", str(TRACKER), "--prior-sigma-mm", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "sigma_mm do not apply to this model (kinds points)" in err and not out.exists()


def test_a_given_mle_is_reused_and_the_sensitivity_study(tmp_path):
    ds = load_dataset(TRACKER)
    cal = calibrate(ds)
    wider = calibrate(ds, mle=cal.mle, sigma_points_mm=0.05, sigma_points_halfrange_mm=0.04)
    assert wider.mle is cal.mle
    assert wider.prior.names == cal.prior.names and not np.allclose(wider.prior.cov, cal.prior.cov)
    assert not np.array_equal(wider.fsbm.mean, cal.fsbm.mean)  # the prior enters the update
    rows = sensitivity(ds, rhos=(0.0, 0.5), sigma_factors=(0.5, 1.5))
    # 0.5 x 0.02 mm is not above the 0.01 mm half-range: skipped; 1.5 x is run.
    assert [r["vary"] for r in rows] == ["rho", "rho", "sigma_points_mm", "sigma_points_mm"]
    assert "skipped" in rows[2] and rows[3]["value"] == pytest.approx(0.03)
    assert set(rows[3]["fsbm"]) == {"points"} and rows[3]["prior"] == {}
    held = [r["fsbm"]["points"]["verification"]["rms_mm"] for r in (rows[0], rows[3])]
    assert held[0] == pytest.approx(held[1], rel=0.05)  # the noise prior barely moves the mean


def test_an_instrument_turned_half_a_turn_is_recovered():
    # The rotation vector's chart is regular at |omega| = pi (singular only at 2 pi).
    arm = six_dof_arm()
    rot = Rotation.from_euler("xyz", [3.0, -2.0, 180.0], degrees=True)
    base = np.r_[rot.as_rotvec(), 2.1, -0.8, 0.35]
    q, xyz = simulate_points(arm, TRACKER_TRUE_DEVIATION, base, 40, NOISE_M, seed=5)
    model = point_model(arm)
    prior = make_prior(model, sigma_points_mm=0.02, sigma_points_halfrange_mm=0.01)
    data = {"points": PointData.from_arrays(q, xyz)}
    post = fit_fsbm(model, data, prior, mle=fit_mle(model, data))
    omega = np.array(post.marginal(BASE_NAMES[:3]).mean)
    assert np.linalg.norm(omega) > 0.99 * np.pi
    assert (Rotation.from_rotvec(omega) * rot.inv()).magnitude() < 5e-5
    est = post.marginal(arm.free)
    assert np.max(np.abs((est.mean - TRACKER_TRUE_DEVIATION) / est.sd)) < 4
