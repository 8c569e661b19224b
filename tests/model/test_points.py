"""Point measurements with an unknown base transform, alone and mixed with lengths."""

import re

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bayesarm import DataError, PointData, fit_fsbm, fit_mle, make_prior, predict
from bayesarm.arms.dh import probe_positions
from bayesarm.model.points import kabsch, predicted_points, rotation_matrix, rotation_vector_near

from helpers import length_model, point_model, simulate_lengths, six_joint_arm

BASE = np.r_[Rotation.from_euler("xyz", [25, -40, 110], degrees=True).as_rotvec(), 1.2, -0.4, 0.3]
NOISE_M = 30e-6


def test_rotation_matrix_is_rodrigues():
    rng = np.random.default_rng(0)
    for v in [*rng.normal(size=(5, 3)), np.zeros(3), np.array([1e-9, 0, 0])]:
        np.testing.assert_allclose(
            rotation_matrix(jnp.asarray(v)), Rotation.from_rotvec(v).as_matrix(), atol=1e-14
        )


def test_kabsch_recovers_a_rigid_motion():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(20, 3))
    rot = Rotation.from_rotvec(BASE[:3]).as_matrix()
    r, t = kabsch(a, a @ rot.T + BASE[3:])
    np.testing.assert_allclose(r, rot, atol=1e-12)
    np.testing.assert_allclose(t, BASE[3:], atol=1e-12)


def test_rotation_vector_near_picks_the_representation():
    rot = Rotation.from_rotvec([0.0, 0.0, 3.0])
    principal = rotation_vector_near(rot.as_matrix(), np.zeros(3))
    np.testing.assert_allclose(principal, [0.0, 0.0, 3.0], atol=1e-12)
    # The same rotation, 2 pi - 3 the other way round, is nearer a prior mean at -3 about z.
    other = rotation_vector_near(rot.as_matrix(), np.array([0.0, 0.0, -3.0]))
    np.testing.assert_allclose(other, [0.0, 0.0, 3.0 - 2 * np.pi], atol=1e-12)
    np.testing.assert_allclose(Rotation.from_rotvec(other).as_matrix(), rot.as_matrix(), atol=1e-12)


def _fit(model, data, prior):
    mle = fit_mle(model, data)
    return mle, fit_fsbm(model, data, prior, mle=mle)


def _simulate_points(arm, deviation, n, seed):
    """Probe positions of the true arm in the instrument frame (rotated, shifted) plus noise,
    computed with the 4x4-transform FK (not the point-wise path the likelihood uses)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n, arm.num_joints))
    p = np.asarray(probe_positions(arm.table(jnp.asarray(deviation)), q, arm.tool, arm.convention))
    rot = Rotation.from_rotvec(BASE[:3]).as_matrix()
    xyz = p @ rot.T + BASE[3:] + NOISE_M * rng.standard_normal(p.shape)
    return PointData.from_arrays(q, xyz)


@pytest.fixture(scope="module")
def truth():
    arm = six_joint_arm()
    rng = np.random.default_rng(7)
    sd = np.where(arm.is_length(), 1e-3, 2e-3)
    return arm, sd * rng.standard_normal(arm.num_free)


@pytest.fixture(scope="module")
def points_only(truth):
    arm, deviation = truth
    points = _simulate_points(arm, deviation, 40, seed=2)  # the bundled tracker's shape
    model = point_model(arm)
    return model, points, *_fit(model, {"points": points}, make_prior(model))


def test_points_alone_recover_arm_and_base(truth, points_only):
    arm, deviation = truth
    model, points, mle, fsbm = points_only
    true = np.r_[deviation, BASE, np.log(NOISE_M)]
    z = (fsbm.mean - true) / fsbm.sd
    assert np.all(np.abs(z) < 4), dict(zip(model.names, z.round(2), strict=True))
    # 30 um noise, 40 points: the base is found to micrometres, lambda_points to its truth.
    base = fsbm.block("base")
    assert np.all(base.sd[3:] < 2e-5)
    assert np.exp(fsbm.value("lambda_points")) == pytest.approx(NOISE_M, rel=0.15)
    assert mle.diagnostics["scaled_gradient_max"] < 1e-6
    pred = predicted_points(fsbm.deviation, base.mean, arm, points)
    rms = np.sqrt(np.mean((np.asarray(points.xyz) - np.asarray(pred)) ** 2))
    assert rms == pytest.approx(NOISE_M, rel=0.15)


@pytest.mark.slow  # 36 s; mixed models on the paper arm run in tests/test_models.py
def test_mixed_lengths_and_points_add_information(truth, points_only):
    arm, deviation = truth
    true_lengths = np.r_[deviation, np.log(2e-4)]
    lengths = simulate_lengths(arm, true_lengths, num_lengths=200, seed=3)
    points = points_only[1]
    both = point_model(arm, with_lengths=True)
    # The length noise prior declared for this arm (0.2 +- 0.1 mm, not the paper's 4 mm).
    prior = make_prior(both, sigma_mm=0.2, sigma_halfrange_mm=0.1)
    _, fsbm = _fit(both, {"lengths": lengths, "points": points}, prior)
    alone = points_only[3]
    p = arm.num_free
    assert both.names[p] == "lambda" and both.names[-1] == "lambda_points"
    assert np.all(fsbm.block("deviation").sd < alone.block("deviation").sd)
    # Each noise level is estimated from its own data: 0.2 mm lengths, 30 um points.
    assert np.exp(fsbm.value("lambda")) == pytest.approx(2e-4, rel=0.2)
    assert np.exp(fsbm.value("lambda_points")) == pytest.approx(NOISE_M, rel=0.15)
    dev = fsbm.block("deviation")
    assert np.all(np.abs((dev.mean - deviation) / dev.sd) < 4)
    # Length predictions take the (deviations, lambda) block of the mixed posterior.
    pred = predict(length_model(arm), fsbm, lengths)
    assert pred.coverage() > 0.9


def test_too_few_points_for_the_base_is_a_clear_error(truth):
    arm, deviation = truth
    points = _simulate_points(arm, deviation, 2, seed=5)
    with pytest.raises(DataError, match="6 coordinate values for 15 fitted parameters"):
        fit_mle(point_model(arm), {"points": points})
    # Enough values, but all at one probe position: nothing places the instrument.
    same = PointData.from_arrays(
        np.repeat(np.asarray(points.angles[:1]), 8, 0), np.repeat(np.asarray(points.xyz[:1]), 8, 0)
    )
    with pytest.raises(DataError, match="at least 3 non-collinear"):
        fit_mle(point_model(arm), {"points": same})
    with pytest.raises(DataError, match=r"\(n, 3\)"):
        PointData.from_arrays(np.zeros((4, 6)), np.zeros((4, 2)))


def test_gradient_modes_agree(points_only, monkeypatch):
    """Above REVERSE_ABOVE parameters read, an unrolled model's predictions are differentiated
    by reverse mode (the gradient engines' form), a rolled one's by the forward-mode Jacobian:
    the two give the same gradient and Hessian of the log-likelihood."""
    import jax

    import bayesarm.model.kind as kind_module

    model, points, _, fsbm = points_only
    data = model.check_data({"points": points})
    monkeypatch.setattr(kind_module, "REVERSE_ABOVE", 0)  # its 15 parameters read: reverse
    x = jnp.asarray(fsbm.mean) + 1e-4 * jnp.linspace(-1, 1, model.num_params)
    out = {}
    for form in (model.rolled(), model.unrolled()):
        f = jax.jit(lambda v, d, m=form: m.log_likelihood(v, d))
        out[form.arm.unroll] = (
            np.asarray(jax.grad(f)(x, data)),
            np.asarray(jax.hessian(f)(x, data)),
        )
        traced = str(jax.make_jaxpr(lambda v, m=form: m.log_likelihood(v, data))(x))
        assert ("custom_jvp_call" in traced) == (not form.arm.unroll)  # which path it took
        assert set(re.findall(r"unroll=(\w+)", traced)) == {"1"}  # reverse mode: rolled too
    (g_fwd, h_fwd), (g_rev, h_rev) = out[False], out[True]
    scale = np.max(np.abs(g_fwd))
    assert scale > 0
    np.testing.assert_allclose(g_rev, g_fwd, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(h_rev, h_fwd, rtol=0, atol=1e-9 * np.max(np.abs(h_fwd)))
