"""Measurement sessions: what changes between the days an arm is measured on.

Between sessions a real arm is re-homed (every joint's zero moves a little: an offset added to
its reading) and the instrument, or the arm's base, is set up again (a small rigid motion of the
base frame). Within a session those are the same for every measurement. :class:`Sessions` gives
each session ``s`` of a dataset its own effects, random effects about the arm's calibrated
values::

    q_s = q + e_s,                 e_s ~ N(0, tau_q^2)       (per joint: rad, or m if prismatic)
    p_s = R(w_s) p(phi, q_s) + u_s,  w_s ~ N(0, tau_w^2), u_s ~ N(0, tau_u^2)   (the base frame)

with the between-session sds ``tau`` from the prior settings (``session_offset_sd_mrad``,
``session_offset_sd_mm``, ``session_base_rotation_sd_mrad``, ``session_base_translation_sd_mm``).
The effects are parameters of kind ``random`` (:mod:`bayesarm.model.layout`): a fit from data
alone holds them at zero (they cannot be told from the arm's own offsets and base there), and the
prior ties them to the arm's values; FSBM and NUTS estimate every session's effects with the
rest. A session that has no calibration data (a new day) keeps its prior: predictions there
carry the between-session variance, which is what a measurement tomorrow will see.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.arms.serial import SerialArm, turned_readings
from bayesarm.errors import DataError, distinct_names, label_list, positive
from bayesarm.model.layout import Block

__all__ = ["OFFSETS", "PRIOR_DEFAULTS", "SESSION_BASE", "Sessions", "rotation_matrix"]

#: Block names of the effects.
OFFSETS, SESSION_BASE = "session_offsets", "session_base"
#: The between-session sds (prior settings) and their defaults: a re-homed joint's zero, a
#: re-established base frame.
PRIOR_DEFAULTS = MappingProxyType(
    {
        "session_offset_sd_mrad": 0.5,
        "session_offset_sd_mm": 0.5,
        "session_base_rotation_sd_mrad": 0.5,
        "session_base_translation_sd_mm": 0.5,
    }
)
_BASE = ("rx", "ry", "rz", "tx", "ty", "tz")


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


@dataclasses.dataclass(frozen=True)
class Sessions:
    """The sessions of a dataset and the effects each has; equal and hashable by value.

    Parameters
    ----------
    names : tuple of str
        The sessions, in the order the data's ``session`` indices use.
    joints : tuple of str, or None
        The joints whose zero moves between sessions (their names, :attr:`SerialArm.joint_names`);
        None: every joint; empty: none.
    base : bool
        Whether the base frame moves between sessions.
    """

    names: tuple[str, ...]
    joints: tuple[str, ...] | None = None
    base: bool = True

    def __post_init__(self):
        object.__setattr__(self, "names", distinct_names(self.names, "session"))
        if self.joints is not None:
            object.__setattr__(self, "joints", label_list(self.joints, "sessions: joints"))
        if not isinstance(self.base, bool):
            raise DataError(f"sessions: base must be true or false, got {self.base!r}")

    def joint_indices(self, arm: SerialArm) -> tuple[int, ...]:
        """Positions of the joints with an offset effect among the arm's movable joints."""
        if self.joints is None:
            return tuple(range(arm.num_joints))
        return arm.joint_indices(self.joints, "[sessions] offsets")

    def blocks(self, arm: SerialArm) -> tuple[Block, ...]:
        """``session_offsets`` (``joint@session``) and ``session_base`` (``rx@session``, ...)."""
        out = []
        joints = self.joint_indices(arm)
        if joints:
            names = [f"{arm.joint_names[j]}@{s}" for s in self.names for j in joints]
            units = [arm.reading_units[j] for _ in self.names for j in joints]
            out.append(Block(OFFSETS, tuple(names), "random", tuple(units)))
        if self.base:
            names = [f"base_{b}@{s}" for s in self.names for b in _BASE]
            units = [u for _ in self.names for u in ("rad",) * 3 + ("m",) * 3]
            out.append(Block(SESSION_BASE, tuple(names), "random", tuple(units)))
        return tuple(out)

    def prior(self, arm: SerialArm, settings: Mapping) -> dict:
        """``{block: (mean, sd)}``: zero-mean effects with the between-session sds."""
        sd = {k: positive(settings[k], f"prior {k}") * 1e-3 for k in PRIOR_DEFAULTS}
        return {
            block: (np.zeros(len(keys)), np.array([sd[k] for k in keys]))
            for block, keys in self.settings(arm).items()
        }

    def settings(self, arm: SerialArm) -> dict[str, list[str]]:
        """``{block: the prior setting (a key of PRIOR_DEFAULTS) of each of its parameters}``:
        the groups of effects that share a between-session sd."""
        out = {}
        joints = self.joint_indices(arm)
        if joints:
            keys = [
                "session_offset_sd_mm" if arm.prismatic[j] else "session_offset_sd_mrad"
                for j in joints
            ]
            out[OFFSETS] = keys * len(self.names)
        if self.base:
            keys = ["session_base_rotation_sd_mrad"] * 3 + ["session_base_translation_sd_mm"] * 3
            out[SESSION_BASE] = keys * len(self.names)
        return out

    def session_of(self, arm: SerialArm) -> dict[str, np.ndarray]:
        """``{block: the session index of each of its parameters}``."""
        per = {OFFSETS: len(self.joint_indices(arm)), SESSION_BASE: 6}
        return {
            block: np.repeat(np.arange(len(self.names)), per[block]) for block in self.settings(arm)
        }

    def readings(self, arm: SerialArm, params: dict, q, cos_q, sin_q, session):
        """``(q, cos q, sin q)`` of every measurement with its session's joint offsets added
        (JAX; ``session`` the data's indices)."""
        joints = self.joint_indices(arm)
        if not joints:
            return q, cos_q, sin_q
        effects = params[OFFSETS].reshape(len(self.names), len(joints))[session]
        e = jnp.zeros(q.shape, effects.dtype).at[..., jnp.asarray(joints)].set(effects)
        return turned_readings(q, cos_q, sin_q, e)

    def move(self, params: dict, session, x, y, z):
        """Probe coordinates in the base frame moved by their session's base effect,
        ``R(w_s) p + u_s`` (JAX)."""
        if not self.base:
            return x, y, z
        effects = params[SESSION_BASE].reshape(len(self.names), 6)
        rot = jax.vmap(rotation_matrix)(effects[:, :3])[session]  # (n, 3, 3)
        shift = effects[:, 3:][session]
        return tuple(
            rot[:, i, 0] * x + rot[:, i, 1] * y + rot[:, i, 2] * z + shift[:, i] for i in range(3)
        )

    def describe(self) -> dict:
        return {
            "names": list(self.names),
            "offsets": "all joints" if self.joints is None else list(self.joints),
            "base": self.base,
        }


def sessions_for(names: Sequence[str], settings: Mapping, where: str) -> Sessions | None:
    """The session model of data with these session names under ``[sessions]`` settings
    (``offsets``: true, false or a list of joint names; ``base``: true or false; both true by
    default), or None where there is one session or no effect."""
    if len(names) < 2:
        return None
    offsets = settings.get("offsets", True)
    base = settings.get("base", True)
    if not (isinstance(offsets, bool) or isinstance(offsets, list)):
        raise DataError(
            f"{where}: [sessions] offsets must be true, false or a list of joint names, got "
            f"{offsets!r}"
        )
    if not isinstance(base, bool):
        raise DataError(f"{where}: [sessions] base must be true or false, got {base!r}")
    joints = None if offsets is True else (() if offsets is False else tuple(offsets))
    if joints == () and not base:
        return None
    return Sessions(tuple(names), joints, base)
