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
    for variant in (arm, arm.rolled(), arm.rolled(every_size=True)):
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


def _second_parent(text: str) -> str:
    """wrist_3_link made the child of a second joint (a URDF is a tree)."""
    extra = (
        '<joint name="extra" type="fixed"><parent link="base_link"/>'
        '<child link="wrist_3_link"/></joint></robot>'
    )
    return text.replace("</robot>", extra)


def _loop(text: str) -> str:
    """base_link hung below wrist_3_link, world_joint removed so that each link keeps one
    parent: base_link -> shoulder_link -> ... -> wrist_3_link -> base_link."""
    start = text.index('<joint name="world_joint"')
    text = text[:start] + text[text.index("</joint>", start) + len("</joint>") :]
    back = (
        '<joint name="back" type="fixed"><parent link="wrist_3_link"/>'
        '<child link="base_link"/></joint></robot>'
    )
    return text.replace("</robot>", back)


PAN = 'rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.163"'
LOWER = 'lower="-6.28318530718"'
AXIS = '<axis xyz="0 0 1"/>'


def _swap(old: str, new: str):
    return lambda text: text.replace(old, new, 1)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (_swap(PAN, 'xyz="0 0 0.163 4"'), "xyz='0 0 0.163 4', expected 3 finite numbers"),
        (_swap(PAN, 'rpy="0 0 0 0" xyz="0 0 0.163"'), "rpy='0 0 0 0'"),
        (_swap(PAN, 'xyz="0 0 inf"'), "joint 'shoulder_pan_joint' <origin>: xyz='0 0 inf'"),
        (_swap(AXIS, '<axis xyz="0 nan 1"/>'), "<axis>: xyz='0 nan 1'"),
        (_swap(LOWER, 'lower="nan"'), "<limit>: lower='nan', expected a finite number"),
        (_swap(LOWER, 'lower="7.0"'), "lower=7.0 is above upper=6.28318530718"),
        (_second_parent, "'wrist_3_link' is the child of two joints .'wrist_3_joint' and 'extra'"),
        (_loop, "the joints form a loop through links"),
    ],
)
def test_malformed_urdf_numbers_and_trees_are_refused_in_one_line(tmp_path, edit, match):
    path = tmp_path / "arm.urdf"
    path.write_text(edit(UR5E.read_text()))
    with pytest.raises(DataError, match=match) as err:
        read_urdf_arm(path, "world", "tool0", free=("tool.x",))
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_many_links_outside_the_chain_are_read(tmp_path):
    # 20k links beside the chain (a 50 MB URDF hung: the duplicate-name check was quadratic,
    # 7.4 s at 20k; its cost is measured by benchmarks, not asserted here): the same arm.
    links = "".join(f'<link name="extra{i}"/>' for i in range(20000))
    path = tmp_path / "big.urdf"
    path.write_text(UR5E.read_text().replace("</robot>", links + "</robot>"))
    big = read_urdf_arm(path, "world", "tool0", free=("tool.x",))
    plain = read_urdf_arm(UR5E, "world", "tool0", free=("tool.x",))
    np.testing.assert_array_equal(big.origin_xyz, plain.origin_xyz)
    assert big.joint_names == plain.joint_names


def test_a_non_unit_axis_is_written_as_the_unit_axis_it_means(tmp_path):
    import yourdfpy

    path = tmp_path / "arm.urdf"
    path.write_text(UR5E.read_text().replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 2"/>', 1))
    arm = read_urdf_arm(path, "world", "tool0", free=("shoulder_pan_joint.offset",))
    calibrated = arm.calibrated(np.array([0.01]))
    out = tmp_path / "calibrated.urdf"
    out.write_bytes(calibrated_urdf(calibrated))
    robot = yourdfpy.URDF.load(str(out), build_scene_graph=False, load_meshes=False)
    np.testing.assert_allclose(robot.joint_map["shoulder_pan_joint"].axis, [0, 0, 1])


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
