"""Several markers of a rigid body on the arm's end: each its own unknown point in the tip link,
the reference marker the arm's tool point."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesarm import DataError, calibrate, load_dataset, model_for
from bayesarm.datasets.recipes import TRACKER_BASE, TRACKER_TRUE_DEVIATION, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_points
from bayesarm.datasets.urdf import read_urdf_arm
from bayesarm.model.markers import Markers

NOISE_M = 20e-6
PRIOR = "sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n"
MARKERS = [("A", (0.0, 0.0, 0.0)), ("B", (0.08, 0.0, 0.02)), ("C", (0.0, 0.06, 0.03))]
PR2 = Path(__file__).parents[1] / "data" / "urdf" / "pr2_right_arm.urdf"


def _write(folder, markers=MARKERS, missing=0.2, extra="", **options):
    options = dict(num_points=25, num_verification=10, seed=4) | options
    write_simulated_points(
        folder, six_dof_arm(), TRACKER_TRUE_DEVIATION, TRACKER_BASE, noise_m=NOISE_M,
        prior_toml=PRIOR, name="six-dof-markers", markers=markers, missing=missing, **options,
    )  # fmt: skip
    if extra:
        path = folder / "dataset.toml"
        path.write_text(path.read_text() + extra)
    return folder


def _placed(points_in_base):
    rot = Rotation.from_rotvec(TRACKER_BASE[:3]).as_matrix()
    return points_in_base @ rot.T + TRACKER_BASE[3:]


@pytest.fixture(scope="module")
def marked(tmp_path_factory):
    ds = load_dataset(_write(tmp_path_factory.mktemp("markers")))
    return ds, calibrate(ds)


@pytest.mark.slow
def test_each_marker_is_the_arm_with_its_point_as_tool(tmp_path):
    """The model's prediction of a marker equals the arm's 4x4-transform FK with the tool point
    moved by the marker's offset (a DH arm and a URDF arm, with a session model too)."""
    dh = load_dataset(_write(tmp_path / "dh", missing=0.0))
    pr2 = read_urdf_arm(PR2, "base_footprint", "r_gripper_tool_frame", free=("tool.x",))
    days = [("day1", 6, None, None), ("day2", 6, None, None)]
    write_simulated_points(
        tmp_path / "urdf", pr2, np.zeros(1), TRACKER_BASE, prior_toml=PRIOR, markers=MARKERS,
        sessions=days, verification_sessions=["day2"], ranges=[[0, 0.3]] + [[-1.5, 1.5]] * 7,
    )  # fmt: skip
    for ds in (dh, load_dataset(tmp_path / "urdf")):
        model = model_for(ds)
        data = model.check_data(ds.measurements("all"))
        blocks = model.split(np.zeros(model.num_params))
        rng = np.random.default_rng(0)
        blocks["deviation"][:] = 1e-3 * rng.standard_normal(ds.arm.num_free)
        blocks["base"][:] = TRACKER_BASE
        blocks["markers"][:] = [0.05, -0.01, 0.02, 0.01, 0.04, -0.03]
        got = np.stack(model.predict(model.layout.join(blocks), data)["points"], axis=-1)
        points = data["points"]
        offsets = np.r_[np.zeros(3), blocks["markers"]].reshape(3, 3)
        for k in range(3):
            arm = dataclasses.replace(ds.arm, tool=ds.arm.tool + offsets[k])
            at = np.asarray(points.marker) == k
            want = _placed(np.asarray(arm.positions(blocks["deviation"], points.angles[at])))
            np.testing.assert_allclose(got[at], want, atol=1e-12)


def test_the_marker_block_names_units_and_prior(tmp_path):
    ds = load_dataset(_write(tmp_path, extra="[markers]\nreference = 'B'\n"))
    assert ds.markers == ("B", "A", "C")
    model = model_for(ds)
    assert model.terms[0].kind.markers == Markers(("B", "A", "C"))
    block = model.layout.block("markers")
    assert block.names == ("x@A", "y@A", "z@A", "x@C", "y@C", "z@C")
    assert block.kind == "placement" and set(block.units) == {"m"}
    ids = model.terms[0].kind.ids(ds.point_data("all"))  # InferenceData coordinates: unique
    assert "p1.B" in ids and "p1.A" in ids and len(set(ids)) == len(ids)
    from bayesarm import prior_for

    sd = dict(zip(model.names, prior_for(ds, model).sd, strict=True))
    assert sd["x@A"] == sd["z@C"] == pytest.approx(0.2)  # marker_sd_mm = 200 by default
    toml = tmp_path / "dataset.toml"
    toml.write_text(toml.read_text().replace("[prior]\n", "[prior]\nmarker_sd_mm = 50\n"))
    ds = load_dataset(tmp_path)
    sd = dict(zip(model.names, prior_for(ds, model_for(ds)).sd, strict=True))
    assert sd["y@C"] == pytest.approx(0.05)


def test_the_registration_starts_at_the_markers(tmp_path):
    """The start (a registration of the nominal arm) puts every marker within the nominal arm's
    error of its point; a fit ends at it within its sds."""
    ds = load_dataset(_write(tmp_path, missing=0.0))
    model = model_for(ds)
    data = model.check_data(ds.measurements("calibration"))
    start = model.split(model.initial_point(data))["markers"].reshape(2, 3)
    truth = np.array([m for _, m in MARKERS[1:]])
    assert np.max(np.abs(start - truth)) < 5e-3  # the nominal arm is ~2 mm off


@pytest.mark.slow
def test_markers_calibrate_to_the_noise_level(marked):
    _, cal = marked
    truth = np.ravel([m for _, m in MARKERS[1:]])
    markers = cal.fsbm.block("markers")
    assert np.all(np.abs(markers.mean - truth) < 4 * markers.sd), (markers.mean, markers.sd)
    assert np.all(markers.sd < 20e-6)
    pred = cal.predictions["fsbm"]["points"]
    assert pred["verification"].rms_error() < 3 * NOISE_M
    assert 0.85 <= pred["verification"].coverage() <= 1.0


@pytest.mark.slow
def test_the_report_gives_every_marker(marked, tmp_path):
    from bayesarm.report import calibration_report, format_summary

    ds, cal = marked
    rep = calibration_report(cal)
    json.dumps(rep)
    table = rep["fsbm"]["points"]["by_marker"]
    assert set(table["calibration"]) == {"A", "B", "C"}
    assert sum(r["num"] for r in table["calibration"].values()) == ds.point_data().num_points
    assert rep["markers"]["reference"] == "A"
    point = rep["markers"]["point_mm"]
    np.testing.assert_allclose(point["A"], ds.arm.tool * 1e3)
    np.testing.assert_allclose(point["B"], 1e3 * (ds.arm.tool + MARKERS[1][1]), atol=0.02)
    assert rep["dataset"]["num_postures"] == {"calibration": 15, "verification": 10}
    text = format_summary(cal)
    assert "by marker" in text and "at 15 + 10 postures, 3 markers" in text
    line = next(x for x in text.splitlines() if x.startswith("markers (FSBM, mm from A"))
    x_b = float(line.split(": B ")[1].split()[0])
    assert x_b == pytest.approx(80.0, abs=0.02)


def test_one_marker_named_is_the_tool_point(tmp_path):
    ds = load_dataset(_write(tmp_path, markers=MARKERS[:1]))
    assert ds.markers == ()
    assert model_for(ds).terms[0].kind.markers is None


def _rows(folder):
    csv = folder / "points.csv"
    return csv, csv.read_text().splitlines()


def test_bad_marker_data_name_the_place(tmp_path):
    folder = _write(tmp_path, missing=0.0)
    csv, lines = _rows(folder)
    text = csv.read_text()
    csv.write_text(text + lines[1] + "\n")  # point 1, marker A again
    with pytest.raises(DataError, match=r"point 1 \(marker A\) is already measured in row 2"):
        load_dataset(folder)
    cells = lines[2].split(",")
    cells[4] = str(float(cells[4]) + 1.0)  # point 1, marker B, another reading of q1
    csv.write_text("\n".join([*lines[:2], ",".join(cells), *lines[3:]]) + "\n")
    with pytest.raises(DataError, match=r"row 3.*point 1's readings differ from row 2"):
        load_dataset(folder)
    csv.write_text(text)
    toml = folder / "dataset.toml"
    toml.write_text(toml.read_text() + "[markers]\nreference = 'D'\n")
    with pytest.raises(DataError, match=r"reference = 'D' is not a marker of points.csv"):
        load_dataset(folder)
    toml.write_text(toml.read_text().replace("reference = 'D'", "body = 'D'"))
    with pytest.raises(DataError, match="body"):
        load_dataset(folder)


def test_markers_need_points():
    ds = load_dataset(None)
    with pytest.raises(DataError, match="sessions or markers given, but no points"):
        dataclasses.replace(ds, markers=("A", "B"))
