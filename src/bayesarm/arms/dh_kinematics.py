"""The forward kinematics of a joint table (the conventions of :mod:`bayesarm.arms.dh`): every
link's transform (:func:`link_transforms`), the probe frame's pose (:func:`forward_kinematics`),
and the probe centre point-wise (:func:`probe_xyz`, what the likelihood differentiates;
:func:`probe_positions` its checked public form), tested against each other and against
pytransform3d.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from bayesarm.errors import DataError, as_float64

__all__ = [
    "CONVENTIONS",
    "FIELDS",
    "UNROLL_FROM",
    "forward_kinematics",
    "link_transforms",
    "probe_positions",
    "probe_xyz",
    "unrolled_loop",
]

#: Columns of a joint table, in this order.
FIELDS = ("alpha", "a", "d", "gamma", "beta")
#: Link conventions; only the generalized one uses beta.
CONVENTIONS = ("generalized-dh", "standard-dh", "modified-dh")
#: Probe positions from which a rolled joint loop (``unroll=False``) is unrolled anyway: a
#: forward-mode Jacobian through a rolled loop moves every tangent through memory once per joint.
UNROLL_FROM = 2048


def unrolled_loop(unroll, batch) -> bool:
    """Whether a joint loop asked for ``unroll`` (an arm's field: True unrolled; False rolled, up
    to :data:`UNROLL_FROM` probe positions; None rolled at every size, the form for reverse-mode
    derivatives, which move no tangents through the loop) over ``batch`` positions is unrolled."""
    return unroll is not None and (bool(unroll) or math.prod(batch) >= UNROLL_FROM)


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
    on, ``unroll=False`` is unrolled anyway; ``unroll=None`` never is (:func:`unrolled_loop`).
    """
    batch = cos_eta.shape[:-1]
    unroll = unrolled_loop(unroll, batch)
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
