"""Joint compliance under gravity: the loads from a URDF's masses, the model's prediction, and
a calibration that finds the joints' give."""

import dataclasses
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import bayesarm.datasets
from bayesarm import DataError, calibrate, load_dataset, model_for
from bayesarm.arms.urdf import UrdfArm
from bayesarm.datasets.recipes import TRACKER_BASE
from bayesarm.datasets.simulate import write_simulated_points
from bayesarm.datasets.urdf import read_urdf_arm
from bayesarm.model.compliance import GRAVITY, Compliance, compliance_for

PR2 = Path(bayesarm.datasets.__file__).parent / "pr2_mocap" / "pr2_right_arm.urdf"
RANGES = np.array([[0.0, 0.3], [-2.2, 0.7], [-0.5, 1.3], [-3.7, 0.6], [-2.1, 0.0],
                   [-np.pi, np.pi], [-2.0, 0.0], [-np.pi, np.pi]])  # fmt: skip
#: The true give of each joint (rad/(N m); the torso's m/N), as the calibration is to find it.
GIVE = np.array([0.0, 0.0, 3e-5, 5e-5, 4e-5, 5e-5, 6e-5, 5e-5])
PRIOR = (
    "xyz_sd_mm = 0.5\nrpy_sd_mrad = 0.5\noffset_sd_mrad = 1\noffset_sd_mm = 1\ntool_sd_mm = 1\n"
    "sigma_points_mm = 0.05\nsigma_points_halfrange_mm = 0.03\n"
)


def _pr2(free=("tool.x",)):
    return read_urdf_arm(PR2, "base_footprint", "r_gripper_tool_frame", free=free)


def _truncated(arm: UrdfArm, k: int, point) -> UrdfArm:
    """The chain up to joint ``k`` with its tool at ``point`` in joint k's child frame."""
    return UrdfArm(
        joint_names=arm.joint_names[: k + 1], joint_types=arm.joint_types[: k + 1],
        origin_xyz=arm.origin_xyz[: k + 1], origin_rot=arm.origin_rot[: k + 1],
        axis=arm.axis[: k + 1], free=("tool.x",), tool=np.asarray(point),
    )  # fmt: skip


def test_masses_are_the_urdfs_grouped_by_joint():
    arm = _pr2()
    # r_upper_arm_roll_link 0.1 kg and r_upper_arm_link 6.01769 kg (fixed to it) move together
    assert arm.mass[arm.joint_names.index("r_upper_arm_roll_joint")] == pytest.approx(6.11769)
    # the palm (1.34 kg) is fixed to the wrist roll link (0.1 kg)
    assert arm.mass[-1] == pytest.approx(1.44)
    assert arm.mass[0] == pytest.approx(36.248046)  # the torso link
    assert read_urdf_arm(
        Path(__file__).parents[1] / "data" / "urdf" / "pr2_right_arm.urdf",
        "base_footprint",
        "r_gripper_tool_frame",
        free=("tool.x",),
    ).mass is None  # fmt: skip


def test_gravity_loads_are_the_potential_energys_gradient():
    """Each joint's load is minus the derivative of the potential energy ``-sum m g . c_k(q)``
    along its reading, every centre ``c_k`` computed by the 4x4-transform FK of the chain up to
    its joint (not the loads' code); with a payload at the tool point too."""
    arm = _pr2()
    payload = 2.5
    g = np.asarray(GRAVITY)

    def energy(q):
        out = 0.0
        for k in range(arm.num_joints):
            centre = _truncated(arm, k, arm.com[k]).positions(jnp.zeros(1), q[: k + 1])
            out = out - arm.mass[k] * jnp.dot(g, centre)
        tool = arm.positions(jnp.zeros(1), q)
        return out - payload * jnp.dot(g, tool)

    gradient = jax.jit(jax.grad(energy))  # one program: op by op, the 4x4 chains take 30 s
    rng = np.random.default_rng(0)
    for q in rng.uniform(RANGES[:, 0], RANGES[:, 1], (4, arm.num_joints)):
        want = -np.asarray(gradient(jnp.asarray(q)))
        got = np.asarray(arm.gravity_torques(q, GRAVITY, payload))
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-9)


def _write(folder, compliance: str | None, num=50, held=40, seed=4, give=GIVE, free=None):
    arm = _pr2()
    free = free or [f"{j}.offset" for j in arm.joint_names] + ["tool.x", "tool.y", "tool.z"]
    arm = arm.with_free(free)
    truth = np.zeros(arm.num_free)
    truth[: arm.num_joints] = 1e-3 * np.random.default_rng(seed).standard_normal(arm.num_joints)
    write_simulated_points(
        folder, arm, truth, TRACKER_BASE, num_points=num + held, num_verification=held,
        noise_m=50e-6, seed=seed, ranges=RANGES, prior_toml=PRIOR, name="pr2-compliance",
        compliance=(give, 0.0),
    )  # fmt: skip
    if compliance is not None:
        with (folder / "dataset.toml").open("a") as fh:
            fh.write(f"[compliance]\n{compliance}")
    return folder


@pytest.mark.slow
def test_the_prediction_is_the_arm_at_its_deflected_joints(tmp_path):
    ds = load_dataset(_write(tmp_path, "payload_kg = 1.5\n", num=12, held=4))
    model = model_for(ds)
    comp = model.terms[0].kind.compliance
    assert comp == Compliance(
        ("r_shoulder_lift_joint", "r_upper_arm_roll_joint", "r_elbow_flex_joint",
         "r_forearm_roll_joint", "r_wrist_flex_joint"), 1.5,
    )  # fmt: skip
    block = model.layout.block("compliance")
    assert block.names[0] == "r_shoulder_lift_joint.compliance" and set(block.units) == {"rad/N m"}
    data = model.check_data(ds.measurements("all"))
    blocks = model.split(np.zeros(model.num_params))
    blocks["base"][:] = TRACKER_BASE
    blocks["compliance"][:] = [2e-5, -1e-5, 3e-5, 1e-5, 5e-5]
    got = np.stack(model.predict(model.layout.join(blocks), data)["points"], axis=-1)
    q = np.asarray(data["points"].angles)
    loads = np.asarray(ds.arm.gravity_torques(q, GRAVITY, 1.5))
    give = np.zeros(ds.arm.num_joints)
    give[[ds.arm.joint_names.index(j) for j in comp.joints]] = blocks["compliance"]
    from scipy.spatial.transform import Rotation

    p = np.asarray(ds.arm.positions(np.zeros(ds.arm.num_free), q + give * loads))
    want = p @ Rotation.from_rotvec(TRACKER_BASE[:3]).as_matrix().T + TRACKER_BASE[3:]
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_joints_whose_load_never_changes_are_left_out_and_named(tmp_path):
    ds = load_dataset(_write(tmp_path, "", num=12, held=4))
    readings = ds.point_data("calibration").angles
    comp, notes = compliance_for(ds.arm, readings, {}, "here")
    assert "torso_lift_joint" not in comp.joints and "r_shoulder_pan_joint" not in comp.joints
    assert "r_wrist_roll_joint" not in comp.joints  # the palm's centre is on its axis
    assert (
        "no compliance for torso_lift_joint, r_shoulder_pan_joint, r_wrist_roll_joint" in notes[0]
    )
    chosen, notes = compliance_for(
        ds.arm, readings, {"joints": ["r_shoulder_pan_joint", "r_elbow_flex_joint"]}, "here"
    )
    assert chosen.joints == ("r_shoulder_pan_joint", "r_elbow_flex_joint")
    assert "r_shoulder_pan_joint do not change" in notes[0]


@pytest.mark.parametrize(
    "edit, message",
    [
        ("joints = 3\n", 'joints must be "auto" or a list of joint names'),
        ("joints = ['elbow']\n", "elbow are not movable joints"),
        ("payload_kg = -1\n", "payload_kg must be >= 0 kg"),
        ("gravity = [0, 0]\n", "gravity must be 3 numbers"),
        ("stiff = 3\n", "stiff"),
    ],
)
def test_bad_compliance_settings_name_the_key(tmp_path, edit, message):
    folder = _write(tmp_path, edit, num=12, held=4)
    with pytest.raises(DataError, match=message.replace("[", r"\[").replace("]", r"\]")):
        model_for(load_dataset(folder))


def test_compliance_needs_masses_and_points(tmp_path):
    folder = _write(tmp_path, "", num=12, held=4)
    ds = load_dataset(folder)
    bare = dataclasses.replace(ds.arm, mass=None, com=None)
    with pytest.raises(DataError, match=r"\[compliance\] needs the arm's masses"):
        model_for(ds.with_arm(bare))
    with pytest.raises(DataError, match=r"\[compliance\] is a model of points"):
        dataclasses.replace(load_dataset(None), compliance_settings={})


@pytest.mark.slow
def test_a_calibration_finds_the_joints_give(tmp_path):
    """Simulated with gravity compliance (the true arm's loads): with the compliance model the
    held-out points are predicted to the noise level and covered; without it they are not."""
    cal = calibrate(load_dataset(_write(tmp_path / "on", "")))
    names = cal.model.layout.block("compliance").names
    block = cal.fsbm.block("compliance")
    truth = GIVE[[cal.model.arm.joint_names.index(n.split(".")[0]) for n in names]]
    assert np.all(np.abs(block.mean - truth) < 4 * block.sd + 3e-6), (block.mean, block.sd)
    lift = names.index("r_shoulder_lift_joint.compliance")
    assert block.sd[lift] < 0.2 * truth[lift]  # identified: the shoulder carries the arm
    pred = cal.predictions["fsbm"]["points"]["verification"]
    off = calibrate(load_dataset(_write(tmp_path / "off", None)))
    pred_off = off.predictions["fsbm"]["points"]["verification"]
    assert pred.rms_error() < 0.6 * pred_off.rms_error(), (pred.rms_error(), pred_off.rms_error())
    assert pred.rms_error() < 2.5 * 50e-6
    assert 0.85 <= pred.coverage() <= 1.0
    from bayesarm.report import calibration_report, format_summary

    rep = calibration_report(cal)
    assert rep["compliance"]["joints"]["r_shoulder_lift_joint"]["unit"] == "urad/(N m)"
    assert "compliance (FSBM): r_shoulder_lift_joint" in format_summary(cal)
    from bayesarm.report.calibration import calibrated_arm_toml

    written = tomllib.loads(calibrated_arm_toml(cal))["compliance"]  # the arm file parses
    assert written["joints"] == rep["compliance"]["joints"]
