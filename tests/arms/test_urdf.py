"""URDF arms: the chain read from real arms' descriptions (UR5e, Franka Panda, PR2 torso + arm
with a prismatic joint), its forward kinematics against an independent implementation
(pytransform3d's URDF transform manager), and the calibrated file against both parsers."""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import yourdfpy
from pytransform3d.urdf import UrdfTransformManager

from bayesarm import DataError
from bayesarm.datasets import BUNDLED
from bayesarm.datasets.urdf import calibrated_urdf, read_urdf_arm

URDF = Path(__file__).parents[1] / "data" / "urdf"
UR5E = BUNDLED["ur5e-tracker"] / "ur5e.urdf"
#: (file, base_link, tip_link, movable joints, of which prismatic)
ARMS = {
    "ur5e": (UR5E, "world", "tool0", 6, 0),
    "panda": ("panda.urdf", "panda_link0", "panda_hand_tcp", 7, 0),
    "pr2": ("pr2_right_arm.urdf", "base_footprint", "r_gripper_tool_frame", 8, 1),
}
TOOL = np.array([0.012, -0.034, 0.056])


def _arm(key, free=("tool.x",)):
    file, base, tip, *_ = ARMS[key]
    return read_urdf_arm(URDF / file, base, tip, free=free, tool=TOOL)


def _readings(path, arm, num, seed):
    """Readings inside the joints' limits (pytransform3d clips to them)."""
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    rng = np.random.default_rng(seed)
    bounds = []
    for name in arm.joint_names:
        joint = robot.joint_map[name]
        lim = joint.limit
        if joint.type == "continuous" or lim is None or lim.lower is None:
            bounds.append((-np.pi, np.pi))
        else:
            bounds.append((lim.lower, lim.upper))
    return np.array([[rng.uniform(lo, hi) for lo, hi in bounds] for _ in range(num)])


def _reference(text, arm, q, tool, base, tip):
    """Probe positions by pytransform3d's URDF transform manager."""
    tm = UrdfTransformManager()
    tm.load_urdf(text)
    out = []
    for row in q:
        for name, value in zip(arm.joint_names, row, strict=True):
            tm.set_joint(name, value)
        pose = tm.get_transform(tip, base)
        out.append(pose[:3, :3] @ tool + pose[:3, 3])
    return np.array(out)


@pytest.mark.parametrize("key", sorted(ARMS))
def test_forward_kinematics_matches_pytransform3d(key):
    file, base, tip, num_joints, num_prismatic = ARMS[key]
    arm = _arm(key)
    assert arm.num_joints == num_joints and int(arm.prismatic.sum()) == num_prismatic
    q = _readings(URDF / file, arm, 20, seed=1)
    expected = _reference((URDF / file).read_text(), arm, q, TOOL, base, tip)
    for variant in (arm, arm.rolled()):
        got = np.stack(variant.probe(jnp.zeros(1), q, np.cos(q), np.sin(q)), axis=-1)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(arm.positions(np.zeros(1), q), expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("key", sorted(ARMS))
def test_calibrated_urdf_reproduces_the_calibrated_arm_in_two_parsers(key, tmp_path):
    """Every deviation applied (offsets folded into the origins), the written file gives the
    calibrated arm's probe positions in pytransform3d and in yourdfpy, and everything but the
    movable joints' origins is unchanged."""
    file, base, tip, *_ = ARMS[key]
    full = _arm(key)
    arm = full.with_free(full.parameter_names())
    rng = np.random.default_rng(2)
    dev = rng.normal(scale=0.01, size=arm.num_free)
    calibrated = arm.calibrated(dev)
    q = _readings(URDF / file, arm, 10, seed=3)
    expected = np.stack(arm.probe(jnp.asarray(dev), q, np.cos(q), np.sin(q)), axis=-1)
    np.testing.assert_allclose(
        calibrated.positions(np.zeros(arm.num_free), q), expected, atol=1e-12
    )
    text = calibrated_urdf(calibrated)
    out = tmp_path / "calibrated.urdf"
    out.write_bytes(text)
    got = _reference(text.decode(), arm, q, calibrated.tool, base, tip)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    again = read_urdf_arm(out, base, tip, free=("tool.x",), tool=calibrated.tool)
    np.testing.assert_allclose(again.positions(np.zeros(1), q), expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(again.offset, 0.0)
    # Only origin attributes of movable joints changed.
    import lxml.etree as etree

    def strip(tree):
        for joint in tree.getroot().findall("joint"):
            if joint.get("type") != "fixed" and joint.find("origin") is not None:
                joint.remove(joint.find("origin"))
        return etree.tostring(tree, method="c14n")

    original = etree.parse(str(URDF / file))
    assert strip(etree.fromstring(text).getroottree()) == strip(original)
    assert b"<!--" in text or b"<!--" not in (URDF / file).read_bytes()


def test_parameter_names_units_and_preference():
    arm = _arm("pr2")
    names = arm.parameter_names()
    assert len(names) == 7 * 8 + 3 and names[:7] == tuple(
        f"torso_lift_joint.{f}" for f in ("x", "y", "z", "roll", "pitch", "yaw", "offset")
    )
    assert arm.parameter_unit("torso_lift_joint.offset") == "m"
    assert arm.parameter_unit("r_elbow_flex_joint.offset") == "rad"
    assert arm.parameter_unit("r_elbow_flex_joint.yaw") == "rad"
    assert arm.parameter_unit("tool.z") == "m"
    assert arm.prior_group("torso_lift_joint.offset") == "offset_sd_mm"
    assert arm.prior_group("r_elbow_flex_joint.offset") == "offset_sd_mrad"
    assert sorted(arm.preference()) == sorted(names)
    assert arm.preference()[0] == "torso_lift_joint.offset"


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.replace('type="revolute"', 'type="floating"', 1), "type 'floating' is not"),
        (lambda t: t.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1), "non-zero 3-vector"),
        (
            lambda t: t.replace(
                '<axis xyz="0 0 1"/>', '<axis xyz="0 0 1"/><mimic joint="elbow_joint"/>', 1
            ),
            "mimic joints are not supported",
        ),
    ],
)
def test_bad_chains_are_refused(tmp_path, edit, match):
    path = tmp_path / "arm.urdf"
    path.write_text(edit(UR5E.read_text()))
    with pytest.raises(DataError, match=match):
        read_urdf_arm(path, "world", "tool0", free=("tool.x",))


def test_bad_links_and_files_are_refused(tmp_path):
    with pytest.raises(DataError, match="'hand' is not a link of the URDF"):
        read_urdf_arm(UR5E, "world", "hand", free=("tool.x",))
    with pytest.raises(DataError, match="is not below base_link 'tool0'"):
        read_urdf_arm(UR5E, "tool0", "world", free=("tool.x",))
    with pytest.raises(DataError, match="no revolute, continuous or prismatic joint"):
        read_urdf_arm(UR5E, "wrist_3_link", "tool0", free=("tool.x",))
    with pytest.raises(DataError, match="URDF file not found"):
        read_urdf_arm(tmp_path / "none.urdf", "a", "b", free=("tool.x",))
    for text, message in (
        ("<robot><link></robot>", "not well-formed XML"),
        ("<model/>", "the root element is <model>"),
        ('<robot><link name="a"/><link/></robot>', "line 1: a <link> without a name"),
        ('<robot><link name="a"/><link name="a"/></robot>', "<link> names used twice: a"),
        ('<robot><joint name="j" type="fixed"><parent link="a"/></joint></robot>', "no <child"),
    ):
        (tmp_path / "bad.urdf").write_text(text)
        with pytest.raises(DataError, match=message):
            read_urdf_arm(tmp_path / "bad.urdf", "a", "b", free=("tool.x",))
    with pytest.raises(DataError, match=r"unknown parameter\(s\) elbow.x"):
        read_urdf_arm(UR5E, "world", "tool0", free=("elbow.x",))
