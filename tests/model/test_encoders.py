"""Encoder harmonics: the readings' periodic errors, their prediction (an independent FK at the
moved joints), the settings' checks, and a calibration that finds them."""

import dataclasses
import tomllib

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesarm import DataError, calibrate, load_dataset, model_for
from bayesarm.datasets.recipes import TRACKER_BASE, TRACKER_TRUE_DEVIATION, pr2_arm, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_points
from bayesarm.model.encoders import EncoderErrors, encoder_errors_for
from bayesarm.model.registry import model_variants_for

#: The true harmonics (rad): joints 1-6, harmonics 1 and 2, (sine, cosine) terms.
TRUE = np.zeros((6, 2, 2))
TRUE[1, 0] = [400e-6, -250e-6]  # the shoulder: an eccentric disc, 0.47 mrad
TRUE[2, 0] = [-300e-6, 200e-6]
TRUE[4, 1] = [150e-6, 100e-6]  # the wrist: twice per revolution
PRIOR = "sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n"


def _write(folder, encoder: str | None, num=80, held=40, seed=3, truth=TRUE):
    write_simulated_points(
        folder, six_dof_arm(), TRACKER_TRUE_DEVIATION, TRACKER_BASE, num_points=num + held,
        num_verification=held, noise_m=20e-6, seed=seed, prior_toml=PRIOR, name="encoders",
        encoder=((1, 2), truth),
    )  # fmt: skip
    if encoder is not None:
        with (folder / "dataset.toml").open("a") as fh:
            fh.write(f"[encoder]\n{encoder}")
    return folder


def test_the_prediction_is_the_arm_at_its_moved_joints(tmp_path):
    ds = load_dataset(_write(tmp_path, "harmonics = [1, 2]\njoints = ['q2', 'q3', 'q5']\n", 8, 2))
    model = model_for(ds)
    assert model.terms[0].kind.encoder == EncoderErrors(("q2", "q3", "q5"), (1, 2))
    block = model.layout.block("encoder")
    assert block.names[:4] == ("q2.sin1", "q2.cos1", "q2.sin2", "q2.cos2")
    assert block.kind == "kinematic" and set(block.units) == {"rad"}
    data = model.check_data(ds.measurements("all"))
    blocks = model.split(np.zeros(model.num_params))
    blocks["base"][:] = TRACKER_BASE
    blocks["deviation"][:] = TRACKER_TRUE_DEVIATION
    amp = np.random.default_rng(0).normal(0.0, 1e-3, (3, 2, 2))
    blocks["encoder"][:] = amp.ravel()
    got = np.stack(model.predict(model.layout.join(blocks), data)["points"], axis=-1)
    q = np.asarray(data["points"].angles)
    moved = q.copy()
    for i, j in enumerate((1, 2, 4)):
        for h, k in enumerate((1, 2)):
            moved[:, j] += amp[i, h, 0] * np.sin(k * q[:, j]) + amp[i, h, 1] * np.cos(k * q[:, j])
    p = np.asarray(ds.arm.positions(TRACKER_TRUE_DEVIATION, moved))
    want = p @ Rotation.from_rotvec(TRACKER_BASE[:3]).as_matrix().T + TRACKER_BASE[3:]
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert np.max(np.abs(p - np.asarray(ds.arm.positions(TRACKER_TRUE_DEVIATION, q)))) > 1e-4


def test_auto_takes_the_revolute_joints_that_move():
    arm = six_dof_arm()
    readings = np.random.default_rng(1).uniform(-1, 1, (20, 6))
    readings[:, 5] = 0.3  # the last joint never turns
    model, notes = encoder_errors_for(arm, readings, {}, "here")
    assert model == EncoderErrors(("q1", "q2", "q3", "q4", "q5"), (1,))
    assert "no harmonics for q6" in notes[0]
    chosen, notes = encoder_errors_for(arm, readings, {"joints": ["q6", "q1"]}, "here")
    assert chosen.joints == ("q6", "q1") and "readings of q6 do not change" in notes[0]


@pytest.mark.parametrize(
    "edit, message",
    [
        ("joints = 3\n", 'joints must be "auto" or a list of joint names'),
        ("joints = ['elbow']\n", "elbow are not movable joints"),
        ("harmonics = 1\n", "harmonics must be a list of positive integers"),
        ("harmonics = [0]\n", r"harmonics must be an integer >= 1, got 0"),
        ("harmonics = [1, 1]\n", "harmonics must be distinct integers from 1 to 32"),
        ("harmonics = [1.5]\n", "harmonics must be an integer >= 1, got 1.5"),
        ("order = 3\n", "order"),
    ],
)
def test_bad_encoder_settings_name_the_key(tmp_path, edit, message):
    folder = _write(tmp_path, edit, num=8, held=2)
    with pytest.raises(DataError, match=message.replace("[", r"\[").replace("]", r"\]")):
        model_for(load_dataset(folder))


def test_prismatic_joints_and_lengths_are_refused(tmp_path):
    arm = pr2_arm()
    with pytest.raises(DataError, match="torso_lift_joint are prismatic"):
        EncoderErrors(("torso_lift_joint",)).block(arm)
    with pytest.raises(DataError, match=r"\[encoder\] is a model of points"):
        dataclasses.replace(load_dataset(None), encoder_settings={})
    folder = _write(tmp_path, "", num=8, held=2)
    toml = folder / "dataset.toml"
    assert "[prior]\n" in toml.read_text()
    toml.write_text(toml.read_text().replace("[prior]\n", "[prior]\nencoder_sd_urad = 0\n"))
    with pytest.raises(DataError, match="encoder_sd_urad"):
        load_dataset(folder)


@pytest.mark.slow
def test_a_calibration_finds_the_harmonics(tmp_path):
    """Simulated with encoder harmonics: with the encoder model every harmonic is found within
    4 sd and the held-out points are predicted to the noise level and covered; without it they
    are not."""
    cal = calibrate(load_dataset(_write(tmp_path / "on", "harmonics = [1, 2]\n")))
    block = cal.fsbm.block("encoder")
    names = cal.model.layout.block("encoder").names
    truth = np.array([TRUE[int(n[1]) - 1, int(n[-1]) - 1, 0 if ".sin" in n else 1] for n in names])
    assert np.all(np.abs(block.mean - truth) < 4 * block.sd), (block.mean - truth) / block.sd
    assert block.sd[names.index("q2.sin1")] < 0.25 * 400e-6  # identified
    pred = cal.predictions["fsbm"]["points"]["verification"]
    off = calibrate(load_dataset(_write(tmp_path / "off", None)))
    pred_off = off.predictions["fsbm"]["points"]["verification"]
    assert pred.rms_error() < 0.5 * pred_off.rms_error(), (pred.rms_error(), pred_off.rms_error())
    assert pred.rms_error() < 1.5 * np.sqrt(3) * 20e-6  # a 3-D RMS: 20 um per coordinate
    assert 0.88 <= pred.coverage() <= 1.0
    from bayesarm.report import calibration_report, format_summary
    from bayesarm.report.calibration import calibrated_arm_toml

    rep = calibration_report(cal)
    assert rep["encoder"]["joints"]["q2"]["harmonic 1"]["amplitude_urad"] == pytest.approx(
        np.hypot(*block.mean[[names.index("q2.sin1"), names.index("q2.cos1")]]) * 1e6
    )
    assert "encoder (FSBM, urad): q1 harmonic 1: sin" in format_summary(cal)
    written = tomllib.loads(calibrated_arm_toml(cal))["encoder"]  # the arm file parses
    assert written["joints"]["q2"]["harmonic 1"] == rep["encoder"]["joints"]["q2"]["harmonic 1"]


@pytest.mark.slow
def test_compare_models_finds_harmonics_where_they_are_and_not_where_they_are_not(tmp_path):
    """compare-models with the encoder model toggled (the default list's variant): on data with
    harmonics the encoder model wins by PSIS-LOO, decisively, and by the evidence; on the same
    arm without them the geometric model is not beaten (the harmonics' 12 parameters buy
    nothing, and the evidence charges for them)."""
    from bayesarm import compare_models

    # LOO's refits are tested in tests/model/test_seating.py (CLI) and the default tier
    options = dict(num_chains=2, num_warmup=200, num_samples=200, loo_refits=0)
    with_harmonics = load_dataset(_write(tmp_path / "on", None))
    assert "iid+encoder" in model_variants_for(with_harmonics)
    found = compare_models(with_harmonics, ["iid", "iid+encoder"], **options)
    d = found.differences[("iid+encoder", "iid")]
    assert found.best == "iid+encoder" and d["elpd_diff"] > 2 * d["se"], d
    assert d["log_evidence_diff"] > 0, d
    without = load_dataset(_write(tmp_path / "off", None, truth=np.zeros_like(TRUE)))
    plain = compare_models(without, ["iid", "iid+encoder"], **options)
    d = plain.differences[("iid+encoder", "iid")]
    assert d["elpd_diff"] < 2 * d["se"] and d["log_evidence_diff"] < 0, d
