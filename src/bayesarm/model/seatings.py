"""The seating structure of a set of artifact lengths: which lengths share a seating of the
probe, grouped by configuration, with the geometry the seating error models need (NumPy, once
per dataset and split; :mod:`bayesarm.model.seating` defines the models on it).

A seating's error ``e`` has covariance ``sum_r theta_r S_r`` over its error *shapes*: one,
``S = I`` (isotropic), or two, ``S_1 = I - n n^T`` (the plane normal to the hole's axis ``n``)
and ``S_2 = n n^T`` (along it), orthogonal projectors either way. With ``delta_i = e_a - e_b``
the errors' difference under length ``i`` (``u_i`` its direction, ``P_i = I - u_i u_i^T``),
``Cov(delta_i, delta_j) = sum_r theta_r A_r[i, j]``, where ``A_r[i, j]`` sums ``+-S_r`` of the
seatings the two lengths share (``+`` where both start or both end there). A length's residual
is ``-u_i . delta_i - |P_i delta_i|^2 / 2 L_i`` to second order, so::

    E Y_i            = -sum_r theta_r M_r[i],          M_r[i] = tr(P_i A_r[i, i]) / 2 L_i
    Cov Y (seatings) = sum_r theta_r G_r + sum_rs theta_r theta_s H_rs
    G_r[i, j]        = u_i^T A_r[i, j] u_j,   H_rs[i, j] = tr(P_i A_r P_j A_s)[i, j] / 2 L_i L_j

(the covariance of two Gaussian quadratic forms, ``2 tr(P_i C P_j C^T) / 4 L_i L_j``; the
linear and quadratic parts are uncorrelated). Isotropic, ``A = s_ij I`` and these are the
module docstring's ``G``, ``H`` and ``2 / L`` of :mod:`bayesarm.model.seating`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesarm.errors import DataError
from bayesarm.measurements.data import LengthData

__all__ = ["NO_AXES", "Seatings", "grouped", "scattered", "seatings_of"]

#: What an axial seating model says to data without the holes' axes.
NO_AXES = (
    "the seating-anisotropic error model needs the holes' axes: give [artifact] hole_axis = "
    "[x, y, z] (every hole's axis in the artifact's frame, e.g. a plate's normal)"
)


class Seatings(NamedTuple):
    """The seating structure of a set of lengths, grouped by configuration (``g``), each group's
    lengths padded to ``K`` (a pytree of arrays); ``R`` error shapes (1 isotropic, 2 with an
    axial part: the module docstring).

    Attributes
    ----------
    index : (g, K) int
        Positions of a group's lengths in the data (valid ones first; padding repeats 0).
    mask : (g, K) bool
        Which entries are lengths.
    gram : (R, g, K, K) float64
        ``G_r`` (zero over the padding).
    quad : (R, R, g, K, K) float64
        ``H_rs`` (m^-2; zero over the padding).
    mean : (R, g, K) float64
        ``M_r`` (m^-1; zero over the padding): ``E Y = -sum_r theta_r M_r``.
    outer : (g, K, K) float64
        ``L_i L_j`` (m^2; zero over the padding): the covariance of a scale error shared by a
        configuration's lengths, per unit variance.
    config : (g,) int
        Configuration number of every group.
    group : (num_lengths,) int
        Every length's group.
    seat_a, seat_b : (num_lengths,) int
        Every length's seatings numbered 0 .. s-1.
    seats : (s,) int
        The seatings' own numbers (``LengthData.seat_a``/``seat_b``); its size is static.
    shapes : (R, s, 3, 3) float64
        Every seating's error shapes ``S_r`` in the artifact's frame.
    length : (num_lengths,) float64
        The certified (artifact) lengths, m: what the moments are of, kept when simulated or
        other observed values replace ``LengthData.length``.
    """

    index: np.ndarray
    mask: np.ndarray
    gram: jnp.ndarray
    quad: jnp.ndarray
    mean: jnp.ndarray
    outer: jnp.ndarray
    config: np.ndarray
    group: np.ndarray
    seat_a: np.ndarray
    seat_b: np.ndarray
    seats: np.ndarray
    shapes: jnp.ndarray
    length: jnp.ndarray

    @property
    def num_shapes(self) -> int:
        return int(self.gram.shape[0])


def seatings_of(data: LengthData, axial: bool = False) -> Seatings:
    """The :class:`Seatings` of ``data`` (NumPy, once per dataset and split), from its labels,
    seatings, hole directions and certified lengths; ``axial``: two error shapes per seating,
    across and along its hole's axis (``data.axes``, required then)."""
    config = np.asarray(data.config)
    seat_a, seat_b = np.asarray(data.seat_a), np.asarray(data.seat_b)
    u, length = np.asarray(data.direction), np.asarray(data.length)
    m = config.size
    groups, inverse, counts = np.unique(config, return_inverse=True, return_counts=True)
    num, size = groups.size, int(counts.max())
    index = np.zeros((num, size), dtype=int)
    mask = np.zeros((num, size), dtype=bool)
    order = np.argsort(inverse, kind="stable")
    slot = np.arange(m) - np.repeat(np.cumsum(counts) - counts, counts)
    index[inverse[order], slot] = order
    mask[inverse[order], slot] = True
    seats, compact = np.unique(np.r_[seat_a, seat_b], return_inverse=True)
    shapes = _shapes(data, seats.size, compact, axial)
    a, b = compact[:m][index], compact[m:][index]
    both = mask[:, :, None] & mask[:, None, :]
    # A_r[i, j]: +-S_r of every seating lengths i and j share (R, g, K, K, 3, 3)
    pairs = np.zeros((shapes.shape[0], num, size, size, 3, 3))
    for mine, theirs, sign in ((a, a, 1.0), (a, b, -1.0), (b, a, -1.0), (b, b, 1.0)):
        same = (mine[:, :, None] == theirs[:, None, :]) & both
        pairs += sign * same[None, ..., None, None] * shapes[:, mine][:, :, :, None]
    ug = np.where(mask[..., None], u[index], 0.0)
    proj = np.eye(3) - ug[..., :, None] * ug[..., None, :]
    inv = np.where(mask, 1.0 / length[index], 0.0)
    gram = np.einsum("gik,rgijkl,gjl->rgij", ug, pairs, ug)
    quad = np.einsum("gikl,rgijlm,gjmn,sgijnk->rsgij", proj, pairs, proj, pairs, optimize=True)
    quad *= 0.5 * inv[:, :, None] * inv[:, None, :]
    diagonal = pairs[:, :, np.arange(size), np.arange(size)]
    mean = 0.5 * np.einsum("gikl,rgilk->rgi", proj, diagonal) * inv
    grouped_length = np.where(mask, length[index], 0.0)
    outer = grouped_length[:, :, None] * grouped_length[:, None, :]
    return Seatings(
        index,
        mask,
        jnp.asarray(gram),
        jnp.asarray(quad),
        jnp.asarray(mean),
        jnp.asarray(outer),
        groups,
        inverse,
        compact[:m],
        compact[m:],
        seats,
        jnp.asarray(shapes),
        jnp.asarray(length),
    )


def _shapes(data: LengthData, num_seats: int, compact: np.ndarray, axial: bool) -> np.ndarray:
    """Every seating's error shapes (R, s, 3, 3): ``I``, or ``I - n n^T`` and ``n n^T`` with
    ``n`` its hole's axis."""
    if not axial:
        return np.broadcast_to(np.eye(3), (1, num_seats, 3, 3)).copy()
    if data.axes is None:
        raise DataError(NO_AXES)
    m = data.num_lengths
    axis = np.zeros((num_seats, 3))
    axis[compact[:m]] = np.asarray(data.axes)[:, 0]
    axis[compact[m:]] = np.asarray(data.axes)[:, 1]
    along = axis[:, :, None] * axis[:, None, :]
    return np.stack([np.eye(3) - along, along])


def grouped(residual, s: Seatings):
    """The residuals of every group, (g, K), zero over the padding."""
    return jnp.where(s.mask, residual[s.index], 0.0)


def scattered(values, s: Seatings, num_lengths: int):
    """Per-group values (g, K) back in the lengths' order (num_lengths,): :func:`grouped`'s
    inverse, the padding dropped."""
    return jnp.zeros(num_lengths).at[s.index].add(jnp.where(s.mask, values, 0.0))
