"""Serial arms described by a joint table, in the generalized Denavit-Hartenberg (Hayati)
convention (default), standard DH, or modified (Craig) DH; revolute and prismatic joints.

Per link ``i`` (paper sec. 5.2; factor order as in ``shared/REPRODUCTION.md``, which is the one
that reproduces the published numbers, not the one eq. (28) prints)::

    T_i = Rz(theta_i) . Tz(d_i) . Tx(a_i) . Rx(alpha_i) . Ry(beta_i),   theta_i = eta_i + gamma_i

``eta`` is the encoder reading (rad), ``gamma`` the encoder offset (level-1 model, eq. (1)).
A prismatic joint reads a displacement ``s`` (m) instead: its ``d`` is ``d_i + s_i`` and its
``theta`` is the constant ``gamma_i`` (``d_i`` is then the joint's zero offset).
``"standard-dh"`` is the same with every beta zero; ``"modified-dh"`` (Craig) is
``T_i = Rx(alpha_i) . Tx(a_i) . Rz(theta_i) . Tz(d_i)`` where row i's alpha and a are Craig's
alpha_{i-1} and a_{i-1} (the twist and length of the link before joint i); beta must be zero.
The chain is ``T = T_1 ... T_n`` and the probe centre is the origin of the last frame, plus an
optional tool offset expressed in the last frame. Lengths are metres, angles radians. The
forward kinematics of a table are functions of their own (:mod:`bayesarm.arms.dh_kinematics`,
re-exported here); this module is the arm: its parameters, their names and units.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from bayesarm.arms.dh_kinematics import (
    CONVENTIONS,
    FIELDS,
    forward_kinematics,
    link_transforms,
    probe_positions,
    probe_xyz,
)
from bayesarm.arms.serial import JOINT_TYPES, SerialArm, check_deviation
from bayesarm.errors import DataError, as_float64

__all__ = [
    "CONVENTIONS",
    "FIELDS",
    "Arm",
    "forward_kinematics",
    "is_length_parameter",
    "link_transforms",
    "parse_parameter_name",
    "probe_positions",
]

_LENGTH_FIELDS = frozenset({"a", "d"})


def is_length_parameter(name: str) -> bool:
    """True for a length deviation (``a``/``d`` + joint number), False for an angle or lambda."""
    field = name.rstrip("0123456789")
    return field in _LENGTH_FIELDS and field != name


def parse_parameter_name(name: str, num_joints: int) -> tuple[int, int]:
    """Map a name such as ``"gamma3"`` to (joint index, column index) of the joint table."""
    for col, field in sorted(enumerate(FIELDS), key=lambda x: -len(x[1])):
        if name.startswith(field) and name[len(field) :].isdigit():
            joint = int(name[len(field) :])
            if not 1 <= joint <= num_joints:
                raise DataError(
                    f"parameter {name!r}: joint {joint} does not exist (arm has {num_joints})"
                )
            return joint - 1, col
    raise DataError(
        f"unknown parameter name {name!r}: expected one of {', '.join(FIELDS)} "
        f"followed by a joint number 1..{num_joints}"
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Arm(SerialArm):
    """A serial arm: nominal joint table, which deviations are free, and a tool offset.

    Parameters
    ----------
    nominal : array, shape (num_joints, 5)
        Columns ``alpha, a, d, gamma, beta`` (rad, m, m, rad, rad).
    free : sequence of str
        Names of the free kinematic deviations, e.g. ``("a2", "gamma3")``, in the order of the
        parameter vector.
    tool : array, shape (3,)
        Probe centre in the last link frame (m). The paper's arm has none.
    name : str
        For reports.
    convention : str
        One of :data:`CONVENTIONS`.
    unroll : bool or None
        Compile the joint loop unrolled (see :func:`probe_xyz`), the default: the same numbers
        as the rolled loop (:meth:`rolled`; None: rolled at every size), faster forward-mode
        gradients, slower to compile.
        :mod:`bayesarm.compilation` decides which form each engine's program gets; a user's
        own sampler gets the unrolled default.
    joint_types : sequence of str
        ``"revolute"`` or ``"prismatic"`` per joint; empty (the default) for all revolute.
    """

    nominal: np.ndarray
    free: tuple[str, ...]
    tool: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    name: str = "arm"
    convention: str = "generalized-dh"
    unroll: bool | None = True
    joint_types: tuple[str, ...] = ()

    def __post_init__(self):
        nominal = as_float64(self.nominal, f"{self.name}: joint table")
        if nominal.ndim != 2 or nominal.shape[1] != len(FIELDS) or nominal.shape[0] < 1:
            raise DataError(
                f"{self.name}: joint table must have shape (num_joints, 5) with columns "
                f"{', '.join(FIELDS)}; got {nominal.shape}"
            )
        tool = as_float64(self.tool, f"{self.name}: tool offset")
        if tool.shape != (3,):
            raise DataError(f"{self.name}: tool offset must have 3 entries, got {tool.shape}")
        types = tuple(self.joint_types) or ("revolute",) * nominal.shape[0]
        if len(types) != nominal.shape[0] or not set(types) <= set(JOINT_TYPES):
            raise DataError(
                f"{self.name}: joint types must be one of {', '.join(JOINT_TYPES)} per joint "
                f"({nominal.shape[0]}), got {list(types)}"
            )
        object.__setattr__(self, "joint_types", types)
        free = self._check_free()
        index = np.array([parse_parameter_name(n, nominal.shape[0]) for n in free])
        if self.convention not in CONVENTIONS:
            expected = ", ".join(CONVENTIONS)
            raise DataError(f"{self.name}: convention {self.convention!r}; expected {expected}")
        if self.convention != "generalized-dh":
            if np.any(nominal[:, 4] != 0.0) or any(n.startswith("beta") for n in free):
                raise DataError(
                    f"{self.name}: beta is a generalized-DH parameter; with {self.convention} "
                    "every beta must be 0 and none free"
                )
        nominal.setflags(write=False)
        tool.setflags(write=False)
        index.setflags(write=False)
        object.__setattr__(self, "nominal", nominal)
        object.__setattr__(self, "tool", tool)
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "_index", index)

    def _key(self):
        return (
            self.nominal.tobytes(),
            self.nominal.shape,
            self.free,
            self.tool.tobytes(),
            self.convention,
            self.loop_form,
            self.joint_types,
        )

    @property
    def joint_names(self) -> tuple[str, ...]:
        """``q1 .. qn``: the readings' columns."""
        return tuple(f"q{i + 1}" for i in range(self.num_joints))

    def parameter_names(self) -> tuple[str, ...]:
        """alpha1, a1, d1, gamma1, beta1, alpha2, ... (no beta outside generalized DH)."""
        fields = FIELDS if self.convention == "generalized-dh" else FIELDS[:4]
        return tuple(f"{field}{j + 1}" for j in range(self.num_joints) for field in fields)

    def parameter_unit(self, name: str) -> str:
        return "m" if is_length_parameter(name) else "rad"

    def description_notes(self) -> list[str]:
        """A nominal angle (alpha, gamma, beta) beyond a full turn: degrees declared as rad?"""
        notes = []
        for col in (0, 3, 4):
            for j in np.flatnonzero(np.abs(self.nominal[:, col]) > 2 * math.pi + 1e-9):
                notes.append(
                    f"[arm] joint {j + 1}: {FIELDS[col]} = {self.nominal[j, col]:.6g} rad is "
                    "beyond a full turn (degrees given as rad? see angle_unit)"
                )
        return notes

    def preference(self) -> tuple[str, ...]:
        """Encoder offsets (gamma) first, then the lengths a and d, then the twists alpha
        and beta, each joint by joint."""
        names = self.parameter_names()
        order = ("gamma", "a", "d", "alpha", "beta")
        return tuple(sorted(names, key=lambda n: order.index(n.rstrip("0123456789"))))

    @property
    def free_index(self) -> np.ndarray:
        """(num_free, 2) array of (joint, column) of each free deviation."""
        return self._index

    def probe(self, deviation, q, cos_q, sin_q, marker=None):
        return probe_xyz(
            self.table(deviation),
            cos_q,
            sin_q,
            self.tool if marker is None else self.tool + marker,
            self.convention,
            self.unroll,
            q=q,
            prismatic=self.prismatic if "prismatic" in self.joint_types else None,
        )

    def positions(self, deviation, q, marker=None):
        """Probe positions (..., 3), m, by the 4x4-transform FK (:func:`forward_kinematics`),
        an implementation independent of :meth:`probe` (simulations use it); ``marker`` as
        :meth:`probe`'s."""
        deviation, q, marker = self.positions_arguments(deviation, q, marker)
        tool = self.tool if marker is None else self.tool + marker
        return forward_kinematics(self.table(deviation), q, tool, self.convention, self.prismatic)[
            ..., :3, 3
        ]

    def table(self, deviation):
        """Joint table ``nominal + deviation`` scattered into the free cells (eq. (4)).

        ``deviation`` has shape (num_free,) and may be a JAX tracer.
        """
        rows, cols = self._index[:, 0], self._index[:, 1]
        return jnp.asarray(self.nominal).at[rows, cols].add(deviation)

    def calibrated(self, deviation) -> Arm:
        deviation = check_deviation(self, deviation, f"{self.name}: calibrated")
        return self.with_nominal(np.asarray(self.table(deviation)))

    def with_nominal(self, nominal) -> Arm:
        """The same arm with another nominal table (e.g. a calibrated one)."""
        return dataclasses.replace(self, nominal=np.asarray(nominal))
