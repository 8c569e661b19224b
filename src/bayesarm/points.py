"""Point measurements: probe positions measured by an external instrument (laser tracker, CMM)
in its own frame, with the unknown base transform estimated jointly; alone or mixed with lengths.

Model: a measured point is ``y = R(omega) p(phi, q) + t + e``, ``e ~ N(0, exp(2 lambda_points) I3)``
independently per coordinate, where ``p`` is the probe position in the arm's base frame (the same
:func:`bayesarm.kinematics.probe_xyz` the lengths use), ``omega`` a rotation vector and ``t`` a
translation (m) from the base frame to the instrument's. Its log-likelihood is added to the
length log-likelihood of :mod:`bayesarm.likelihood` (the lengths do not see the base), so a
mixed dataset is weighed by the two noise levels, each estimated: never an unweighted sum of
residuals.

Parameter vector of a :class:`PointModel`::

    (deviations..., [lambda,] base_rx, base_ry, base_rz, base_tx, base_ty, base_tz, lambda_points)

with ``lambda`` only when there are lengths. :func:`fit_points` starts at the nominal (or
length-regressed) arm, the base from a Kabsch fit of the predicted to the measured points and the
profile lambdas, maximises the likelihood (:func:`bayesarm.mle.maximise_log_likelihood`) and
applies FSBM (:func:`bayesarm.fsbm.fsbm_update`); ``Posterior.marginal`` gives the block that
length predictions (:func:`bayesarm.bounds.predict`) take.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from bayesarm.bounds import Prediction
from bayesarm.data import LengthData, PointData
from bayesarm.errors import DataError, NumericalError, require_x64
from bayesarm.fsbm import fsbm_update
from bayesarm.kinematics import Arm, probe_xyz
from bayesarm.likelihood import (
    NORMALISATIONS,
    LengthModel,
    gaussian_log_likelihood,
    log_likelihood,
)
from bayesarm.mle import maximise_log_likelihood, profile_lambda
from bayesarm.posterior import Posterior
from bayesarm.priors import Prior, lambda_prior, make_prior
from bayesarm.regression import fit_regression, rms

__all__ = [
    "BASE_NAMES",
    "PointData",
    "PointModel",
    "PointPrediction",
    "fit_points",
    "kabsch",
    "make_point_prior",
    "nominal_points_fit",
    "place_base",
    "point_log_likelihood",
    "point_names",
    "predict_points",
    "predicted_points",
    "rotation_matrix",
]

BASE_NAMES = ("base_rx", "base_ry", "base_rz", "base_tx", "base_ty", "base_tz")


def point_names(arm: Arm) -> tuple[str, ...]:
    """The parameters a point prediction takes: ``(deviations..., base (6), lambda_points)``
    (``Posterior.marginal`` of a mixed result gives them)."""
    return (*arm.free, *BASE_NAMES, "lambda_points")


def rotation_matrix(rotvec):
    """Rodrigues' formula, differentiable everywhere (a series near zero)."""
    theta2 = rotvec @ rotvec
    small = theta2 < 1e-12
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(theta)) / theta**2)
    x, y, z = rotvec
    k = jnp.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return jnp.eye(3) + a * k + b * (k @ k)


def predicted_points(deviation, base, arm: Arm, points: PointData):
    """``R(omega) p(phi, q) + t`` for every measured point; (n, 3), m."""
    table = arm.table(deviation)
    p = jnp.stack(probe_xyz(table, points.cos, points.sin, arm.tool, arm.convention), axis=-1)
    return p @ rotation_matrix(base[:3]).T + base[3:6]


def point_log_likelihood(params, arm: Arm, points: PointData):
    """Log-likelihood of the points at ``params = (deviation..., base (6), lambda_points)``."""
    p = arm.num_free
    r = points.xyz - predicted_points(params[:p], params[p : p + 6], arm, points)
    return gaussian_log_likelihood(r, params[p + 6])


def kabsch(source, target) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` minimising ``sum |R source_i + t - target_i|^2`` (proper rotation)."""
    source, target = np.asarray(source), np.asarray(target)
    ms, mt = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - ms).T @ (target - mt))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, mt - rot @ ms


@dataclasses.dataclass(frozen=True, eq=False)
class PointModel:
    """An arm, measured points and optionally lengths: one log-likelihood, their sum."""

    arm: Arm
    points: PointData
    lengths: LengthData | None = None
    normalisation: str = "gaussian"

    def __post_init__(self):
        require_x64()
        if self.normalisation not in NORMALISATIONS:
            raise DataError(f"unknown likelihood normalisation {self.normalisation!r}")
        for label, n in (
            ("points", self.points.angles.shape[-1]),
            ("lengths", None if self.lengths is None else self.lengths.num_joints),
        ):
            if n is not None and n != self.arm.num_joints:
                raise DataError(f"{label} have {n} joints, the arm {self.arm.num_joints}")

    @property
    def names(self) -> tuple[str, ...]:
        lam = ("lambda",) if self.lengths is not None else ()
        return (*self.arm.free, *lam, *BASE_NAMES, "lambda_points")

    @property
    def data(self):
        return (self.points, self.lengths)

    @property
    def log_likelihood_fn(self):
        return _compiled(self.arm, self.normalisation, self.lengths is not None)[0]

    @property
    def grad_hessian_fn(self):
        return _compiled(self.arm, self.normalisation, self.lengths is not None)[1]

    def log_likelihood(self, params) -> float:
        return float(self.log_likelihood_fn(jnp.asarray(params), self.data))


def _log_likelihood(x, data, arm, normalisation, with_lengths):
    points, lengths = data
    p = arm.num_free
    if not with_lengths:
        return point_log_likelihood(x, arm, points)
    length_part = log_likelihood(x[: p + 1], arm, lengths, normalisation)
    return length_part + point_log_likelihood(jnp.concatenate([x[:p], x[p + 1 :]]), arm, points)


@functools.lru_cache(maxsize=16)
def _compiled(arm: Arm, normalisation: str, with_lengths: bool):
    f = functools.partial(
        _log_likelihood, arm=arm, normalisation=normalisation, with_lengths=with_lengths
    )
    return jax.jit(f), jax.jit(lambda x, d: (jax.grad(f)(x, d), jax.hessian(f)(x, d)))


def make_point_prior(
    arm: Arm,
    *,
    with_lengths: bool,
    base_rotation_sd_rad: float = math.pi / 2,
    base_translation_sd_m: float = 10.0,
    sigma_points_mm: float = 0.05,
    sigma_points_halfrange_mm: float = 0.025,
    **length_prior,
) -> Prior:
    """The kinematic (and length lambda) prior of :func:`bayesarm.priors.make_prior`, a wide
    zero-mean prior on the base transform (the instrument is placed anywhere), and lambda_points
    from ``sigma_points_mm +- sigma_points_halfrange_mm`` (+- 2 sd, as for lengths)."""
    kin = make_prior(arm, **length_prior)
    keep = len(kin.names) if with_lengths else len(kin.names) - 1
    lam_mean, lam_sd = lambda_prior(sigma_points_mm, sigma_points_halfrange_mm)
    for label, v in (
        ("base_rotation_sd_rad", base_rotation_sd_rad),
        ("base_translation_sd_m", base_translation_sd_m),
    ):
        if not (math.isfinite(v) and v > 0):
            raise DataError(f"prior {label} must be a positive number, got {v}")
    sds = np.r_[[base_rotation_sd_rad] * 3, [base_translation_sd_m] * 3, lam_sd]
    cov = np.zeros((keep + 7, keep + 7))
    cov[:keep, :keep] = kin.cov[:keep, :keep]
    cov[keep:, keep:] = np.diag(sds**2)
    mean = np.r_[kin.mean[:keep], np.zeros(6), lam_mean]
    return Prior(names=(*kin.names[:keep], *BASE_NAMES, "lambda_points"), mean=mean, cov=cov)


def place_base(arm: Arm, points: PointData, deviation) -> tuple[np.ndarray, float]:
    """The base transform (rotation vector, translation) that best places the arm's predicted
    points on the measured ones (Kabsch), and the log RMS coordinate residual there."""
    nominal = np.asarray(predicted_points(jnp.asarray(deviation), jnp.zeros(6), arm, points))
    centred = nominal - nominal.mean(axis=0)
    if points.num_points < 3 or np.linalg.matrix_rank(centred, tol=1e-9) < 2:
        raise DataError("points: at least 3 non-collinear probe positions are needed for the base")
    rot, trans = kabsch(nominal, points.xyz)
    base = np.r_[Rotation.from_matrix(rot).as_rotvec(), trans]
    resid = np.asarray(points.xyz - predicted_points(jnp.asarray(deviation), base, arm, points))
    return base, float(np.log(np.sqrt(np.mean(resid**2))))


def nominal_points_fit(model: PointModel, prior: Prior) -> Posterior:
    """The nominal arm placed as well as it can be: zero deviations, the base fitted to the
    measured points (Kabsch), lambda_points from their RMS residual, the length lambda at its
    prior mean. A point estimate (``engine="nominal"``), what calibration improves on."""
    base, lam_points = place_base(model.arm, model.points, np.zeros(model.arm.num_free))
    lam = [prior.mean[model.names.index("lambda")]] if model.lengths is not None else []
    mean = np.r_[np.zeros(model.arm.num_free), lam, base, lam_points]
    return Posterior(names=model.names, mean=mean, engine="nominal")


def fit_points(
    model: PointModel, prior: Prior, *, mle: Posterior | None = None
) -> tuple[Posterior, Posterior]:
    """MLE and FSBM posterior of a point (or mixed) model: ``(mle, fsbm)``.

    Starts at the nominal arm (with lengths: the length regression), the base from a Kabsch fit
    of the predicted to the measured points and the profile lambdas. A previous ``mle`` of the
    same model (it does not depend on the prior) skips the fit.

    Raises
    ------
    DataError
        Too few points to fix the base (3 non-collinear at least), or a prior over other names.
    NumericalError
        From the MLE or FSBM (non-convergence, non-positive-definite curvature).
    """
    if prior.names != model.names:
        raise DataError(
            f"the prior is over {prior.names}, the model's parameters are {model.names}"
        )
    data = model.data

    def grad_hess(x):
        g, h = model.grad_hessian_fn(jnp.asarray(x), data)
        return np.asarray(g), np.asarray(h)

    if mle is None:
        mle = _point_mle(model, prior, grad_hess)
    elif mle.names != model.names:
        raise DataError(f"the MLE given is over {mle.names}, the model's are {model.names}")
    fsbm = fsbm_update(grad_hess, prior, mle.mean, normalisation=model.normalisation)
    return mle, fsbm


def _point_mle(model: PointModel, prior: Prior, grad_hess) -> Posterior:
    arm, points = model.arm, model.points
    p = arm.num_free
    deviation = np.zeros(p)
    head = []
    if model.lengths is not None:
        lengths = LengthModel(arm, model.lengths, model.normalisation)
        reg = fit_regression(lengths, scale=prior.sd[:p])
        deviation = reg.deviation
        resid = np.asarray(lengths.residuals_fn(jnp.asarray(deviation), model.lengths))
        head = [profile_lambda(rms(resid), model.normalisation)]
    base, lam_points = place_base(arm, points, deviation)
    x0 = np.r_[deviation, head, base, lam_points]
    return maximise_log_likelihood(
        model.log_likelihood, grad_hess, x0, model.names, normalisation=model.normalisation
    )


@dataclasses.dataclass(frozen=True, eq=False)
class PointPrediction(Prediction):
    """Predicted positions of measured points in the instrument's frame, with uncertainty (m).

    Per coordinate, as for lengths (eq. (27)): ``sd^2 = s1^2 + s2 + s3`` with ``s1`` the noise
    sd ``exp(E lambda_points)``, ``s2`` its uncertainty and ``s3`` (n, 3) the variance from the
    arm and base (first order for a Gaussian belief, exact over draws). Bounds are
    ``mean +- k sd`` per coordinate; ``error`` and ``covered`` are (n, 3).
    """

    data: PointData

    @property
    def measured(self) -> np.ndarray:
        """The measured positions, (n, 3)."""
        return self.data.xyz

    def rms_error(self) -> float:
        """RMS of the 3-D distance between measured and predicted points (m)."""
        return float(np.sqrt(np.mean(np.sum(self.error**2, axis=-1))))

    def summary_mm(self) -> dict[str, float]:
        """Per coordinate, mm: s1, sqrt(mean s2), mean sqrt(s3), mean total sd."""
        return {
            "s1": float(np.mean(self.s1) * 1e3),
            "s2": float(np.sqrt(np.mean(self.s2)) * 1e3),
            "s3": float(np.mean(np.sqrt(self.s3)) * 1e3),
            "total_mean": float(np.mean(self.sd) * 1e3),
        }


@functools.lru_cache(maxsize=16)
def _point_moment_fns(arm: Arm):
    p = arm.num_free

    def positions(x, points):
        return predicted_points(x[:p], x[p : p + 6], arm, points)

    def gaussian(mean, cov, points):
        xyz = positions(mean, points)
        jac = jax.jacfwd(positions)(mean, points)[..., : p + 6]  # (n, 3, p + 6)
        s3 = jnp.einsum("nci,ij,ncj->nc", jac, cov[: p + 6, : p + 6], jac)
        lam = mean[p + 6]
        s1 = jnp.full_like(xyz, jnp.exp(lam))
        s2 = jnp.full_like(xyz, jnp.exp(2 * lam) * cov[p + 6, p + 6])
        return xyz, s1, s2, s3

    return jax.jit(gaussian), jax.jit(jax.vmap(positions, in_axes=(0, None)))


def predict_points(
    arm: Arm, belief: Posterior, points: PointData, *, k: float = 2.0
) -> PointPrediction:
    """Predicted positions of ``points`` with per-coordinate sds and +-k sd bounds.

    ``belief`` is over :func:`point_names` (take ``marginal`` of a mixed result); draws are used
    if present, else the covariance, else the mean as a point estimate.
    """
    require_x64()
    names = point_names(arm)
    if belief.names != names:
        raise DataError(f"belief is over {belief.names}; point predictions take {names}")
    if not (np.isfinite(k) and k > 0):
        raise DataError(f"k must be a positive number of sds, got {k}")
    gaussian_fn, batch_fn = _point_moment_fns(arm)
    if belief.draws is not None:
        flat = belief.draws.reshape(-1, len(names))
        xyz = np.asarray(batch_fn(jnp.asarray(flat), points))
        noise = np.exp(flat[:, -1])
        mean = xyz.mean(axis=0)
        s1 = np.full_like(mean, noise.mean())
        s2 = np.full_like(mean, noise.var(ddof=1))
        s3 = xyz.var(axis=0, ddof=1)
    else:
        cov = np.zeros((len(names),) * 2) if belief.cov is None else belief.cov
        mean, s1, s2, s3 = (
            np.asarray(v) for v in gaussian_fn(jnp.asarray(belief.mean), jnp.asarray(cov), points)
        )
    result = PointPrediction(points, mean, s1, s2, s3, float(k), belief.engine)
    if not (np.all(np.isfinite(result.sd)) and np.all(np.isfinite(mean))):
        raise NumericalError(f"{belief.engine}: predicted points or sds are not finite")
    return result
