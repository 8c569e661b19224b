"""Point measurements: probe positions measured by an external instrument (laser tracker, CMM)
in its own frame, whose placement (the base transform) is estimated with the arm.

Model: a measured point is ``y = R(omega) p(phi, q) + t + e``, with (by default, the
:class:`~bayesarm.model.noise.Iid` noise model) ``e ~ N(0, exp(2 lambda_points) I3)``
independently per coordinate, where ``p`` is the probe position in the arm's base frame
(the same kinematics the lengths use), ``omega`` a rotation vector and ``t`` a translation (m)
from the base frame to the instrument's: the ``base`` block (kind ``placement``). The
log-likelihood is the noise model's; with lengths too, a model sums both, each with its own noise
level, never an unweighted sum of residuals.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from bayesarm.arms.serial import SerialArm, check_deviation
from bayesarm.errors import DataError, as_float64, expect, positive
from bayesarm.measurements.data import PointData
from bayesarm.model.compliance import COMPLIANCE, Compliance
from bayesarm.model.compliance import PRIOR_DEFAULTS as COMPLIANCE_DEFAULTS
from bayesarm.model.encoders import ENCODER, EncoderErrors
from bayesarm.model.encoders import PRIOR_DEFAULTS as ENCODER_DEFAULTS
from bayesarm.model.kind import Kind
from bayesarm.model.layout import Block
from bayesarm.model.markers import MARKERS, Markers
from bayesarm.model.markers import PRIOR_DEFAULTS as MARKER_DEFAULTS
from bayesarm.model.sessions import PRIOR_DEFAULTS as SESSION_DEFAULTS
from bayesarm.model.sessions import Sessions, rotation_matrix

__all__ = [
    "BASE_NAMES",
    "Points",
    "kabsch",
    "predicted_points",
    "rotation_matrix",
    "rotation_vector_near",
]

BASE_NAMES = ("base_rx", "base_ry", "base_rz", "base_tx", "base_ty", "base_tz")


def kabsch(source, target) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` minimising ``sum |R source_i + t - target_i|^2`` (proper rotation)."""
    source, target = np.asarray(source), np.asarray(target)
    ms, mt = source.mean(axis=0), target.mean(axis=0)
    u, _, vt = np.linalg.svd((source - ms).T @ (target - mt))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, mt - rot @ ms


def rotation_vector_near(rot, near) -> np.ndarray:
    """The rotation vector of ``rot`` nearest ``near``: every ``u (theta + 2 pi k)`` (``u`` the
    axis, ``theta`` the angle) is the same rotation, and a prior or a previous estimate picks
    which one the parameters describe (the principal one, ``|omega| <= pi``, for ``near = 0``)."""
    omega = Rotation.from_matrix(np.asarray(rot)).as_rotvec()
    theta = float(np.linalg.norm(omega))
    if theta < 1e-12:
        return omega
    axis = omega / theta
    k0 = round((float(axis @ np.asarray(near)) - theta) / (2 * math.pi))
    candidates = [axis * (theta + 2 * math.pi * k) for k in (k0 - 1, k0, k0 + 1)]
    return min(candidates, key=lambda c: float(np.sum((c - near) ** 2)))


def _world(
    arm: SerialArm,
    deviation,
    base,
    data,
    params=None,
    sessions=None,
    markers=None,
    compliance=None,
    encoder=None,
):
    """The predicted points in the instrument's frame, per coordinate; ``params`` (a block dict)
    holds the session, marker, compliance and encoder blocks where those models are given."""
    marker = None if markers is None else markers.offsets(params, data.marker)
    q = data.angles, data.cos, data.sin
    if encoder is not None:  # the readings' periodic errors (bayesarm.model.encoders)
        q = encoder.readings(arm, params, *q)
    if compliance is not None:  # the joints' give under their loads (bayesarm.model.compliance)
        q = compliance.readings(arm, params, *q)
    if sessions is None:
        x, y, z = arm.probe(deviation, *q, marker)
    else:  # each session's joint zeros and base frame (bayesarm.model.sessions)
        q = sessions.readings(arm, params, *q, data.session)
        x, y, z = sessions.move(params, data.session, *arm.probe(deviation, *q, marker))
    rot, t = rotation_matrix(base[:3]), base[3:6]
    return tuple(rot[i, 0] * x + rot[i, 1] * y + rot[i, 2] * z + t[i] for i in range(3))


def predicted_points(deviation, base, arm: SerialArm, points: PointData):
    """``R(omega) p(phi, q) + t`` for every measured point; (n, 3), m (not for differentiated
    code: it stacks the coordinates)."""
    deviation = check_deviation(arm, deviation, "predicted_points")
    expect(points, PointData, "predicted_points: points", "dataset.point_data(split)")
    base = as_float64(base, "predicted_points: base")
    if base.shape != (6,):
        raise DataError(
            f"predicted_points: base must be (rx, ry, rz, tx, ty, tz), got {base.shape}"
        )
    return jnp.stack(_world(arm, jnp.asarray(deviation), jnp.asarray(base), points), axis=-1)


#: The registration's alternations stop when the tool point and markers move less than this (m),
#: or after this many (each halves the error at least; a few dozen suffice from a tool 1 m off).
_REGISTRATION_TOL_M, _REGISTRATION_STEPS = 1e-10, 200


def _base_frame_points(arm, data, deviation, markers, offsets) -> np.ndarray:
    """(n, 3) predicted points in the arm's base frame (NumPy; sessions' effects at zero)."""
    params = None if markers is None else {MARKERS: jnp.asarray(offsets)}
    world = _world(arm, jnp.asarray(deviation), jnp.zeros(6), data, params, None, markers)
    return np.stack([np.asarray(v) for v in world], axis=-1)


def _register(arm, data, deviation, tool, markers, offsets, rot, trans):
    """Alternate the base (Kabsch, the rest held) and the points in the tip link (the free tool
    coordinates ``tool``, indices into ``deviation``, and the ``markers``' ``offsets``: linear
    least squares, the base held, the probe being affine in them) to a registration of the arm
    on the measured points: a block-coordinate descent on the sum of squared errors, which
    decreases at every step. Returns ``deviation, offsets, rot, trans``."""
    xyz = np.asarray(data.xyz)
    nominal = _base_frame_points(arm, data, deviation, markers, offsets)
    # d probe / d (tool point, marker offsets): constant (the probe is affine in them).
    moved = []
    for i in tool:
        step = deviation.copy()
        step[i] += 1.0
        moved.append(_base_frame_points(arm, data, step, markers, offsets) - nominal)
    for i in range(0 if offsets is None else offsets.size):
        step = offsets.copy()
        step[i] += 1.0
        moved.append(_base_frame_points(arm, data, deviation, markers, step) - nominal)
    jac = np.stack(moved, axis=-1)  # (n, 3, unknowns)
    for _ in range(_REGISTRATION_STEPS):
        lhs = np.einsum("ij,njk->nik", rot, jac).reshape(-1, jac.shape[-1])
        rhs = (xyz - trans - nominal @ rot.T).reshape(-1)
        change = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
        deviation[tool] += change[: len(tool)]
        if offsets is not None:
            offsets = offsets + change[len(tool) :]
        nominal = nominal + jac @ change
        rot, trans = kabsch(nominal, xyz)
        if np.max(np.abs(change)) < _REGISTRATION_TOL_M:
            break
    return deviation, offsets, rot, trans


@dataclasses.dataclass(frozen=True)
class Points(Kind):
    """Probe positions in an instrument's frame (m per coordinate); noise ``lambda_points``,
    placement ``base``; with ``sessions`` (:class:`~bayesarm.model.sessions.Sessions`), every
    session's re-homed joint zeros and moved base frame as random effects."""

    sessions: Sessions | None = None
    markers: Markers | None = None
    compliance: Compliance | None = None
    encoder: EncoderErrors | None = None

    key = "points"
    noise = "lambda_points"
    quantity = "coordinate"
    dim = "point"
    components = ("x", "y", "z")
    group_name = "probe position"
    data_type = PointData
    noise_defaults = MappingProxyType({"sigma_points_mm": 0.05, "sigma_points_halfrange_mm": 0.025})
    placement_defaults = MappingProxyType(
        {
            "base_rotation_sd_rad": math.pi / 2,
            "base_translation_sd_m": 10.0,
            **SESSION_DEFAULTS,
            **MARKER_DEFAULTS,
            **COMPLIANCE_DEFAULTS,
            **ENCODER_DEFAULTS,
        }
    )

    def __post_init__(self):
        if self.sessions is not None and not isinstance(self.sessions, Sessions):
            raise DataError(f"points: sessions must be a Sessions, got {self.sessions!r}")
        if self.markers is not None and not isinstance(self.markers, Markers):
            raise DataError(f"points: markers must be a Markers, got {self.markers!r}")
        if self.compliance is not None and not isinstance(self.compliance, Compliance):
            raise DataError(f"points: compliance must be a Compliance, got {self.compliance!r}")
        if self.encoder is not None and not isinstance(self.encoder, EncoderErrors):
            raise DataError(f"points: encoder must be an EncoderErrors, got {self.encoder!r}")

    def placement_blocks(self, arm):
        out = [Block("base", BASE_NAMES, "placement", ("rad",) * 3 + ("m",) * 3)]
        if self.markers is not None:
            out.append(self.markers.block())
        if self.compliance is not None:
            out.append(self.compliance.block(arm))
        if self.encoder is not None:
            out.append(self.encoder.block(arm))
        if self.sessions is not None:
            out.extend(self.sessions.blocks(arm))
        return tuple(out)

    def predict_values(self, arm, params, data):
        return _world(
            arm,
            params["deviation"],
            params["base"],
            data,
            params,
            self.sessions,
            self.markers,
            self.compliance,
            self.encoder,
        )

    def observed(self, data):
        return tuple(data.xyz[:, k] for k in range(3))

    def with_observed(self, data, values):
        return data._replace(xyz=jnp.stack(values, axis=-1))

    def num_measurements(self, data):
        return data.num_points

    def check(self, arm, data):
        if not isinstance(data, PointData):
            raise DataError(f"points: expected PointData, got {type(data).__name__}")
        if data.angles.shape[-1] != arm.num_joints:
            raise DataError(f"points have {data.angles.shape[-1]} joints, the arm {arm.num_joints}")
        if data.num_points == 0:  # a design's empty region: nothing to index
            return
        for field, model in (("session", self.sessions), ("marker", self.markers)):
            index = np.asarray(getattr(data, field))
            count = 1 if model is None else len(model.names)
            if (model is not None or field == "marker") and (
                index.min() < 0 or index.max() >= count
            ):
                raise DataError(
                    f"points: {field} indices up to {index.max()}, the model has {count} {field}(s)"
                )

    def place(self, arm, data, deviation, near):
        """The base transform placing the arm's predicted points on the measured ones (Kabsch),
        its rotation vector the one nearest ``near["base"]``; with a free tool point
        (:meth:`~bayesarm.arms.serial.SerialArm.tool_parameters`) or several markers, a
        registration of the arm with ``deviation`` otherwise held: the base, the tool point and
        the markers' points that best place the predicted points on the measured ones (returned
        in ``deviation`` and ``markers``)."""
        deviation = np.array(deviation, dtype=np.float64)
        markers = self.markers
        offsets = None if markers is None else np.zeros(len(markers.block().names))
        nominal = _base_frame_points(arm, data, deviation, markers, offsets)
        centred = nominal - nominal.mean(axis=0)
        if data.num_points < 3 or np.linalg.matrix_rank(centred, tol=1e-9) < 2:
            raise DataError(
                "points: at least 3 non-collinear probe positions are needed to place the "
                f"instrument (base transform); got {data.num_points}"
            )
        rot, trans = kabsch(nominal, np.asarray(data.xyz))
        tool = [arm.free.index(n) for n in arm.tool_parameters()]
        if tool or markers is not None:
            deviation, offsets, rot, trans = _register(
                arm, data, deviation, tool, markers, offsets, rot, trans
            )
        near = np.zeros(6) if near.get("base") is None else np.asarray(near["base"])
        out = {"base": np.r_[rotation_vector_near(rot, near[:3]), trans]}
        if tool:
            out["deviation"] = deviation
        if markers is not None:
            out[MARKERS] = offsets
        return out

    def placement_prior(self, arm, settings):
        for key in ("base_rotation_sd_rad", "base_translation_sd_m"):
            positive(settings[key], f"prior {key}")
        mean = np.asarray(settings.get("base_mean", np.zeros(6)), dtype=np.float64)
        sd = np.r_[[settings["base_rotation_sd_rad"]] * 3, [settings["base_translation_sd_m"]] * 3]
        out = {"base": (mean, sd)}
        if self.markers is not None:
            out.update(self.markers.prior(settings))
        if self.compliance is not None:
            out.update(self.compliance.prior(arm, settings))
        if self.encoder is not None:
            out.update(self.encoder.prior(arm, settings))
        if self.sessions is not None:
            out.update(self.sessions.prior(arm, settings))
        return out

    def labels(self, data):
        if self.markers is None:
            return {"point": data.point}
        return {"point": data.point, "marker": data.marker}

    def readings(self, data):
        return np.asarray(data.angles)

    def from_readings(self, readings):
        return PointData.from_arrays(readings, np.zeros((len(readings), 3)))

    def label(self, labels):
        if "marker" in labels:  # p12.B: marker B at posture 12
            return f"p{labels['point']}.{self.markers.names[labels['marker']]}"
        return f"p{labels['point']}"

    def describe_placement(self, block, mean, sd, arm=None) -> dict:
        """The instrument frame from the arm's base, ``y = R x + t``, with sds (rad, m); the
        markers' points (:meth:`~bayesarm.model.markers.Markers.describe`; with ``arm``, the
        calibrated arm, each marker's point in the tip link too)."""
        if block == MARKERS:
            return self.markers.describe(mean, sd, None if arm is None else arm.tool)
        if block == COMPLIANCE:
            return self.compliance.describe(arm, mean, sd)
        if block == ENCODER:
            return self.encoder.describe(arm, mean, sd)
        return {
            "description": "The instrument's frame from the arm's base, y = R x + t",
            "rotation_vector_rad": [float(v) for v in mean[:3]],
            "matrix": np.asarray(rotation_matrix(jnp.asarray(mean[:3]))).tolist(),
            "translation_m": [float(v) for v in mean[3:]],
            "sd": dict(zip(BASE_NAMES, (float(v) for v in sd), strict=True)),
        }
