"""Encoder errors: a revolute joint's reading off its true angle by a periodic function of it.

An encoder disc mounted off its axis reads an angle off by a once-per-revolution sinusoid (its
eccentricity), a disc that is not flat or a gear train's runout by twice- and more-per-revolution
ones; the joint's offset is the constant term. So the joint stands at::

    q_j' = q_j + sum_k (s_jk sin(k q_j) + c_jk cos(k q_j)),        s_jk, c_jk ~ N(0, sd^2)

for the harmonics ``k`` asked for (``[encoder] harmonics``, default ``[1]``), with ``s_jk``,
``c_jk`` parameters of the ``encoder`` block (kind ``kinematic``: the arm's own, fitted with its
deviations; ``<joint>.sin<k>``, ``<joint>.cos<k>``, rad). A first harmonic is told from the
joint's offset by readings that span a good part of a turn: over a small range it looks like an
offset plus a scale error of the joint, and stays close to its prior where the data cannot tell
(the posterior says so). Prismatic joints have no harmonics (their errors are not periodic in a
turn), nor revolute joints whose reading does not change over the calibration. Prior sd:
``[prior] encoder_sd_urad`` (default 200 urad, 41 arcsec).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import jax.numpy as jnp
import numpy as np

from bayesarm.arms.serial import joints_setting, turned_readings
from bayesarm.errors import DataError, count, positive
from bayesarm.model.layout import Block

__all__ = ["ENCODER", "PRIOR_DEFAULTS", "EncoderErrors", "encoder_errors_for"]

#: Block name of the harmonics.
ENCODER = "encoder"
#: Prior sd of a harmonic's amplitude (urad).
PRIOR_DEFAULTS = MappingProxyType({"encoder_sd_urad": 200.0})
#: A revolute joint whose calibration readings spread (sd) less than this (rad) has no harmonics.
MIN_SPREAD_RAD = 1e-3
#: The highest harmonic accepted (a harmonic above the readings' resolution of a turn is noise).
MAX_HARMONIC = 32


@dataclasses.dataclass(frozen=True)
class EncoderErrors:
    """The joints with encoder harmonics (names, in the arm's order) and the harmonics (positive
    integers: 1 once per revolution); equal and hashable by value."""

    joints: tuple[str, ...]
    harmonics: tuple[int, ...] = (1,)

    def __post_init__(self):
        if isinstance(self.joints, str) or not isinstance(self.joints, Sequence):
            raise DataError(f"[encoder] joints must be a list of joint names: {self.joints!r}")
        object.__setattr__(self, "joints", tuple(str(j) for j in self.joints))
        if not self.joints:
            raise DataError("[encoder] no joint with encoder harmonics")
        harmonics = self.harmonics
        if isinstance(harmonics, str) or not isinstance(harmonics, Sequence) or not harmonics:
            raise DataError(
                f"[encoder] harmonics must be a list of positive integers, got {harmonics!r}"
            )
        checked = tuple(count(k, "[encoder] harmonics", least=1) for k in harmonics)
        if max(checked) > MAX_HARMONIC or len(set(checked)) != len(checked):
            raise DataError(
                f"[encoder] harmonics must be distinct integers from 1 to {MAX_HARMONIC}, got "
                f"{list(harmonics)}"
            )
        object.__setattr__(self, "harmonics", tuple(sorted(checked)))

    def joint_indices(self, arm) -> tuple[int, ...]:
        index = arm.joint_indices(self.joints, "[encoder] joints")
        prismatic = [j for j, i in zip(self.joints, index, strict=True) if arm.prismatic[i]]
        if prismatic:
            raise DataError(
                f"[encoder] {', '.join(prismatic)} are prismatic: encoder harmonics are of "
                "revolute joints"
            )
        return index

    def block(self, arm) -> Block:
        """``encoder``: ``<joint>.sin<k>``, ``<joint>.cos<k>`` per joint and harmonic, rad."""
        self.joint_indices(arm)
        names = tuple(
            f"{j}.{f}{k}" for j in self.joints for k in self.harmonics for f in ("sin", "cos")
        )
        return Block(ENCODER, names, "kinematic", ("rad",) * len(names))

    def prior(self, arm, settings: Mapping) -> dict:
        """``{encoder: (mean, sd)}``: zero mean, one sd for every amplitude."""
        sd = positive(settings["encoder_sd_urad"], "prior encoder_sd_urad") * 1e-6
        size = 2 * len(self.joints) * len(self.harmonics)
        return {ENCODER: (np.zeros(size), np.full(size, sd))}

    def readings(self, arm, params: Mapping, q, cos_q, sin_q):
        """``(q', cos q', sin q')``: every joint with harmonics moved by its error (JAX)."""
        index = self.joint_indices(arm)
        amp = params[ENCODER].reshape(len(index), len(self.harmonics), 2)
        k = jnp.asarray(self.harmonics, dtype=q.dtype)
        angle = q[..., jnp.asarray(index), None] * k  # (..., joints, harmonics)
        error = jnp.sum(amp[..., 0] * jnp.sin(angle) + amp[..., 1] * jnp.cos(angle), axis=-1)
        e = jnp.zeros(q.shape, error.dtype).at[..., jnp.asarray(index)].set(error)
        return turned_readings(q, cos_q, sin_q, e)

    def describe(self, arm, mean, sd) -> dict:
        """Each joint's harmonics: amplitude and phase of ``A sin(k q + phase)`` beside the
        fitted sine and cosine terms with their sds (urad)."""
        mean = np.asarray(mean).reshape(len(self.joints), len(self.harmonics), 2) * 1e6
        sd = np.asarray(sd).reshape(mean.shape) * 1e6
        joints = {}
        for j, m, s in zip(self.joints, mean, sd, strict=True):
            joints[j] = {
                f"harmonic {k}": {
                    "sin_urad": float(mk[0]),
                    "sin_sd_urad": float(sk[0]),
                    "cos_urad": float(mk[1]),
                    "cos_sd_urad": float(sk[1]),
                    "amplitude_urad": float(np.hypot(*mk)),
                    "phase_rad": float(np.arctan2(mk[1], mk[0])),
                }
                for k, mk, sk in zip(self.harmonics, m, s, strict=True)
            }
        return {
            "description": (
                "Encoder errors: the joint stands at reading + sum_k (sin_k sin(k q) + "
                "cos_k cos(k q)) = reading + sum_k amplitude_k sin(k q + phase_k)"
            ),
            "harmonics": list(self.harmonics),
            "joints": joints,
        }


def encoder_errors_for(
    arm, readings, settings: Mapping | None, where: str
) -> tuple[EncoderErrors | None, list]:
    """The encoder errors ``[encoder]`` asks for (``joints = "auto"`` or a list of revolute
    joints, ``harmonics`` a list of positive integers, default ``[1]``) on ``arm`` at the
    calibration ``readings``, and notes on the joints left out: with ``"auto"``, every revolute
    joint whose reading changes over the calibration. None where ``settings`` is None."""
    if settings is None:
        return None, []
    joints = settings.get("joints", "auto")
    harmonics = settings.get("harmonics", [1])
    revolute = [j for j, p in zip(arm.joint_names, arm.prismatic, strict=True) if not p]
    spread = dict(zip(arm.joint_names, np.asarray(readings).std(axis=0), strict=True))
    still = [j for j in revolute if spread[j] < MIN_SPREAD_RAD]
    chosen, fixed = joints_setting(joints, revolute, still, "encoder", where)
    notes = []
    if fixed and joints == "auto":
        notes.append(
            f"[encoder] no harmonics for {', '.join(fixed)}: their reading does not change "
            "over the calibration postures (a constant error is the joint's offset)"
        )
    elif fixed:
        notes.append(
            f"[encoder] the readings of {', '.join(fixed)} do not change over the calibration "
            "postures: their harmonics are not identifiable (they stay at their prior)"
        )
    if not chosen:
        raise DataError(f"{where}: [encoder] no revolute joint's reading changes over the postures")
    try:
        model = EncoderErrors(tuple(chosen), harmonics)
        model.joint_indices(arm)
    except DataError as err:
        raise DataError(f"{where}: {err}") from None
    return model, notes
