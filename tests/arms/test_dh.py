"""Forward kinematics: against an independent implementation, chain = product, derivatives."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bayesarm import Arm, DataError, forward_kinematics, link_transforms, probe_positions
from bayesarm.arms.dh import parse_parameter_name
from bayesarm.arms.dh_kinematics import UNROLL_FROM

from helpers import reference_fk, reference_link, reference_modified_link, six_joint_arm

angle = st.floats(-np.pi, np.pi, allow_nan=False)
length = st.floats(-1.0, 1.0, allow_nan=False)


def tables(n):
    cols = [angle, length, length, angle, angle]
    return st.tuples(*[st.tuples(*cols) for _ in range(n)]).map(np.array)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 7), data=st.data())
def test_fk_matches_independent_implementation(n, data):
    table = data.draw(tables(n))
    q = data.draw(arrays(np.float64, n, elements=angle))
    tool = data.draw(arrays(np.float64, 3, elements=length))
    expected = reference_fk(table, q, tool)
    np.testing.assert_allclose(forward_kinematics(table, q, tool), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(probe_positions(table, q, tool), expected[:3, 3], rtol=0, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 6), data=st.data())
def test_chain_is_product_of_link_transforms(n, data):
    table = data.draw(tables(n))
    q = data.draw(arrays(np.float64, n, elements=angle))
    links = np.asarray(link_transforms(table, q))
    for i, (alpha, a, d, gamma, beta) in enumerate(table):
        np.testing.assert_allclose(
            links[i], reference_link(alpha, a, d, q[i] + gamma, beta), atol=1e-14
        )
    np.testing.assert_allclose(
        forward_kinematics(table, q), np.linalg.multi_dot([*links, np.eye(4)]), atol=1e-13
    )


def test_batched_over_any_leading_shape():
    arm = six_joint_arm()
    q = np.random.default_rng(1).uniform(-3, 3, (4, 5, 6))
    batched = probe_positions(arm.nominal, q, arm.tool)
    assert batched.shape == (4, 5, 3)
    np.testing.assert_allclose(
        batched[2, 3], reference_fk(arm.nominal, q[2, 3], arm.tool)[:3, 3], atol=1e-12
    )


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_lengths_invariant_to_rigid_motion_of_base(data):
    """Prepending any rigid base transform (extra fixed link) leaves distances unchanged."""
    table = data.draw(tables(3))
    q = data.draw(arrays(np.float64, (2, 3), elements=angle))
    base = data.draw(tables(1))
    p = np.asarray(probe_positions(table, q))
    moved = np.asarray(probe_positions(np.vstack([base, table]), np.c_[np.zeros(2), q]))
    np.testing.assert_allclose(
        np.linalg.norm(moved[0] - moved[1]), np.linalg.norm(p[0] - p[1]), rtol=1e-12, atol=1e-14
    )


def test_autodiff_jacobian_matches_finite_differences():
    arm = six_joint_arm()
    q = np.random.default_rng(2).uniform(-3, 3, (7, 6))

    def positions(dev):
        return probe_positions(arm.table(dev), q, arm.tool).ravel()

    x = np.random.default_rng(3).normal(scale=1e-3, size=arm.num_free)
    jac = np.asarray(jax.jacfwd(positions)(jnp.asarray(x)))
    h = 1e-6
    fd = np.stack(
        [
            (np.asarray(positions(x + h * e)) - np.asarray(positions(x - h * e))) / (2 * h)
            for e in np.eye(arm.num_free)
        ],
        axis=1,
    )
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-9)


def test_unrolled_and_rolled_joint_loops_agree():
    """The joint loop's compilation strategy changes speed, not values."""
    arm = six_joint_arm()
    q = np.random.default_rng(4).uniform(-3, 3, (9, 6))
    dev = jnp.asarray(np.random.default_rng(5).normal(scale=1e-3, size=arm.num_free))
    rolled = arm.rolled().probe(dev, q, np.cos(q), np.sin(q))
    unrolled = arm.probe(dev, q, np.cos(q), np.sin(q))  # the default
    assert arm.rolled() != arm and arm.unroll and not arm.rolled().unroll
    assert arm.rolled().unrolled() == arm
    assert arm.rolled(every_size=True) not in (arm, arm.rolled())  # distinct compiled programs
    np.testing.assert_allclose(np.asarray(unrolled), np.asarray(rolled), rtol=0, atol=1e-15)
    always = arm.rolled(every_size=True).probe(dev, q, np.cos(q), np.sin(q))
    np.testing.assert_allclose(np.asarray(always), np.asarray(rolled), rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        np.stack(rolled, axis=-1),
        [reference_fk(np.asarray(arm.table(dev)), qi, arm.tool)[:3, 3] for qi in q],
        atol=1e-12,
    )


def test_arm_table_scatters_free_deviations():
    arm = six_joint_arm(free=("a2", "gamma6", "beta1"))
    table = np.asarray(arm.table(jnp.array([0.1, 0.2, 0.3])))
    expected = arm.nominal.copy()
    expected[1, 1] += 0.1
    expected[5, 3] += 0.2
    expected[0, 4] += 0.3
    np.testing.assert_array_equal(table, expected)
    np.testing.assert_array_equal(arm.is_length(), [True, False, False])


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("a9", "joint 9 does not exist"),
        ("theta2", "unknown parameter name"),
        ("gamma", "unknown parameter name"),
        ("d0", "joint 0 does not exist"),
    ],
)
def test_bad_parameter_names(name, message):
    with pytest.raises(DataError, match=message):
        parse_parameter_name(name, 3)


def test_arm_validation():
    with pytest.raises(DataError, match=r"shape \(num_joints, 5\)"):
        Arm(nominal=np.zeros((3, 4)), free=("a1",))
    with pytest.raises(DataError, match="listed twice: a1"):
        Arm(nominal=np.zeros((3, 5)), free=("a1", "a1"))
    with pytest.raises(DataError, match="float64 is required"):
        Arm(nominal=np.zeros((3, 5), dtype=np.float32), free=("a1",))
    with pytest.raises(DataError, match="non-finite"):
        Arm(nominal=np.full((3, 5), np.nan), free=("a1",))


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 6), data=st.data())
def test_modified_dh_matches_independent_implementation(n, data):
    table = data.draw(tables(n))
    table[:, 4] = 0.0
    q = data.draw(arrays(np.float64, n, elements=angle))
    tool = data.draw(arrays(np.float64, 3, elements=length))
    expected = np.eye(4)
    for (alpha, a, d, gamma, _), eta in zip(table, q, strict=True):
        expected = expected @ reference_modified_link(alpha, a, d, eta + gamma)
    expected[:3, 3] += expected[:3, :3] @ tool
    got = forward_kinematics(table, q, tool, convention="modified-dh")
    np.testing.assert_allclose(got, expected, atol=1e-12)
    np.testing.assert_allclose(
        probe_positions(table, q, tool, convention="modified-dh"), expected[:3, 3], atol=1e-12
    )


def test_conventions_are_validated():
    with pytest.raises(DataError, match="beta is a generalized-DH parameter"):
        Arm(nominal=np.zeros((2, 5)), free=("beta1",), convention="standard-dh")
    with pytest.raises(DataError, match="convention 'craig'"):
        Arm(nominal=np.zeros((2, 5)), free=("a1",), convention="craig")
    arm = Arm(nominal=np.zeros((2, 5)), free=("a1",), convention="standard-dh")
    q = np.array([0.3, -0.2])
    np.testing.assert_array_equal(
        probe_positions(arm.nominal, q, convention=arm.convention), probe_positions(arm.nominal, q)
    )


# 6 arms: each draws its own joint count and prismatic mask, so compiles its own programs
# (30 took 36 s of the default tier, 12 about 15 s)
@settings(max_examples=6, deadline=None)
@given(n=st.integers(1, 6), data=st.data())
def test_prismatic_joints_match_independent_implementation(n, data):
    """A prismatic joint reads a displacement s (m): its d is d + s, its theta the constant gamma,
    in each convention, by every implementation (rolled, unrolled, 4x4 product)."""
    table = data.draw(tables(n))
    slide = np.array(data.draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    q = data.draw(arrays(np.float64, n, elements=angle))
    tool = data.draw(arrays(np.float64, 3, elements=length))
    for convention in ("generalized-dh", "modified-dh"):
        if convention == "modified-dh":
            table[:, 4] = 0.0
        expected = np.eye(4)
        for (alpha, a, d, gamma, beta), v, s in zip(table, q, slide, strict=True):
            theta, d = (gamma, d + v) if s else (v + gamma, d)
            if convention == "modified-dh":
                expected = expected @ reference_modified_link(alpha, a, d, theta)
            else:
                expected = expected @ reference_link(alpha, a, d, theta, beta)
        expected[:3, 3] += expected[:3, :3] @ tool
        types = tuple("prismatic" if s else "revolute" for s in slide)
        arm = Arm(nominal=table, free=("a1",), tool=tool, convention=convention, joint_types=types)
        np.testing.assert_array_equal(arm.reading_units, ["m" if s else "rad" for s in slide])
        got = forward_kinematics(table, q, tool, convention, prismatic=slide)
        np.testing.assert_allclose(got, expected, atol=1e-12)
        for variant in (arm, arm.rolled()):
            xyz = variant.probe(jnp.zeros(1), q[None], np.cos(q)[None], np.sin(q)[None])
            np.testing.assert_allclose(np.ravel(xyz), expected[:3, 3], atol=1e-12)
        np.testing.assert_allclose(arm.positions(np.zeros(1), q), expected[:3, 3], atol=1e-12)


def test_joint_types_are_validated():
    with pytest.raises(DataError, match="joint types must be one of revolute, prismatic"):
        Arm(nominal=np.zeros((2, 5)), free=("a1",), joint_types=("revolute", "slider"))
    with pytest.raises(DataError, match=r"per joint \(2\)"):
        Arm(nominal=np.zeros((2, 5)), free=("a1",), joint_types=("revolute",))
    assert Arm(nominal=np.zeros((2, 5)), free=("a1",)).joint_types == ("revolute",) * 2


@pytest.mark.parametrize("unroll, positions, expected", [
    (True, 3, 6), (False, 3, 1), (False, UNROLL_FROM, 6), (None, UNROLL_FROM, 1),
])  # fmt: skip
def test_the_joint_loop_form_by_size(unroll, positions, expected):
    """A rolled loop is unrolled from UNROLL_FROM positions (forward-mode tangents make the
    rolled one slow there), one rolled at every size (reverse mode's form) never."""
    arm = dataclasses.replace(six_joint_arm(), unroll=unroll)
    q = jnp.zeros((positions, 6))
    traced = jax.make_jaxpr(lambda d: arm.probe(d, q, jnp.cos(q), jnp.sin(q)))(
        jnp.zeros(arm.num_free)
    )
    scans = [e.params["unroll"] for e in traced.eqns if e.primitive.name == "scan"]
    assert scans == [expected]
