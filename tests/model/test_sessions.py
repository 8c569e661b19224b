"""Measurement sessions: re-homed joint zeros and a moved base frame as random effects, and
predictions for a new session that carry the between-session variance."""

import json
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesarm import DataError, calibrate, fit_mle, load_dataset, model_for, prior_for
from bayesarm.datasets.recipes import TRACKER_BASE, TRACKER_TRUE_DEVIATION, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_points
from bayesarm.model.sessions import Sessions

NOISE_M = 20e-6
TAU = 0.5e-3  # the between-session sd simulated, and the prior's (rad for offsets, m for base)
PRIOR = (
    "sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n"
    "session_offset_sd_mrad = 0.5\nsession_base_rotation_sd_mrad = 0.5\n"
    "session_base_translation_sd_mm = 0.5\n"
)


def _sessions(num_new: int, seed: int = 3, cal_points: int = 40, new_points: int = 25):
    """day1 (calibration, no effects: the arm's own zeros) and ``num_new`` later days with
    joint offsets and base motions drawn at TAU."""
    rng = np.random.default_rng(seed)
    out = [("day1", cal_points, None, None)]
    for k in range(num_new):
        out.append((f"day{k + 2}", new_points, TAU * rng.standard_normal(6),
                    TAU * rng.standard_normal(6)))  # fmt: skip
    return out


def _write(folder, sessions, held, extra=""):
    write_simulated_points(
        folder, six_dof_arm(), TRACKER_TRUE_DEVIATION, TRACKER_BASE, noise_m=NOISE_M, seed=11,
        prior_toml=PRIOR, name="six-dof-sessions", sessions=sessions, verification_sessions=held,
    )  # fmt: skip
    if extra:
        path = folder / "dataset.toml"
        path.write_text(path.read_text() + extra)
    return folder


def _fk_points(arm, deviation, q, motion):
    """The arm's 4x4-transform FK (not the model's code) at joints ``q``, the base frame moved
    by ``motion``, then placed by TRACKER_BASE."""
    p = np.asarray(arm.positions(deviation, q))
    p = p @ Rotation.from_rotvec(motion[:3]).as_matrix().T + motion[3:]
    rot = Rotation.from_rotvec(TRACKER_BASE[:3]).as_matrix()
    return p @ rot.T + TRACKER_BASE[3:]


def test_session_effects_move_the_joints_and_the_base_frame(tmp_path):
    """The model's prediction with a session's effects set equals an independent FK of the arm
    at the readings plus the offsets, the base frame moved; the other session's points see
    none of it."""
    arm = six_dof_arm()
    offsets = 1e-3 * np.array([1, -2, 0.5, 3, -1, 2])
    motion = np.r_[2e-3, -1e-3, 3e-3, 1e-3, 0, 2e-3]
    ds = load_dataset(_write(tmp_path, [("a", 12, None, None), ("b", 12, offsets, motion)], ["b"]))
    model = model_for(ds)
    assert model.terms[0].kind.sessions == Sessions(("a", "b"))
    data = model.check_data(ds.measurements("all"))
    blocks = model.split(np.zeros(model.num_params))
    blocks["deviation"][:] = TRACKER_TRUE_DEVIATION
    blocks["base"][:] = TRACKER_BASE
    blocks["session_offsets"][6:] = offsets
    blocks["session_base"][6:] = motion
    x = jnp.asarray(model.layout.join(blocks))
    predicted = np.stack(model.predict(x, data)["points"], -1)
    q = np.asarray(data["points"].angles)
    b = np.asarray(data["points"].session) == 1
    assert b.sum() == 12
    expected = _fk_points(arm, TRACKER_TRUE_DEVIATION, q[b] + offsets, motion)
    np.testing.assert_allclose(predicted[b], expected, atol=1e-12)
    expected = _fk_points(arm, TRACKER_TRUE_DEVIATION, q[~b], np.zeros(6))
    np.testing.assert_allclose(predicted[~b], expected, atol=1e-12)
    # and the data, simulated with the effects, sit on those predictions within the noise
    measured = np.asarray(data["points"].xyz)
    assert np.sqrt(np.mean((measured - predicted) ** 2)) < 2 * NOISE_M


def test_session_blocks_names_units_and_prior(tmp_path):
    ds = load_dataset(_write(tmp_path, _sessions(2), ["day3"]))
    model = model_for(ds)
    offsets = model.layout.block("session_offsets")
    assert offsets.kind == "random" and offsets.names[:2] == ("q1@day1", "q2@day1")
    assert len(offsets.names) == 18 and set(offsets.units) == {"rad"}
    base = model.layout.block("session_base")
    assert base.names[:4] == ("base_rx@day1", "base_ry@day1", "base_rz@day1", "base_tx@day1")
    p = prior_for(ds, model)
    np.testing.assert_allclose(p.sd[model.layout.indices(offsets.names)], TAU)
    np.testing.assert_allclose(p.sd[model.layout.indices(base.names)], TAU)
    np.testing.assert_allclose(p.mean[model.layout.indices(base.names)], 0.0)
    # the split: every point of day3 is verification
    assert ds.point_data("verification").num_points == 25
    assert set(np.asarray(ds.point_data("verification").session)) == {2}


@pytest.mark.slow
def test_a_fit_from_data_alone_holds_the_effects_at_zero(tmp_path):
    ds = load_dataset(_write(tmp_path, _sessions(2), ["day3"]))
    model = model_for(ds)
    mle = fit_mle(model, ds.measurements("calibration"))
    held = model.held_by_fits
    assert held.sum() == 3 * 6 + 3 * 6  # three sessions' joint offsets and base motions
    np.testing.assert_array_equal(mle.mean[held], 0.0)
    assert mle.cov is None and "random effects" in mle.diagnostics["information"]
    assert mle.diagnostics["at_lower_bound"] == []


def _held_out(cal, belief="fsbm"):
    pred = cal.predict(cal.beliefs[belief], belief)["points"]["verification"]
    return pred.coverage(), pred.rms_error()


@pytest.fixture(scope="module")
def new_days(tmp_path_factory):
    """Calibrated on day1; six later days held out."""
    folder = tmp_path_factory.mktemp("sessions")
    sessions = _sessions(6)
    held = [s[0] for s in sessions[1:]]
    on = calibrate(load_dataset(_write(folder / "on", sessions, held)))
    no_model = "[sessions]\noffsets = false\nbase = false\n"
    off = calibrate(load_dataset(_write(folder / "off", sessions, held, no_model)))
    return on, off


@pytest.mark.slow
def test_bounds_for_a_new_session_carry_the_between_session_variance(new_days):
    """Joint zeros and the base frame moved by 0.5 mrad / 0.5 mm between days (25x the noise):
    without the session model the bounds of the other days cover a small fraction of their
    coordinates; with it, about the nominal 95 %, and the calibration day's own stay honest."""
    on, off = new_days
    cover_on, rms_on = _held_out(on)
    cover_off, rms_off = _held_out(off)
    assert cover_off < 0.5, cover_off
    assert 0.88 <= cover_on <= 0.995, cover_on
    assert rms_on == pytest.approx(rms_off, rel=0.05)  # the means: the arm's own values
    cal = on.predict(on.fsbm, "fsbm")["points"]["calibration"].coverage()
    assert 0.9 <= cal <= 1.0


@pytest.mark.slow
def test_the_report_names_each_session(new_days, tmp_path):
    from bayesarm.report import calibration_report, format_summary

    on, _ = new_days
    rep = calibration_report(on)
    table = rep["fsbm"]["points"]["by_session"]
    assert list(table["calibration"]) == ["day1"]
    assert list(table["verification"]) == [f"day{k}" for k in range(2, 8)]
    assert sum(r["num"] for r in table["verification"].values()) == 150
    json.dumps(rep)
    text = format_summary(on)
    assert "by session" in text and "day7" in text
    # the effects are counted, not listed, in the printout (all of them are in report.json)
    assert "and 84 random effects (session_offsets 42, session_base 42: report" in text  # 7 x 12
    assert "q1@day2" not in text
    assert "q1@day2" in rep["fsbm"]["mean"]
    assert rep["dataset"]["sessions"][0] == "day1"


@pytest.mark.parametrize(
    "edit, message",
    [
        ("[sessions]\noffsets = 3\n", "[sessions] offsets must be true, false or a list"),
        ("[sessions]\noffsets = ['elbow']\n", "elbow are not movable joints"),
        ("[sessions]\nbase = 'yes'\n", "[sessions] base must be true or false"),
        ("[sessions]\nrehome = true\n", "rehome"),
    ],
)
def test_bad_session_settings_name_the_key(tmp_path, edit, message):
    folder = _write(tmp_path, _sessions(1), ["day2"], edit)
    with pytest.raises(DataError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_dataset(folder)


def test_bad_session_labels_name_the_place(tmp_path):
    folder = _write(tmp_path, _sessions(1), ["day2"])
    toml = folder / "dataset.toml"
    toml.write_text(toml.read_text().replace('["day2"]', '["day9"]'))
    with pytest.raises(DataError, match=r"verification_sessions \['day9'\] are not sessions"):
        load_dataset(folder)
    toml.write_text(toml.read_text().replace('["day9"]', '["day2"]'))
    csv = folder / "points.csv"
    lines = csv.read_text().splitlines()
    lines[3] = lines[3].rsplit(",", 1)[0] + ", "
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match=r"points.csv, row 4, column session: empty"):
        load_dataset(folder)


@pytest.mark.slow
def test_the_cli_reports_sessions_in_one_run(tmp_path):
    folder = _write(tmp_path / "data", _sessions(1), ["day2"])
    out = tmp_path / "out"
    run = subprocess.run(
        [sys.executable, "-m", "bayesarm.cli", "calibrate", str(folder), "--out", str(out),
         "--exact", "never"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert "by session" in run.stdout and "day2" in run.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["fsbm"]["points"]["by_session"]["verification"]["day2"]["num"] == 25


@pytest.mark.slow
def test_several_calibration_sessions_measure_the_between_session_sd(tmp_path):
    """Eight days with effects at 1.5 mrad / 1.5 mm (three times the stated 0.5), four used for
    calibration: empirical Bayes moves the sds towards the simulated ones (the stated value
    counts as one session) and the four held-out days' bounds cover most of their
    coordinates (with the stated sds they could not: the effects are 3x larger)."""
    rng = np.random.default_rng(8)
    tau = 1.5e-3
    days = [(f"day{k + 1}", 20, tau * rng.standard_normal(6), tau * rng.standard_normal(6))
            for k in range(8)]  # fmt: skip
    cal = calibrate(load_dataset(_write(tmp_path, days, [d[0] for d in days[4:]])))
    between = cal.fsbm.diagnostics["between_session_sd"]
    assert between["sessions"] == 4
    assert 1.0 < between["session_offset_sd_mrad"]["estimated"] < 2.0
    for key in ("session_base_rotation_sd_mrad", "session_base_translation_sd_mm"):
        assert 0.7 < between[key]["estimated"] < 2.0
    cover, _ = _held_out(cal)
    assert cover >= 0.85, cover
    assert not any("+16 prior sds" in w or "MLE noise level" in w for w in cal.warnings)
    assert any("between-session sds estimated from the 4" in w for w in cal.warnings)


@pytest.mark.slow
def test_leave_one_session_out_predicts_each_day_from_the_others(tmp_path):
    """Three days at 0.5 mrad / 0.5 mm: each held out in turn, its bounds from the other two
    (the sds estimated from them) cover most of its coordinates; the folds' own calibration
    figures stand beside them."""
    from bayesarm import leave_one_session_out

    ds = load_dataset(_write(tmp_path, _sessions(2, cal_points=25), ["day3"]))
    rows = leave_one_session_out(ds)
    assert [r["session"] for r in rows] == ["day1", "day2", "day3"]
    assert [r["held_out"]["num"] for r in rows] == [25, 25, 25]
    assert all(r["between_session_sd"]["sessions"] == 2 for r in rows)
    assert np.mean([r["held_out"]["coverage"] for r in rows]) >= 0.85
    assert all(r["calibration"]["coverage"] >= 0.85 for r in rows)
    with pytest.raises(DataError, match="two or more sessions"):
        leave_one_session_out(load_dataset("six-dof-tracker"))


@pytest.mark.slow
def test_nuts_draws_a_held_out_sessions_effects_from_their_prior(tmp_path):
    """A session without calibration data leaves its effects' posterior at their prior: NUTS
    samples the rest and draws those exactly (R-hat of prior-only dimensions sampled by NUTS
    was what failed the PR2 session run's diagnostics, 1.011 for torso_lift_joint@day2)."""
    import jax

    from bayesarm import fit_nuts

    ds = load_dataset(_write(tmp_path, _sessions(2), ["day3"]))
    cal = calibrate(ds)
    run = fit_nuts(jax.random.PRNGKey(0), cal.model, cal.data, cal.prior, fsbm=cal.fsbm,
                   num_chains=2, num_warmup=150, num_samples=150)  # fmt: skip
    held = [n for n in cal.model.names if n.endswith("@day3")]
    # day3's effects, and the last joint's zero on the other days (the probe sits on its axis:
    # turning it moves nothing the tracker sees)
    assert set(run.diagnostics["prior_only"]) == {*held, "q6@day1", "q6@day2"}
    index = cal.model.layout.indices(held)
    draws = run.draws.reshape(-1, cal.model.num_params)[:, index]
    np.testing.assert_allclose(draws.std(axis=0), TAU, rtol=0.25)
    assert abs(draws.mean(axis=0)).max() < 4 * TAU / np.sqrt(300)
    assert run.draws.shape == (2, 150, cal.model.num_params)
    informed = [i for i, n in enumerate(cal.model.names) if n not in held]
    assert np.all(run.draws.reshape(-1, cal.model.num_params)[:, informed].std(axis=0) > 0)


@pytest.mark.slow
def test_the_marginal_expansion_finds_its_maximum_with_session_effects():
    """The realistic example under the marginal expansion: from the MLE (effects held at zero)
    its Newton polish stopped at a scaled gradient of 8.5 ("maximum was not found"); it now
    starts from the effects' mode, as the MLE's expansion does."""
    import bayesarm

    cal = bayesarm.calibrate(bayesarm.load_dataset("pr2-mocap"), expansion="marginal")
    assert cal.fsbm.engine == "fsbm-marginal"
    assert cal.predictions["fsbm"]["points"]["verification"].coverage() >= 0.9
