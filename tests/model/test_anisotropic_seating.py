"""The anisotropic seating error model (bayesarm.model.seating.AnisotropicSeating): its moments
against an independent Monte Carlo of the exact law, its isotropic limit, its closed-form level
derivatives, what it measures on flat and non-coplanar artifacts, and its refusals."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayesarm import DataError, calibrate, load_dataset, model_for, prior_for
from bayesarm.cli import main
from bayesarm.datasets.recipes import TRACKER_TRUE_DEVIATION, six_dof_arm
from bayesarm.datasets.simulate import write_simulated_dataset
from bayesarm.measurements.data import LengthData
from bayesarm.model.seating import AnisotropicSeating, Seating

from helpers import copy_paper_dataset


def _artifact(seed=0, num_configs=3, num_holes=5):
    """Lengths between every pair of holes of a non-coplanar artifact (holes 0.1 m apart, up to
    0.1 m in height), each hole with an axis of its own, in ``num_configs`` placements."""
    rng = np.random.default_rng(seed)
    holes = rng.uniform(-0.1, 0.1, (num_holes, 3))
    axes = rng.normal(size=(num_holes, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    ia, ib = np.triu_indices(num_holes, 1)
    m, n = ia.size * num_configs, ia.size
    d = np.tile(holes[ia] - holes[ib], (num_configs, 1))
    config = np.repeat(np.arange(num_configs), n)
    seat_a = config * num_holes + np.tile(ia, num_configs)
    seat_b = config * num_holes + np.tile(ib, num_configs)
    length = np.linalg.norm(d, axis=1)
    data = LengthData.create(
        np.zeros((m, 3)), np.zeros((m, 3)), length, config=config,
        hole_a=np.tile(ia, num_configs), hole_b=np.tile(ib, num_configs), seat_a=seat_a,
        seat_b=seat_b, direction=d / length[:, None],
        axes=np.stack([axes[np.tile(ia, num_configs)], axes[np.tile(ib, num_configs)]], 1),
    )  # fmt: skip
    return data, holes, axes


def test_moments_are_the_exact_laws_and_isotropic_in_the_limit():
    """A seating error ``sigma_p^2 (I - n n^T) + sigma_a^2 n n^T`` about each hole's own axis:
    the residuals ``|d| - |d + e_a - e_b|`` drawn here with NumPy (not the model's simulation)
    have the model's mean and covariance to Monte Carlo error (errors of a tenth of the hole
    spacing: the second-order part matters), and the model's own draws have them too; with
    equal sds the model is the isotropic one."""
    data, holes, axes = _artifact()
    noise = jnp.log(jnp.array([1e-6, 4e-3, 12e-3]))
    model = AnisotropicSeating()
    prepared = model.prepare(None, data)
    assert prepared.seatings.num_shapes == 2
    mean = np.asarray(model.mean(None, noise, prepared)[0])
    cov = np.asarray(model.covariance(None, noise, prepared))
    # NumPy Monte Carlo of the exact law
    rng = np.random.default_rng(1)
    draws = 40000
    seats = 3 * len(holes)
    z = rng.standard_normal((draws, seats, 3))
    axis = np.tile(axes, (3, 1))
    along = np.einsum("sk,sl->skl", axis, axis)
    shape = 4e-3 * (np.eye(3) - along) + 12e-3 * along
    e = np.einsum("skl,nsl->nsk", shape, z)
    d = np.asarray(data.length)[:, None] * np.asarray(data.direction)
    moved = np.linalg.norm(d + e[:, data.seat_a] - e[:, data.seat_b], axis=-1)
    resid = np.asarray(data.length) - moved + 1e-6 * rng.standard_normal(moved.shape)
    sd = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(np.sqrt(np.var(resid, axis=0)), sd, rtol=0.03)
    np.testing.assert_allclose(resid.mean(axis=0), mean, atol=5 * sd.max() / np.sqrt(draws))
    corr = cov / np.outer(sd, sd)
    np.testing.assert_allclose(np.corrcoef(resid.T), corr, atol=0.03)
    # the model's own draws: the same law
    keys = jax.random.split(jax.random.PRNGKey(0), 20000)
    zero = jnp.zeros(data.num_lengths)
    sims = jax.vmap(lambda k: model.simulate(k, None, (zero,), noise, prepared)[0])(keys)
    np.testing.assert_allclose(np.sqrt(np.var(np.asarray(sims), axis=0)), sd, rtol=0.04)
    np.testing.assert_allclose(np.corrcoef(np.asarray(sims).T), corr, atol=0.04)
    # equal sds: the isotropic model
    iso = Seating()
    level = jnp.log(jnp.array([1e-6, 4e-3, 4e-3]))
    iso_data = iso.prepare(None, data)
    np.testing.assert_allclose(
        model.covariance(None, level, prepared), iso.covariance(None, level[:2], iso_data),
        rtol=1e-12, atol=1e-20,
    )  # fmt: skip
    np.testing.assert_allclose(
        model.mean(None, level, prepared)[0], iso.mean(None, level[:2], iso_data)[0], rtol=1e-12
    )
    np.testing.assert_allclose(
        model.sd(None, noise, prepared)[0], sd, rtol=1e-12
    )  # the diagonal of the covariance


def test_closed_form_derivatives_of_the_three_levels():
    """The closed-form gradient and Hessian in (own, across, along) equal automatic
    differentiation through the Cholesky factors, near the truth and with a level far in its
    flat tail."""
    data, _, _ = _artifact(seed=2, num_configs=4)
    model = AnisotropicSeating(floor_mm=0.0005)
    s = model.prepare(None, data).seatings
    residual = jnp.asarray(np.random.default_rng(3).normal(size=data.num_lengths) * 3e-5)

    def f(v):
        return jnp.sum(model._group_log_likelihood(residual, s, model._variances(v)))

    closed = jax.jit(lambda v: model._level_derivatives(residual, s, v))
    autodiff = jax.jit(lambda v: (f(v), jax.grad(f)(v), jax.hessian(f)(v)))
    for v in ([-11.0, -10.5, -9.5], [-22.0, -10.0, -11.0], [-10.0, -12.0, -21.0]):
        (value, g, h), (value2, g2, h2) = closed(jnp.asarray(v)), autodiff(jnp.asarray(v))
        assert float(value) == pytest.approx(float(value2), rel=1e-12)
        np.testing.assert_allclose(g, g2, rtol=1e-9, atol=1e-9 * np.abs(g).max())
        np.testing.assert_allclose(h, h2, rtol=1e-9, atol=1e-9 * np.abs(h).max())


def test_the_model_needs_the_holes_axes(paper, tmp_path, capsys):
    """Without [artifact] hole_axis the model is a one-line error naming it, from the API and
    the CLI; a bad axis is one too; compare-models leaves the model out where there is none."""
    with pytest.raises(DataError, match=r"\[artifact\] hole_axis"):
        model_for(paper.with_error_model("seating-anisotropic"))
    folder = copy_paper_dataset(tmp_path / "paper")
    rc = main(["calibrate", str(folder), "--error-model", "seating-anisotropic", "--out",
               str(tmp_path / "out")])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert rc != 0 and "hole_axis" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
    toml = folder / "dataset.toml"
    text = toml.read_text()
    for bad in ("[0, 0, 0]", "[0, 1]", '"z"'):
        toml.write_text(text.replace('unit = "mm"\n', f'unit = "mm"\nhole_axis = {bad}\n', 1))
        with pytest.raises(DataError, match=r"\[artifact\] hole_axis must be three numbers"):
            load_dataset(folder)
    toml.write_text(text.replace('unit = "mm"\n', 'unit = "mm"\nhole_axis = [0, 0, 2]\n', 1))
    ds = load_dataset(folder)
    np.testing.assert_array_equal(ds.hole_axes, np.tile([0.0, 0.0, 1.0], (len(ds.hole_ids), 1)))
    from bayesarm.model.registry import error_models_for

    assert "seating-anisotropic" in error_models_for(ds)
    assert "seating-anisotropic" not in error_models_for(paper)
    with pytest.raises(DataError, match="hole axes must have shape"):
        dataclasses.replace(paper, hole_axes=np.ones((2, 3)))


@pytest.mark.slow  # two campaigns, three calibrations: ~2 min
def test_the_axial_error_is_measured_where_the_holes_are_at_different_heights(tmp_path):
    """Simulated through the arm's inverse kinematics (in the base frame, not the model's
    draws): seatings 20 um across the holes' axis and 80 um along it. With holes over 100 mm of
    height the model recovers both (95 % intervals) where the isotropic one averages them;
    on a flat plate the lengths lie across the axes, the axial sd moves them by sigma_a^2 / L
    only, and its posterior is its prior."""
    prior = (
        "length_noise_mm = 0.002\nlength_noise_halfrange_mm = 0.0019\nseating_sd_mm = 0.03\n"
        "seating_sd_halfrange_mm = 0.029\naxial_sd_mm = 0.03\naxial_sd_halfrange_mm = 0.029\n"
    )

    def campaign(depth):
        folder = write_simulated_dataset(
            tmp_path / f"d{depth}", six_dof_arm(), TRACKER_TRUE_DEVIATION, num_configs=30,
            seed=8, prior_toml=prior, seating_sd_mm=0.02, axial_sd_mm=0.08, depth_mm=depth,
            reading_noise_rad=1e-6,
        )  # fmt: skip
        return load_dataset(folder).with_error_model("seating-anisotropic")

    def interval(post, name):
        i = post.names.index(name)
        sd = np.sqrt(post.cov[i, i])
        return np.exp(post.mean[i] - 2 * sd) * 1e6, np.exp(post.mean[i] + 2 * sd) * 1e6, sd

    deep = calibrate(campaign(100.0)).fsbm
    low, high, _ = interval(deep, "lambda_seating")
    assert low < 20 < high and high < 30
    low, high, _ = interval(deep, "lambda_axial")
    assert low < 80 < high and low > 50
    plate = campaign(0.0)
    flat = calibrate(plate).fsbm
    low, high, _ = interval(flat, "lambda_seating")
    assert low < 20 < high
    belief = prior_for(plate)
    i = belief.names.index("lambda_axial")
    assert interval(flat, "lambda_axial")[2] > 0.9 * np.sqrt(belief.cov[i, i])
