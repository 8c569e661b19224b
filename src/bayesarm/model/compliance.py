"""Joint compliance: joints that give under the arm's own weight (and a payload).

A real joint is a spring: gear trains, belts and harmonic drives wind up under load, so the
joint stands a little past its encoder's reading, by its load over its stiffness. Under gravity
alone the load at readings ``q`` is the static torque (revolute, N m) or force (prismatic, N)
``g_j(q)`` of every mass after the joint (the URDF's ``<inertial>`` masses and centres,
:meth:`bayesarm.arms.urdf.UrdfArm.gravity_torques`, with an optional payload at the tool point),
so the joint's position is::

    q_j' = q_j + c_j g_j(q),        c_j ~ N(0, sd_c^2)

with ``c_j`` its compliance (rad/(N m), or m/N), a parameter of the ``compliance`` block (kind
``kinematic``: the arm's own, fitted with its deviations; parameters ``<joint>.compliance``).
The loads are computed at the arm as described (first order: a deviation changes them by a
fraction of itself). A joint whose load does not change over the calibration postures (an axis
along gravity; a vertical prismatic torso, whose load is its constant weight) deflects by a
constant, which its offset already is: it has no compliance of its own to identify, and
:func:`compliance_for` leaves it out and says so. Prior sds: ``[prior] compliance_sd_urad_per_nm``
(default 50: a stiffness of about 2e4 N m/rad) and ``compliance_sd_um_per_n`` (default 10).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import jax.numpy as jnp
import numpy as np

from bayesarm.arms.serial import joints_setting, turned_readings
from bayesarm.errors import DataError, as_float64, positive
from bayesarm.model.layout import Block

__all__ = [
    "COMPLIANCE",
    "GRAVITY",
    "PRIOR_DEFAULTS",
    "Compliance",
    "compliance_for",
]

#: Block name of the compliances.
COMPLIANCE = "compliance"
#: Standard gravity in the base frame (m/s^2): the base link's z axis up.
GRAVITY = (0.0, 0.0, -9.80665)
#: Prior sds of a compliance: rad/(N m) in urad/(N m), m/N in um/N.
PRIOR_DEFAULTS = MappingProxyType(
    {"compliance_sd_urad_per_nm": 50.0, "compliance_sd_um_per_n": 10.0}
)
#: A joint whose load varies over the calibration postures by less than this fraction of the
#: largest joint's variation (sd) has no identifiable compliance.
MIN_RELATIVE_SPREAD = 1e-3


@dataclasses.dataclass(frozen=True)
class Compliance:
    """The compliant joints (names, in the arm's order), the payload at the tool point (kg) and
    gravity in the base frame (m/s^2); equal and hashable by value."""

    joints: tuple[str, ...]
    payload_kg: float = 0.0
    gravity: tuple[float, float, float] = GRAVITY

    def __post_init__(self):
        if isinstance(self.joints, str) or not isinstance(self.joints, Sequence):
            raise DataError(f"compliance: joints must be a list of joint names: {self.joints!r}")
        object.__setattr__(self, "joints", tuple(str(j) for j in self.joints))
        if not self.joints:
            raise DataError("compliance: no compliant joint")
        payload = float(as_float64(self.payload_kg, "[compliance] payload_kg"))
        if not np.isfinite(payload) or payload < 0:
            raise DataError(f"[compliance] payload_kg must be >= 0 kg, got {self.payload_kg!r}")
        gravity = as_float64(self.gravity, "[compliance] gravity")
        if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
            raise DataError(f"[compliance] gravity must be 3 numbers (m/s^2), got {self.gravity}")
        object.__setattr__(self, "payload_kg", payload)
        object.__setattr__(self, "gravity", tuple(float(v) for v in gravity))

    def joint_indices(self, arm) -> tuple[int, ...]:
        return arm.joint_indices(self.joints, "[compliance] joints")

    def block(self, arm) -> Block:
        """``compliance``: ``<joint>.compliance``, rad/(N m) or m/N."""
        index = self.joint_indices(arm)
        units = ["m/N" if arm.prismatic[j] else "rad/N m" for j in index]
        return Block(COMPLIANCE, tuple(f"{j}.compliance" for j in self.joints), "kinematic", units)

    def prior(self, arm, settings: Mapping) -> dict:
        """``{compliance: (mean, sd)}``: zero mean (the data say which way a joint gives)."""
        sd_r = positive(settings["compliance_sd_urad_per_nm"], "prior compliance_sd_urad_per_nm")
        sd_p = positive(settings["compliance_sd_um_per_n"], "prior compliance_sd_um_per_n")
        sd = [sd_p * 1e-6 if arm.prismatic[j] else sd_r * 1e-6 for j in self.joint_indices(arm)]
        return {COMPLIANCE: (np.zeros(len(sd)), np.array(sd))}

    def loads(self, arm, q):
        """(..., joints) load of every compliant joint at readings ``q`` (N m or N; JAX)."""
        loads = arm.gravity_torques(q, self.gravity, self.payload_kg)
        return loads[..., jnp.asarray(self.joint_indices(arm))]

    def readings(self, arm, params: Mapping, q, cos_q, sin_q):
        """``(q', cos q', sin q')``: every compliant joint moved by its compliance times its
        load (JAX)."""
        index = jnp.asarray(self.joint_indices(arm))
        shift = params[COMPLIANCE] * self.loads(arm, q)
        e = jnp.zeros(q.shape, shift.dtype).at[..., index].set(shift)
        return turned_readings(q, cos_q, sin_q, e)

    def describe(self, arm, mean, sd) -> dict:
        """Each joint's compliance with its sd (urad/(N m) or um/N)."""
        index = self.joint_indices(arm)
        return {
            "description": (
                "Joint compliance under gravity: the joint stands at reading + compliance x load"
            ),
            "payload_kg": self.payload_kg,
            "gravity_m_s2": list(self.gravity),
            "joints": {
                j: {
                    "unit": "um/N" if arm.prismatic[i] else "urad/(N m)",
                    "compliance": float(m) * 1e6,
                    "sd": float(s) * 1e6,
                }
                for j, i, m, s in zip(self.joints, index, mean, sd, strict=True)
            },
        }


def compliance_for(
    arm, readings, settings: Mapping | None, where: str
) -> tuple[Compliance | None, list]:
    """The compliance model ``[compliance]`` asks for (``joints = "auto"`` or a list of names,
    ``payload_kg``, ``gravity``) on ``arm`` at the calibration ``readings``, and notes on the
    joints left out: with ``"auto"``, every joint whose load varies over the readings (a joint
    whose load is constant deflects by a constant: its offset). None where ``settings`` is None
    (no ``[compliance]``)."""
    if settings is None:
        return None, []
    if getattr(arm, "mass", None) is None:
        raise DataError(
            f"{where}: [compliance] needs the arm's masses: a URDF arm whose links have "
            "<inertial> elements (mass and origin)"
        )
    joints = settings.get("joints", "auto")
    payload, gravity = settings.get("payload_kg", 0.0), settings.get("gravity", GRAVITY)
    try:
        probe = Compliance(arm.joint_names, payload, tuple(gravity))
    except TypeError:
        raise DataError(f"{where}: [compliance] gravity must be 3 numbers (m/s^2)") from None
    loads = np.asarray(probe.loads(arm, np.asarray(readings)))
    spread = loads.std(axis=0)
    moving = spread > MIN_RELATIVE_SPREAD * spread.max()
    still = [j for j, m in zip(arm.joint_names, moving, strict=True) if not m]
    chosen, fixed = joints_setting(joints, arm.joint_names, still, "compliance", where)
    notes = []
    if fixed and joints == "auto":
        notes.append(
            f"[compliance] no compliance for {', '.join(fixed)}: their load does not change "
            "over the calibration postures (a constant deflection is the joint's offset)"
        )
    elif fixed:
        notes.append(
            f"[compliance] the loads of {', '.join(fixed)} do not change over the calibration "
            "postures: their compliance is not identifiable (it stays at its prior)"
        )
    if not chosen:
        raise DataError(f"{where}: [compliance] no joint's load changes over the postures")
    return Compliance(tuple(chosen), payload, tuple(gravity)), notes
