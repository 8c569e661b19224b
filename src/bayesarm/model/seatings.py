"""The seating structure of a set of artifact lengths: which lengths share a seating of the
probe, grouped by configuration, with the geometry the seating error models need (NumPy, once
per dataset and split; :mod:`bayesarm.model.seating` defines the models on it).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesarm.measurements.data import LengthData

__all__ = ["Seatings", "grouped", "seatings_of"]


class Seatings(NamedTuple):
    """The seating structure of a set of lengths, grouped by configuration (``g``), each group's
    lengths padded to ``K`` (a pytree of arrays).

    Attributes
    ----------
    index : (g, K) int
        Positions of a group's lengths in the data (valid ones first; padding repeats 0).
    mask : (g, K) bool
        Which entries are lengths.
    gram : (g, K, K) float64
        ``G_c`` (zero over the padding).
    quad : (g, K, K) float64
        ``H_c`` (m^-2; zero over the padding).
    inv_length : (g, K) float64
        ``1 / L`` of every length (m^-1; zero over the padding).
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
    length : (num_lengths,) float64
        The certified (artifact) lengths, m: what the moments are of, kept when simulated or
        other observed values replace ``LengthData.length``.
    """

    index: np.ndarray
    mask: np.ndarray
    gram: jnp.ndarray
    quad: jnp.ndarray
    inv_length: jnp.ndarray
    outer: jnp.ndarray
    config: np.ndarray
    group: np.ndarray
    seat_a: np.ndarray
    seat_b: np.ndarray
    seats: np.ndarray
    length: jnp.ndarray


def seatings_of(data: LengthData) -> Seatings:
    """The :class:`Seatings` of ``data`` (NumPy, once per dataset and split), from its labels,
    seatings, hole directions and certified lengths."""
    config = np.asarray(data.config)
    seat_a, seat_b = np.asarray(data.seat_a), np.asarray(data.seat_b)
    u, length = np.asarray(data.direction), np.asarray(data.length)
    groups, inverse, counts = np.unique(config, return_inverse=True, return_counts=True)
    num, size = groups.size, int(counts.max())
    index = np.zeros((num, size), dtype=int)
    mask = np.zeros((num, size), dtype=bool)
    order = np.argsort(inverse, kind="stable")
    slot = np.arange(config.size) - np.repeat(np.cumsum(counts) - counts, counts)
    index[inverse[order], slot] = order
    mask[inverse[order], slot] = True
    a, b = seat_a[index], seat_b[index]
    shared = (
        (a[:, :, None] == a[:, None, :]).astype(float)
        - (a[:, :, None] == b[:, None, :])
        - (b[:, :, None] == a[:, None, :])
        + (b[:, :, None] == b[:, None, :])
    )
    both = mask[:, :, None] & mask[:, None, :]
    cos = np.einsum("gik,gjk->gij", u[index], u[index])
    inv = np.where(mask, 1.0 / length[index], 0.0)
    gram = np.where(both, shared * cos, 0.0)
    quad = np.where(both, shared**2 * (1 + cos**2) * 0.5 * inv[:, :, None] * inv[:, None, :], 0.0)
    grouped_length = np.where(mask, length[index], 0.0)
    outer = grouped_length[:, :, None] * grouped_length[:, None, :]
    seats, compact = np.unique(np.r_[seat_a, seat_b], return_inverse=True)
    m = config.size
    return Seatings(
        index,
        mask,
        jnp.asarray(gram),
        jnp.asarray(quad),
        jnp.asarray(inv),
        jnp.asarray(outer),
        groups,
        inverse,
        compact[:m],
        compact[m:],
        seats,
        jnp.asarray(length),
    )


def grouped(residual, s: Seatings):
    """The residuals of every group, (g, K), zero over the padding."""
    return jnp.where(s.mask, residual[s.index], 0.0)
