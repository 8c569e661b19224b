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
optional tool offset expressed in the last frame. Lengths are metres, angles radians.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from bayesarm.arms.serial import JOINT_TYPES, SerialArm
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

#: Columns of a joint table, in this order.
FIELDS = ("alpha", "a", "d", "gamma", "beta")
#: Link conventions; only the generalized one uses beta.
CONVENTIONS = ("generalized-dh", "standard-dh", "modified-dh")
#: Probe positions from which :func:`probe_xyz` unrolls its joint loop whatever it is asked.
UNROLL_FROM = 2048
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
    unroll : bool
        Compile the joint loop unrolled (see :func:`probe_xyz`), the default: the same numbers
        as the rolled loop (:meth:`rolled`), faster gradients, slower to compile.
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
    unroll: bool = True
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
            bool(self.unroll),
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
        return self.with_nominal(np.asarray(self.table(np.asarray(deviation))))

    def with_nominal(self, nominal) -> Arm:
        """The same arm with another nominal table (e.g. a calibrated one)."""
        return dataclasses.replace(self, nominal=np.asarray(nominal))


def _link_rotation_translation(table, angles, convention="generalized-dh", prismatic=None):
    """Rotation (..., n, 3, 3) and translation (..., n, 3) of every link for joint readings.

    ``angles`` has shape (..., n) (rad; m for the joints ``prismatic`` marks); ``table`` has
    shape (n, 5).
    """
    alpha, a, d, gamma, beta = (table[:, k] for k in range(5))
    if prismatic is None:
        theta = angles + gamma
    else:
        slide = np.asarray(prismatic, dtype=bool)
        theta = jnp.where(slide, 0.0, angles) + gamma
        d = jnp.where(slide, angles, 0.0) + d
    ct, st = jnp.cos(theta), jnp.sin(theta)
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    cb, sb = jnp.cos(beta), jnp.sin(beta)
    ca, sa, cb, sb = (jnp.broadcast_to(v, theta.shape) for v in (ca, sa, cb, sb))
    if convention == "modified-dh":
        # R = Rx(alpha) Rz(theta); t = Rx(alpha) (a, 0, d).
        rot = jnp.stack(
            [
                jnp.stack([ct, -st, jnp.zeros_like(ct)], axis=-1),
                jnp.stack([ca * st, ca * ct, -sa], axis=-1),
                jnp.stack([sa * st, sa * ct, ca], axis=-1),
            ],
            axis=-2,
        )
        a_b, d_b = jnp.broadcast_to(a, theta.shape), jnp.broadcast_to(d, theta.shape)
        return rot, jnp.stack([a_b, -sa * d_b, ca * d_b], axis=-1)
    # R = Rz(theta) Rx(alpha) Ry(beta), written out: one fused expression per entry.
    rot = jnp.stack(
        [
            jnp.stack([ct * cb - st * sa * sb, -st * ca, ct * sb + st * sa * cb], axis=-1),
            jnp.stack([st * cb + ct * sa * sb, ct * ca, st * sb - ct * sa * cb], axis=-1),
            jnp.stack([-ca * sb, sa, ca * cb], axis=-1),
        ],
        axis=-2,
    )
    trans = jnp.stack([a * ct, a * st, jnp.broadcast_to(d, theta.shape)], axis=-1)
    return rot, trans


def _checked(table, angles, what: str, convention, tool=None, prismatic=None):
    """A public FK function's concrete arguments as float64, (n, 5) and (..., n); traced pass.
    ``convention`` one of :data:`CONVENTIONS` and ``tool`` None or 3 numbers (one triple per
    reading where the readings have several: (..., 3))."""
    if convention not in CONVENTIONS:
        raise DataError(
            f"{what}: convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}"
        )
    if tool is not None and not isinstance(tool, jax.core.Tracer):
        if as_float64(tool, f"{what}: tool").shape[-1:] != (3,):
            raise DataError(f"{what}: tool must be 3 numbers (x, y, z in the last frame, m)")
    if isinstance(table, jax.core.Tracer) or isinstance(angles, jax.core.Tracer):
        return table, angles
    table, angles = as_float64(table, f"{what}: table"), as_float64(angles, f"{what}: angles")
    if table.ndim != 2 or table.shape[1] != len(FIELDS) or angles.shape[-1:] != table.shape[:1]:
        raise DataError(
            f"{what}: expected a joint table (n, {len(FIELDS)}) ({', '.join(FIELDS)}) and "
            f"readings (..., n); got {table.shape} and {angles.shape}"
        )
    if prismatic is not None:
        flags = np.asarray(prismatic)
        if flags.dtype != bool or flags.shape != table.shape[:1]:
            raise DataError(
                f"{what}: prismatic must be one true/false per joint ({table.shape[0]}), got "
                f"{prismatic!r:.80}"
            )
    return table, angles


def link_transforms(table, angles, convention="generalized-dh", prismatic=None):
    """Homogeneous transforms of every link, shape (..., n, 4, 4), for readings (..., n) in rad
    (m for the joints ``prismatic`` marks)."""
    table, angles = _checked(table, angles, "link_transforms", convention, None, prismatic)
    rot, trans = _link_rotation_translation(table, angles, convention, prismatic)
    top = jnp.concatenate([rot, trans[..., None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0]), (*top.shape[:-2], 1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def forward_kinematics(table, angles, tool=None, convention="generalized-dh", prismatic=None):
    """Pose of the probe frame, shape (..., 4, 4): ``T_1 ... T_n`` with the tool offset applied.

    Parameters
    ----------
    table : array, shape (n, 5)
        Joint table (alpha, a, d, gamma, beta), rad and m.
    angles : array, shape (..., n)
        Encoder readings eta, rad.
    tool : array, shape (3,) or broadcastable to (..., 3), optional
        Probe centre in the last frame, m (one per reading where the readings have several).
    convention : str
        One of :data:`CONVENTIONS`.
    prismatic : (n,) bool, optional
        Joints whose reading is a displacement along z (m) rather than an angle.
    """
    _checked(table, angles, "forward_kinematics", convention, tool, prismatic)
    links = link_transforms(table, angles, convention, prismatic)
    pose = links[..., 0, :, :]
    for i in range(1, links.shape[-3]):
        pose = pose @ links[..., i, :, :]
    if tool is not None:
        pose = pose.at[..., :3, 3].add(jnp.einsum("...ij,...j->...i", pose[..., :3, :3], tool))
    return pose


def probe_xyz(
    table,
    cos_eta,
    sin_eta,
    tool=None,
    convention="generalized-dh",
    unroll=False,
    *,
    q=None,
    prismatic=None,
):
    """x, y, z of the probe centre from the cosines and sines of the readings, each of shape
    ``cos_eta.shape[:-1]``. With ``prismatic`` (a static (n,) bool mask), those joints read
    ``q`` (m) and add it to d; their cosines and sines are not used.

    Evaluated from the tip inwards, ``p <- T_i p``, applying each link's elementary motions to
    the point directly (Ry, Rx, Tx, Tz, Rz), with ``cos(eta + gamma)`` expanded by the addition
    formula: the readings' trigonometry is data, computed once, and what depends on the
    parameters is a few scalar sines and elementwise products. This is the hot path of every
    likelihood and gradient evaluation (NUTS calls it ~10^5 times).

    The joints are a ``lax.scan``, compiled unrolled with ``unroll=True`` (an Arm's default:
    faster gradients) or as one link with ``unroll=False`` (:meth:`Arm.rolled`: faster to
    compile); docs/speed.md has the measured costs. From :data:`UNROLL_FROM` probe positions
    on, the loop is unrolled anyway: the scan's gradient moves every tangent through memory
    once per joint, which costs more than compiling unrolled there.
    """
    batch = cos_eta.shape[:-1]
    unroll = bool(unroll) or math.prod(batch) >= UNROLL_FROM
    if tool is None:
        start = (jnp.zeros(batch),) * 3
    else:
        start = tuple(jnp.broadcast_to(jnp.asarray(tool)[..., k], batch) for k in range(3))
    modified = convention == "modified-dh"
    if prismatic is not None:
        slide = np.asarray(prismatic, dtype=bool)
        cos_eta = jnp.where(slide, 1.0, cos_eta)
        sin_eta = jnp.where(slide, 0.0, sin_eta)

    def link(point, row):
        x, y, z = point
        (alpha, a, d, gamma, beta), ce, se, *shift = row
        if shift:
            d = d + shift[0]
        cg, sg = jnp.cos(gamma), jnp.sin(gamma)
        ct = ce * cg - se * sg
        st = se * cg + ce * sg
        ca, sa = jnp.cos(alpha), jnp.sin(alpha)
        if modified:  # p <- Rx(alpha) Tx(a) Rz(theta) Tz(d) p
            z = z + d
            x, y = ct * x - st * y, st * x + ct * y
            x = x + a
            y, z = ca * y - sa * z, sa * y + ca * z
            return (x, y, z), None
        cb, sb = jnp.cos(beta), jnp.sin(beta)
        x, z = cb * x + sb * z, cb * z - sb * x
        y, z = ca * y - sa * z, sa * y + ca * z
        x, z = x + a, z + d
        x, y = ct * x - st * y, st * x + ct * y
        return (x, y, z), None

    rows = tuple(table[::-1, k] for k in range(5))
    readings = [jnp.moveaxis(cos_eta, -1, 0)[::-1], jnp.moveaxis(sin_eta, -1, 0)[::-1]]
    if prismatic is not None:
        readings.append(jnp.moveaxis(jnp.where(slide, q, 0.0), -1, 0)[::-1])
    (x, y, z), _ = lax.scan(link, start, (rows, *readings), unroll=unroll)
    return x, y, z


def probe_positions(table, angles, tool=None, convention="generalized-dh", prismatic=None):
    """Probe-centre positions, shape (..., 3) in m, for readings (..., n) in rad (m where
    ``prismatic``).

    The same kinematics as :func:`forward_kinematics` (tested against it), evaluated point-wise
    by :func:`probe_xyz`.
    """
    table, angles = _checked(table, angles, "probe_positions", convention, tool, prismatic)
    angles = jnp.asarray(angles)
    trig = jnp.cos(angles), jnp.sin(angles)
    xyz = probe_xyz(table, *trig, tool, convention, q=angles, prismatic=prismatic)
    return jnp.stack(xyz, axis=-1)
