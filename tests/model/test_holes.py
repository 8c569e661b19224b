"""Certified holes: each hole off its certificate by an error shared by every configuration."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from bayesarm import DataError, calibrate, load_dataset, model_for, prior_for
from bayesarm.cli import main
from bayesarm.datasets.recipes import TRACKER_TRUE_DEVIATION, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_dataset
from bayesarm.model.holes import HoleErrors
from bayesarm.report import format_summary

PRIOR = "sigma_mm = 0.01\nsigma_halfrange_mm = 0.009\n"
HOLE_SD_MM = 0.01  # 10 um certificate errors on an arm read to ~1 um


def _write(folder: Path, errors: str = "", hole_sd=HOLE_SD_MM, configs=30) -> Path:
    write_simulated_dataset(
        folder, six_dof_arm(), TRACKER_TRUE_DEVIATION, num_configs=configs, num_holes=5, seed=8,
        prior_toml=PRIOR, hole_errors_mm=hole_sd,
    )  # fmt: skip
    if errors:
        with (folder / "dataset.toml").open("a") as fh:
            fh.write(f"[errors]\n{errors}\n")
    return folder


def test_a_length_is_the_true_holes_distance(tmp_path):
    """With the holes' errors set, the model's residual is the distance of the moved holes less
    the arm's distance (an independent FK): the certified length plays no part."""
    ds = load_dataset(_write(tmp_path, "certificate_sd_mm = 0.01", configs=3))
    model = model_for(ds)
    kind = model.terms[0].kind
    assert kind.holes == HoleErrors((1, 2, 3, 4, 5), 0.01)
    assert model.layout.block("holes").names[:4] == ("hole1.x", "hole1.y", "hole1.z", "hole2.x")
    data = model.check_data(ds.measurements("all"))
    rng = np.random.default_rng(0)
    delta = 1e-4 * rng.standard_normal((5, 3))
    blocks = model.split(np.zeros(model.num_params))
    blocks["deviation"][:] = TRACKER_TRUE_DEVIATION
    blocks["holes"][:] = delta.ravel()
    x = jnp.asarray(model.layout.join(blocks))
    residual = np.asarray(model.residuals(x, data)["lengths"][0])
    d = data["lengths"]
    arm = six_dof_arm()
    pa = np.asarray(arm.positions(TRACKER_TRUE_DEVIATION, np.asarray(d.angles_a)))
    pb = np.asarray(arm.positions(TRACKER_TRUE_DEVIATION, np.asarray(d.angles_b)))
    holes = dict(zip(ds.hole_ids.tolist(), ds.holes, strict=True))
    true_a = np.array([holes[h] for h in d.hole_a]) + delta[np.asarray(d.hole_a) - 1]
    true_b = np.array([holes[h] for h in d.hole_b]) + delta[np.asarray(d.hole_b) - 1]
    want = np.linalg.norm(true_a - true_b, axis=-1) - np.linalg.norm(pa - pb, axis=-1)
    np.testing.assert_allclose(residual, want, atol=1e-12)
    prior_sd = np.sqrt(np.diag(prior_for(ds, model).cov))
    assert np.allclose(prior_sd[model.layout.slice("holes")], 1e-5)


@pytest.mark.parametrize(
    ("errors", "message"),
    [
        ("certificate_sd_mm = -0.01", "certificate_sd_mm (the sd of a certified hole coordinate"),
        ('certificate_sd_mm = "small"', "must be a positive number"),
    ],
)
def test_bad_certificate_settings_are_one_line(tmp_path, capsys, errors, message):
    folder = _write(tmp_path / "data", errors, configs=2)
    with pytest.raises(DataError, match=r"\[errors\] certificate_sd_mm"):
        load_dataset(folder)
    code = main(["calibrate", str(folder), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


def test_a_certificate_needs_an_artifact(tmp_path):
    from bayesarm.datasets.recipes import TRACKER_BASE
    from bayesarm.datasets.simulate import write_simulated_points

    folder = write_simulated_points(
        tmp_path, six_dof_arm(), TRACKER_TRUE_DEVIATION, TRACKER_BASE, num_points=12,
        num_verification=2,
    )  # fmt: skip
    with (folder / "dataset.toml").open("a") as fh:
        fh.write("[errors]\ncertificate_sd_mm = 0.01\n")
    with pytest.raises(DataError, match="these data have no artifact"):
        load_dataset(folder)


@pytest.mark.slow
@pytest.mark.parametrize("error_model", ["iid", "seating"])
def test_hole_errors_make_the_deviations_honest(tmp_path, error_model):
    """10 um certificate errors on a ~1 um arm: without the holes' errors the deviations are
    too sure of themselves (z RMS 2.3 under iid, 1.6 under seating, measured); with them their
    z-scores are those of a calibrated posterior and the held-out lengths are predicted better
    (7 um RMS against 11-12)."""
    base = load_dataset(_write(tmp_path)).with_error_model(error_model)
    z, rms = {}, {}
    for cert in (None, HOLE_SD_MM):
        cal = calibrate(base.with_error_model(None, certificate_sd_mm=cert))
        idx = cal.model.layout.slice("deviation")
        dev = (cal.fsbm.mean[idx] - TRACKER_TRUE_DEVIATION) / cal.fsbm.sd[idx]
        z[cert] = float(np.sqrt(np.mean(dev**2)))
        rms[cert] = cal.predictions["fsbm"]["lengths"]["verification"].rms_error()
        assert cal.predictions["fsbm"]["lengths"]["verification"].coverage() >= 0.95
        if cert is not None:
            text = format_summary(cal)
            assert "holes (um off the certificate" in text and "hole5" in text
            assert "and 15 random effects (holes 15: report.json)" in text
    assert z[None] > 1.5 and z[HOLE_SD_MM] < 1.3, z
    assert rms[HOLE_SD_MM] < 0.75 * rms[None], rms
