"""URDF arms end to end (issue 12): the bundled UR5e tracker dataset loads with free = "auto",
calibrates to the noise level with honest bounds on held-out points, writes a calibrated URDF
that reloads to the same predictions; a PR2 (prismatic torso) and artifact lengths on a URDF arm
calibrate too; bad [arm] tables fail with one line naming the file and key."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesarm import DataError, calibrate, load_dataset, make_prior, model_for
from bayesarm.analysis.identifiability import identifiability, prior_preference
from bayesarm.arms.urdf import UrdfArm
from bayesarm.cli import main
from bayesarm.cli.parser import BUNDLED_NAMES
from bayesarm.datasets import BUNDLED
from bayesarm.datasets.recipes import (
    TRACKER_BASE,
    ur5e_arm,
    ur5e_true_deviation,
    write_ur5e_tracker,
)
from bayesarm.datasets.simulate import (
    simulate_points,
    write_simulated_dataset,
    write_simulated_points,
)
from bayesarm.datasets.urdf import read_urdf_arm
from bayesarm.report.calibration import calibrated_arm_toml, calibration_report
from bayesarm.workflows.recommendation import KHAT_LIMIT, recommend

from helpers import assert_regenerated

UR5E = BUNDLED["ur5e-tracker"]
PR2 = Path(__file__).parents[1] / "data" / "urdf" / "pr2_right_arm.urdf"
NOISE_M = 20e-6


def test_bundled_names_match_the_cli():
    assert tuple(BUNDLED) == BUNDLED_NAMES


def test_ur5e_dataset_is_reproducible(tmp_path):
    write_ur5e_tracker(tmp_path)
    assert_regenerated(tmp_path, UR5E, ("dataset.toml", "points.csv", "ur5e.urdf"))


@pytest.mark.slow
def test_the_realistic_example_is_reproducible(tmp_path):
    from bayesarm.datasets.recipes import write_pr2_mocap

    write_pr2_mocap(tmp_path)
    files = ("dataset.toml", "points.csv", "pr2_right_arm.urdf")
    assert_regenerated(tmp_path, BUNDLED["pr2-mocap"], files)
    ds = load_dataset("pr2-mocap")
    assert ds.sessions == ("day1", "day2", "day3") and ds.verification_sessions == ("day3",)
    assert ds.markers == ("A", "B", "C") and ds.compliance_settings == {"joints": "auto"}
    assert all(f"tool.{c}" in ds.arm.free for c in "xyz")  # the unknown marker point
    model = model_for(ds)
    kind = model.terms[0].kind
    assert kind.sessions is not None and kind.markers is not None
    assert "r_shoulder_lift_joint" in kind.compliance.joints


def test_auto_free_is_a_maximal_identifiable_set_in_preference_order():
    ds = load_dataset(UR5E)
    arm = ds.arm
    assert isinstance(arm, UrdfArm) and arm.num_joints == 6
    full = ds.with_arm(arm.with_free(arm.parameter_names()))
    ident = identifiability(full, arm.parameter_names())
    base = [n for n in ident.names if n.startswith("base_")]
    # Full column rank, and nothing more can be added.
    assert len(arm.free) + 6 == ident.rank == ident.rank_of([*arm.free, *base])
    # Redundant with a preferred one, so held at nominal: the revolute joints' yaw about their
    # own z axis never wins over the offset (shoulder_pan/wrist_2 rotate about z).
    assert "wrist_2_joint.offset" in arm.free and "wrist_2_joint.yaw" not in arm.free
    # The first joint's deviations are the instrument placement's.
    assert not any(n.startswith("shoulder_pan_joint.") for n in arm.free)


def test_prior_sds_within_a_decade_keep_the_arms_preference_order():
    ds = load_dataset(UR5E)  # xyz and tool 0.5 mm, rpy and offsets 1 mrad (0.32 per 3.14 mrad)
    full = ds.with_arm(ds.arm.with_free(ds.arm.parameter_names()))
    assert prior_preference(full) == ds.arm.preference()


#: An unknown marker: declared at the flange, truly (60, -40, 150) mm out (in tool0), with a
#: prior that says so (200 mm) and joint origins known to 2 mm (issue 25's real-data case).
UNKNOWN_TOOL_M = np.array([0.06, -0.04, 0.15])
UNKNOWN_TOOL_PRIOR = (
    "xyz_sd_mm = 2\nrpy_sd_mrad = 2\noffset_sd_mrad = 2\ntool_sd_mm = 200\n"
    "sigma_points_mm = 0.2\nsigma_points_halfrange_mm = 0.15\n"
)


def _unknown_tool(tmp_path, noise_m=0.2e-3, num_points=60):
    arm = read_urdf_arm(UR5E / "ur5e.urdf", "world", "tool0", free=("tool.x",), tool=np.zeros(3))
    arm = arm.with_free(arm.parameter_names())
    truth = 1e-3 * np.random.default_rng(11).standard_normal(arm.num_free)
    tool = [arm.free.index(f"tool.{c}") for c in "xyz"]
    truth[tool] = UNKNOWN_TOOL_M
    write_simulated_points(
        tmp_path, arm, truth, TRACKER_BASE, num_points=num_points, num_verification=20,
        noise_m=noise_m,
        seed=3, prior_toml=UNKNOWN_TOOL_PRIOR, name="unknown-tool", auto_free=True,
    )  # fmt: skip
    return arm, truth, tool


def test_an_unknown_tool_point_is_freed_and_registered_as_the_tool_point(tmp_path):
    arm, truth, tool = _unknown_tool(tmp_path, noise_m=0.0)
    ds = load_dataset(tmp_path)
    # The tool point's 200 mm prior puts it first among the parameters that move the points
    # alike: before, a wrist origin with a 2 mm prior stood in for tool.z (+75 prior sds).
    assert {"tool.x", "tool.y", "tool.z"} <= set(ds.arm.free)
    # The registration (base and tool point, the rest held) recovers them exactly where the
    # rest is exact (noise-free points, readings with 2 urad encoder noise).
    model = model_for(ds.with_arm(arm))
    data = model.check_data(ds.measurements("calibration"))
    held = truth.copy()
    held[tool] = 0.0
    x = model.initial_point(data, deviation=held)
    np.testing.assert_allclose(x[tool], UNKNOWN_TOOL_M, atol=2e-6)
    np.testing.assert_allclose(x[model.layout.slice("base")], TRACKER_BASE, atol=2e-5)


@pytest.mark.slow
def test_an_unknown_tool_point_calibrates_without_a_stand_in(tmp_path):
    _unknown_tool(tmp_path)
    cal = calibrate(load_dataset(tmp_path))
    assert not [w for w in cal.warnings if "prior sds from their prior means" in w]
    at = [cal.model.names.index(f"tool.{c}") for c in "xyz"]
    # Off its truth by what the joint origins held at nominal (1 mm each, along the same lines)
    # add to it: a few mm, not the 150 mm a stand-in left out.
    np.testing.assert_allclose(cal.fsbm.mean[at], UNKNOWN_TOOL_M, atol=5e-3)
    ver = cal.predictions["fsbm"]["points"]["verification"]
    assert ver.rms_error() < 2.0 * np.sqrt(3) * 0.2e-3  # 3-D RMS (m) against sqrt(3) x 0.2 mm


@pytest.mark.slow
def test_too_few_points_for_fsbm_escalate_to_the_exact_posterior(tmp_path):
    # 15 calibration points (45 coordinates) for ~27 parameters: FSBM's noise level at the MLE
    # is ~4 of its sds low, PSIS rejects its Gaussian, and NUTS's bounds are the honest ones.
    _unknown_tool(tmp_path, num_points=35)
    auto = calibrate(load_dataset(tmp_path))  # the default: the marginal expansion here
    assert auto.fsbm.engine == "fsbm-marginal"
    assert auto.fsbm.diagnostics["expansion"]["why"].startswith("45 points values for")
    assert auto.predictions["fsbm"]["points"]["verification"].coverage() >= 0.85
    cal = calibrate(load_dataset(tmp_path), expansion="mle")
    checked = recommend(cal, exact="never")
    assert checked.recommendation["recommended"] is None and checked.nuts is None
    assert checked.recommendation["checks"]["psis_khat"] > KHAT_LIMIT
    assert any("no belief passes its diagnostics" in w for w in checked.warnings)
    rec = recommend(cal)
    assert rec.recommendation["recommended"] == "nuts" and rec.recommended is rec.nuts
    assert rec.recommendation["checks"]["nuts"]["trustworthy"]
    report = calibration_report(rec)
    assert report["recommended"] == "nuts"
    fsbm, nuts = report["fsbm"]["points"], report["nuts"]["points"]
    assert set(nuts) >= {"rms_mm", "coverage", "sigma_mm"}
    assert nuts["coverage"]["verification"] > fsbm["coverage"]["verification"]
    assert nuts["coverage"]["verification"] >= 0.85
    assert "NUTS posterior mean" in calibrated_arm_toml(rec)


@pytest.fixture(scope="module")
def ur5e_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ur5e")
    assert main(["calibrate", "ur5e-tracker", "--out", str(out)]) == 0
    return out, json.loads((out / "report.json").read_text())


@pytest.mark.slow
def test_ur5e_calibration_predicts_held_out_points_at_the_noise_level(ur5e_run):
    out, rep = ur5e_run
    fsbm = rep["fsbm"]["points"]
    assert rep["nominal"]["points"]["rms_mm"]["verification"] > 1.0  # a real miscalibration
    # 3-D RMS of measured - predicted: the noise alone gives sqrt(3) * 20 um = 35 um.
    assert fsbm["rms_mm"]["verification"] < 1.3 * np.sqrt(3) * NOISE_M * 1e3
    assert 0.85 <= fsbm["coverage"]["verification"] <= 1.0
    # Against the noise-free truth the calibrated arm errs well below the noise.
    arm = ur5e_arm()
    truth = ur5e_true_deviation(arm)
    # The readings as in the file (encoder noise), the positions without the tracker's noise.
    q, exact = simulate_points(arm, truth, TRACKER_BASE, 80, 0.0, seed=5)
    ds = load_dataset(UR5E)
    tool = json.loads((out / "calibrated_urdf.json").read_text())["calibrated_tool_m"]
    reloaded = read_urdf_arm(out / "calibrated.urdf", "world", "tool0", free=("tool.x",), tool=tool)
    base = rep["fsbm"]["mean"]
    rot = Rotation.from_rotvec([base[f"base_r{c}"] for c in "xyz"]).as_matrix()
    shift = np.array([base[f"base_t{c}"] for c in "xyz"])
    held = np.array(ds.verification_points) - 1
    predicted = np.asarray(reloaded.positions(np.zeros(1), q[held])) @ rot.T + shift
    err = np.sqrt(np.mean(np.sum((predicted - exact[held]) ** 2, axis=1)))
    assert err < NOISE_M


@pytest.mark.slow
def test_calibrated_urdf_outputs(ur5e_run):
    out, rep = ur5e_run
    side = json.loads((out / "calibrated_urdf.json").read_text())
    ds = load_dataset(UR5E)
    names = [f"{j}.{f}" for j, fields in side["joints"].items() for f in fields]
    names += [f"tool.{f}" for f in side["tool"]]
    assert sorted(names) == sorted(ds.arm.free) == sorted(side["correlation"]["names"])
    assert sorted(side["held_at_nominal"] + names) == sorted(ds.arm.parameter_names())
    entry = side["joints"]["elbow_joint"]["offset"]
    assert entry["unit"] == "rad"
    assert entry["mean"] == pytest.approx(rep["fsbm"]["mean"]["elbow_joint.offset"], rel=1e-12)
    assert entry["sd"] == pytest.approx(rep["fsbm"]["sd"]["elbow_joint.offset"], rel=1e-12)
    corr = np.array(side["correlation"]["matrix"])
    np.testing.assert_allclose(np.diag(corr), 1.0, atol=1e-12)
    # The calibrated arm table names the calibrated URDF and reloads (a dataset of its own).
    folder = out / "again"
    folder.mkdir()
    shutil.copy(UR5E / "points.csv", folder)
    text = (UR5E / "dataset.toml").read_text().split("[prior]")[1]
    (folder / "dataset.toml").write_text(f'[arm]\nfile = "../calibrated_arm.toml"\n[prior]{text}')
    again = load_dataset(folder)
    assert isinstance(again.arm, UrdfArm) and again.arm.free == ds.arm.free
    model = model_for(again)
    assert model.names[: again.arm.num_free] == ds.arm.free


def test_prior_groups_set_the_sds():
    ds = load_dataset(UR5E)
    prior = make_prior(model_for(ds), xyz_sd_mm=0.5, rpy_sd_mrad=1.0, offset_sd_mrad=2.0)
    sd = dict(zip(prior.names, prior.sd, strict=True))
    assert sd["elbow_joint.z"] == pytest.approx(0.5e-3)
    assert sd["elbow_joint.roll"] == pytest.approx(1e-3)
    assert sd["elbow_joint.offset"] == pytest.approx(2e-3)
    assert sd["tool.x"] == pytest.approx(1e-3)  # length_sd_mm's default
    paper = load_dataset()
    with pytest.raises(DataError, match="xyz_sd_mm does not apply to this arm"):
        make_prior(model_for(paper), xyz_sd_mm=0.5)


def _pr2_ranges(arm):
    import yourdfpy

    robot = yourdfpy.URDF.load(str(PR2), build_scene_graph=False, load_meshes=False)
    out = []
    for name in arm.joint_names:
        joint = robot.joint_map[name]
        if joint.type == "continuous":
            out.append((-np.pi, np.pi))
        else:
            out.append((joint.limit.lower, joint.limit.upper))
    return np.array(out)


@pytest.mark.slow
def test_prismatic_urdf_arm_calibrates_from_points(tmp_path):
    """The PR2's torso lift (prismatic, readings in mm in the file) and right arm: every
    deviation perturbed, tracker points, free = "auto"; held-out points at the noise level."""
    arm = read_urdf_arm(
        PR2, "base_footprint", "r_gripper_tool_frame", free=("tool.x",), tool=(0.02, 0.01, 0.0)
    )
    arm = arm.with_free(arm.parameter_names())
    truth = np.where(arm.is_length(), 0.3e-3, 0.5e-3) * np.random.default_rng(3).standard_normal(
        arm.num_free
    )
    write_simulated_points(
        tmp_path,
        arm,
        truth,
        TRACKER_BASE,
        num_points=90,
        num_verification=30,
        noise_m=NOISE_M,
        seed=2,
        ranges=_pr2_ranges(arm),
        auto_free=True,
        prior_toml="sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n",
    )
    text = (tmp_path / "points.csv").read_text()
    assert text.startswith("point,x,y,z,torso_lift_joint,r_shoulder_pan_joint")
    assert 'prismatic_unit = "mm"' in (tmp_path / "dataset.toml").read_text()
    ds = load_dataset(tmp_path)
    assert ds.arm.joint_types[0] == "prismatic"
    assert "torso_lift_joint.offset" not in ds.arm.free  # a translation the base absorbs
    torso = ds.point_data("all").angles[:, 0]
    assert 0.0 <= float(np.min(torso)) and float(np.max(torso)) <= 0.33  # m, from mm
    cal = calibrate(ds)
    preds = cal.predictions["fsbm"]["points"]
    assert preds["verification"].rms_error() < 1.3 * np.sqrt(3) * NOISE_M
    assert preds["verification"].coverage() >= 0.85


@pytest.mark.slow
def test_urdf_arm_calibrates_from_artifact_lengths(tmp_path):
    """Lengths on a URDF arm: the plate campaign simulated on the perturbed UR5e."""
    arm = ur5e_arm()
    write_simulated_dataset(
        tmp_path,
        arm,
        ur5e_true_deviation(arm),
        num_configs=30,
        num_holes=5,
        seed=1,
        prior_toml="sigma_mm = 0.002\nsigma_halfrange_mm = 0.001\n",
    )
    toml = (tmp_path / "dataset.toml").read_text()
    (tmp_path / "dataset.toml").write_text(
        "\n".join(line for line in toml.splitlines() if not line.startswith("free = ")) + "\n"
    )
    ds = load_dataset(tmp_path)
    assert isinstance(ds.arm, UrdfArm) and ds.has_lengths and not ds.has_points
    cal = calibrate(ds)
    preds = cal.predictions["fsbm"]["lengths"]
    nominal = cal.predictions["nominal"]["lengths"]
    assert nominal["verification"].rms_error() > 10 * preds["verification"].rms_error()
    assert preds["verification"].coverage() >= 0.85


def _dataset(tmp_path, arm_lines: str) -> Path:
    shutil.copy(UR5E / "points.csv", tmp_path)
    shutil.copy(UR5E / "ur5e.urdf", tmp_path)
    text = (UR5E / "dataset.toml").read_text()
    head, rest = text.split("[arm]\n", 1)
    rest = rest[rest.index("[prior]") :]
    (tmp_path / "dataset.toml").write_text(f"{head}[arm]\n{arm_lines}\n{rest}")
    return tmp_path


GOOD = 'urdf = "ur5e.urdf"\nbase_link = "world"\ntip_link = "tool0"\ntool = [0.04, 0.03, 0.1]'


@pytest.mark.parametrize(
    ("arm_lines", "message"),
    [
        (GOOD.replace("ur5e.urdf", "none.urdf"), r"none\.urdf: URDF file not found"),
        (GOOD.replace('tip_link = "tool0"', ""), "tip_link must be a link name"),
        (GOOD.replace('"tool0"', '"flange"'), "tip_link = 'flange' is not a link"),
        (GOOD + '\nconvention = "standard-dh"', "convention describe a joint table"),
        (GOOD + '\nfree = ["elbow.x"]', r"unknown parameter\(s\) elbow.x"),
        (GOOD + "\nfree = 3", 'free must be a list of parameter names .* or "auto"'),
        ('base_link = "world"\njoints = [{a = 1.0}]\nfree = ["a1"]', "apply with .arm. urdf"),
    ],
)
def test_bad_urdf_arm_tables(tmp_path, arm_lines, message):
    folder = _dataset(tmp_path, arm_lines)
    with pytest.raises(DataError, match=message) as err:
        load_dataset(folder)
    assert "dataset.toml" in str(err.value)


def test_readings_by_position_or_name(tmp_path):
    folder = _dataset(tmp_path, GOOD)
    by_name = load_dataset(folder).point_data("all").angles
    text = (folder / "points.csv").read_text().splitlines()
    text[0] = "point,x,y,z," + ",".join(f"q{i}" for i in range(1, 7))
    (folder / "points.csv").write_text("\n".join(text) + "\n")
    np.testing.assert_array_equal(load_dataset(folder).point_data("all").angles, by_name)
    text[0] = "point,x,y,z,a,b,c,d,e,f"
    (folder / "points.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(DataError, match=r"expected point,x,y,z,q1,.*,q6 or point,x,y,z,shoulder"):
        load_dataset(folder)


@pytest.mark.slow
def test_nuts_runs_on_a_urdf_arm_and_its_draws_file_reads_back(tmp_path):
    """The sampler and posterior.nc take the URDF arm's dotted parameter names."""
    import jax

    from bayesarm import fit_fsbm, fit_nuts, prior_for
    from bayesarm.inference.draws import draws_file, load_draws

    from helpers import NUTS_SHORT

    ds = load_dataset(UR5E)
    model, data = model_for(ds), ds.measurements("calibration")
    prior = prior_for(ds, model)
    fsbm = fit_fsbm(model, data, prior)
    nuts = fit_nuts(jax.random.PRNGKey(0), model, data, prior, fsbm=fsbm, **NUTS_SHORT)
    assert nuts.names == fsbm.names and np.all(np.isfinite(nuts.draws))
    # Well inside the FSBM Gaussian: the posterior is near-Gaussian here (compare: k-hat 0.66).
    z = (nuts.mean - fsbm.mean) / fsbm.sd
    assert np.max(np.abs(z[: ds.arm.num_free])) < 0.5
    path = tmp_path / "posterior.nc"
    path.write_bytes(draws_file(nuts, model=model, data=data, prior=prior))
    back = load_draws(path)
    assert back.names == nuts.names
    np.testing.assert_array_equal(back.draws, nuts.draws)


@pytest.mark.slow
def test_prismatic_dh_arm_from_a_dataset_file(tmp_path):
    """A DH table with a prismatic joint ([arm] joint_types): a SCARA-like R-R-P-R arm measured
    by the tracker, its d3 the slide; readings of the slide in mm."""
    from bayesarm import Arm

    nominal = np.array(
        [
            [0.0, 0.35, 0.4, 0.0, 0.0],
            [np.pi, 0.3, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.05, 0.0, 0.0],
            [0.0, 0.0, 0.1, 0.0, 0.0],
        ]
    )
    arm = Arm(
        nominal=nominal,
        free=("a1", "a2", "d3", "gamma2", "alpha2", "gamma3", "a3"),
        tool=np.array([0.03, 0.02, 0.0]),
        joint_types=("revolute", "revolute", "prismatic", "revolute"),
        convention="standard-dh",
    )
    truth = np.array([0.3e-3, -0.2e-3, 0.4e-3, 1e-3, -0.8e-3, 0.7e-3, 0.25e-3])
    ranges = [(-2.5, 2.5), (-2.5, 2.5), (0.0, 0.2), (-np.pi, np.pi)]
    write_simulated_points(
        tmp_path,
        arm,
        truth,
        TRACKER_BASE,
        num_points=100,
        num_verification=40,
        noise_m=NOISE_M,
        seed=4,
        ranges=ranges,
        prior_toml="sigma_points_mm = 0.02\nsigma_points_halfrange_mm = 0.01\n",
    )
    toml = (tmp_path / "dataset.toml").read_text()
    assert 'joint_types = ["revolute", "revolute", "prismatic", "revolute"]' in toml
    # free = "auto" on a DH table: the slide's d3 moves the probe along z as the base placement
    # does (every axis vertical), so not both are free.
    toml = "\n".join(line for line in toml.splitlines() if not line.startswith("free = "))
    (tmp_path / "dataset.toml").write_text(toml + "\n")
    ds = load_dataset(tmp_path)
    assert ds.arm == arm.with_free(ds.arm.free) and ds.arm.joint_types[2] == "prismatic"
    # the base's rotation about z is gamma1; a3 moves the probe as a2 does (the slide does
    # not turn: x3 stays x2).
    assert "gamma2" in ds.arm.free and "a2" in ds.arm.free
    assert not {"d3", "gamma1", "a3"} & set(ds.arm.free)
    cal = calibrate(ds)
    preds = cal.predictions["fsbm"]["points"]
    assert preds["verification"].rms_error() < 1.3 * np.sqrt(3) * NOISE_M
    assert preds["verification"].coverage() >= 0.85


def _with_reading(tmp_path, value_deg: float) -> Path:
    folder = _dataset(tmp_path, GOOD)
    lines = (folder / "points.csv").read_text().splitlines()
    cells = lines[3].split(",")
    cells[6] = repr(value_deg)  # elbow_joint (third joint), limits +-pi
    lines[3] = ",".join(cells)
    (folder / "points.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_readings_outside_the_urdf_limits_are_warned(tmp_path):
    ds = load_dataset(UR5E)
    assert ds.arm.limits.shape == (6, 2) and ds.plausibility() == []
    np.testing.assert_allclose(ds.arm.limits[2], [-3.14159265359, 3.14159265359])
    notes = load_dataset(_with_reading(tmp_path, 200.0)).plausibility()
    assert len(notes) == 1
    assert "1 of 80 points of joint elbow_joint lie outside its limits" in notes[0]
    assert "data row 3" in notes[0] and "column order, units and signs" in notes[0]


@pytest.mark.slow
def test_plausibility_warnings_reach_report_json(tmp_path):
    folder = _with_reading(tmp_path, 200.0)
    assert main(["calibrate", str(folder), "--out", str(tmp_path / "out")]) == 0
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert any("outside its limits" in w for w in rep["warnings"])


@pytest.mark.slow
def test_the_realistic_example_calibrates_what_a_real_robot_has():
    """pr2-mocap with every model on (sessions, markers, compliance; the marker's point
    unknown): the markers' and the shoulder's give found, the calibration days fitted to their
    noise, and day 3 (a new day) predicted no worse than the regression, its bounds covering."""
    from bayesarm.datasets.recipes import PR2_GIVE, PR2_MARKERS

    cal = calibrate(load_dataset("pr2-mocap"))
    markers = cal.fsbm.block("markers")
    truth = np.ravel([m for _, m in PR2_MARKERS[1:]])
    assert np.all(np.abs(markers.mean - truth) < 4 * markers.sd + 0.1e-3), markers.mean
    names = cal.model.layout.block("compliance").names
    lift = names.index("r_shoulder_lift_joint.compliance")
    give = cal.fsbm.block("compliance")
    assert abs(give.mean[lift] - PR2_GIVE[2]) < 4 * give.sd[lift] + 5e-6, give.mean[lift]
    fsbm = cal.predictions["fsbm"]["points"]
    regression = cal.predictions["regression"]["points"]
    assert fsbm["calibration"].rms_error() < 0.6e-3  # 3-D noise 0.52 mm; days 1-2 differ
    assert fsbm["verification"].rms_error() <= 1.02 * regression["verification"].rms_error()
    assert fsbm["verification"].coverage() >= 0.9
