"""A six-joint (UR5-like) arm, written in the dataset format, calibrated end to end."""

import json

import numpy as np
import pytest

from bayesarm import calibrate, load_dataset, make_prior, model_for, predict
from bayesarm.cli import main
from bayesarm.datasets.simulate import write_simulated_dataset

from helpers import length_model, six_joint_arm

# The lengths err by the encoder noise alone (~1.2 um): a noise prior around 0.02 mm would be
# 10 of its sds off, which calibrate warns about (workflows.calibration_warnings.FAR_NOISE_SD).
PRIOR = "length_sd_mm = 1.0\nangle_sd_rad = 0.002\nsigma_mm = 0.002\nsigma_halfrange_mm = 0.001"


@pytest.mark.slow  # a six-joint campaign simulated and calibrated, ~30 s a convention
@pytest.mark.parametrize("convention", ["generalized-dh", "modified-dh"])
def test_six_joint_dataset_recovers_the_true_deviations(tmp_path, convention):
    arm = six_joint_arm(convention=convention)
    prior = make_prior(
        length_model(arm),
        length_sd_mm=1.0,
        angle_sd_rad=0.002,
        sigma_mm=0.02,
        sigma_halfrange_mm=0.01,
    )
    truth = np.random.default_rng(3).multivariate_normal(prior.mean, prior.cov)[:-1]
    folder = write_simulated_dataset(tmp_path / "six", arm, truth, prior_toml=PRIOR)
    ds = load_dataset(folder)
    assert ds.arm.num_joints == 6 and ds.num_configurations == 25
    assert ds.arm.convention == convention

    cal = calibrate(ds)
    assert not cal.warnings, cal.warnings
    post = cal.fsbm
    z = (post.deviation - truth) / post.block("deviation").sd
    assert np.all(np.abs(z) < 4), dict(zip(post.names, z.round(2), strict=False))
    # Calibration shrinks the length errors from the nominal arm's to the noise level.
    nominal = cal.predictions["nominal"]["lengths"]["verification"].rms_error()
    calibrated = cal.predictions["fsbm"]["lengths"]["verification"].rms_error()
    assert calibrated < 0.1 * nominal
    # Bounds on verification lengths hold at about their level (+-2 sd: 95.4 %).
    assert predict(model_for(ds), post, ds.lengths("verification")).coverage() > 0.85

    assert main(["calibrate", str(folder), "--out", str(tmp_path / "out")]) == 0
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["param_names"] == [*arm.free, "lambda"]
