"""Measurements in the form the likelihood consumes: JAX pytrees of arrays, one type per kind.

- :class:`LengthData`: artifact lengths, each the distance between the probe positions at two
  encoder readings, with the true (artifact) length (eqs. (5)-(6)).
- :class:`PointData`: probe positions measured by an external instrument (laser tracker, CMM)
  in its own frame, with the readings they were taken at.

- :func:`pair_rows`: which two probe placements of an artifact configuration make each length.

The trigonometry of the readings is computed here once: it does not depend on the parameters.
A dataset on disk and its split (:mod:`bayesarm.measurements.dataset`, :mod:`bayesarm.datasets`)
produce them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesarm.errors import DataError, as_float64

__all__ = ["LengthData", "PointData", "pair_rows"]


class LengthData(NamedTuple):
    """Length measurements in the form the likelihood consumes (a pytree of arrays).

    Build with :meth:`create` or :meth:`from_pairs`; the trigonometry of the readings is computed
    there once, since it does not depend on the parameters.

    Attributes
    ----------
    angles_a, angles_b : (num_lengths, num_joints) float64
        Encoder readings at the two ends of every length, rad.
    cos_a, sin_a, cos_b, sin_b : (num_lengths, num_joints) float64
        Their cosines and sines.
    length : (num_lengths,) float64
        True (artifact) length L_ab, m.
    config, hole_a, hole_b : (num_lengths,) int
        Labels: configuration number and hole numbers (as in the files), for reports.
    seat_a, seat_b : (num_lengths,) int
        Which seating of the probe (one encoder reading in one hole) each end is: lengths that
        share a seating share its error (:mod:`bayesarm.model.seating`). Distinct for every end
        when not known.
    direction : (num_lengths, 3) float64
        Unit vector from hole b to hole a in the artifact's frame (the direction a seating error
        moves the length along, to first order); any unit vector when not known.
    seatings : Seatings or None
        The per-configuration structure the seating error model uses, attached by it
        (:meth:`bayesarm.model.seating.Seating.prepare`); None otherwise.
    axes : (num_lengths, 2, 3) float64 or None
        Unit vectors of the axes of the holes at the two ends (hole a, hole b) in the artifact's
        frame (``[artifact] hole_axis``); None when not known.
    """

    angles_a: jnp.ndarray
    angles_b: jnp.ndarray
    cos_a: jnp.ndarray
    sin_a: jnp.ndarray
    cos_b: jnp.ndarray
    sin_b: jnp.ndarray
    length: jnp.ndarray
    config: np.ndarray
    hole_a: np.ndarray
    hole_b: np.ndarray
    seat_a: np.ndarray
    seat_b: np.ndarray
    direction: jnp.ndarray
    seatings: object = None
    axes: object = None

    @property
    def num_lengths(self) -> int:
        return int(self.length.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.angles_a.shape[-1])

    @classmethod
    def create(
        cls,
        angles_a,
        angles_b,
        length,
        config=None,
        hole_a=None,
        hole_b=None,
        *,
        seat_a=None,
        seat_b=None,
        direction=None,
        axes=None,
    ):
        """From validated float64 arrays (see :meth:`from_pairs` for user input)."""
        m = len(length)
        labels = [
            np.zeros(m, dtype=int) if v is None else np.asarray(v, dtype=int)
            for v in (config, hole_a, hole_b)
        ]
        seats = [
            np.arange(k, 2 * m, 2) if v is None else np.asarray(v, dtype=int)
            for k, v in ((0, seat_a), (1, seat_b))
        ]
        if direction is None:
            direction = np.tile([1.0, 0.0, 0.0], (m, 1))
        direction = np.asarray(direction, dtype=np.float64).reshape(m, 3)
        angles_a = np.asarray(angles_a, dtype=np.float64)
        angles_b = np.asarray(angles_b, dtype=np.float64)
        assert angles_a.shape == angles_b.shape and angles_a.shape[:1] == (m,), angles_a.shape
        return cls(
            *(
                jnp.asarray(v)
                for v in (
                    angles_a,
                    angles_b,
                    np.cos(angles_a),
                    np.sin(angles_a),
                    np.cos(angles_b),
                    np.sin(angles_b),
                )
            ),
            jnp.asarray(np.asarray(length, dtype=np.float64)),
            *labels,
            *seats,
            jnp.asarray(direction),
            axes=None if axes is None else jnp.asarray(np.asarray(axes, dtype=np.float64)),
        )

    @classmethod
    def from_pairs(cls, angles_a, angles_b, length) -> LengthData:
        """Lengths from explicit encoder pairs: ``angles_a``, ``angles_b`` (m, n) rad, ``length``
        (m,) in m (the true lengths; for a prediction where they are unknown, any placeholder,
        and ignore ``error``/``coverage`` of the prediction)."""
        angles_a = as_float64(angles_a, "angles_a")
        angles_b = as_float64(angles_b, "angles_b")
        length = as_float64(length, "length").reshape(-1)
        if angles_a.ndim != 2 or angles_a.shape != angles_b.shape:
            raise DataError(
                f"angles_a and angles_b must both have shape (num_lengths, num_joints); "
                f"got {angles_a.shape} and {angles_b.shape}"
            )
        m = angles_a.shape[0]
        if length.shape != (m,):
            raise DataError(f"length must have {m} entries (one per pair), got {length.shape}")
        return cls.create(angles_a, angles_b, length, config=np.arange(1, m + 1))


class PointData(NamedTuple):
    """Measured probe positions (a pytree of arrays).

    Attributes
    ----------
    angles, cos, sin : (n, num_joints) float64
        Encoder readings (rad), their cosines and sines.
    xyz : (n, 3) float64
        Measured positions in the instrument's frame, m.
    point : (n,) int
        Labels, for reports.
    session : (n,) int
        The measurement session of each point: its position in the dataset's session names
        (:attr:`bayesarm.measurements.dataset.Dataset.sessions`); 0 for all when the data name
        none. A session model (:mod:`bayesarm.model.sessions`) gives each its own effects.
    marker : (n,) int
        The marker each position is of: its position in the dataset's marker names
        (:attr:`bayesarm.measurements.dataset.Dataset.markers`); 0 for all when the data name
        none (the arm's tool point). A marker model (:mod:`bayesarm.model.markers`) gives every
        other marker its own point in the tip link.
    """

    angles: jnp.ndarray
    cos: jnp.ndarray
    sin: jnp.ndarray
    xyz: jnp.ndarray
    point: np.ndarray
    session: np.ndarray
    marker: np.ndarray

    @property
    def num_points(self) -> int:
        return int(self.xyz.shape[0])

    @classmethod
    def from_arrays(cls, angles, xyz, point=None, session=None, marker=None) -> PointData:
        """From readings ``angles`` (n, num_joints) rad and positions ``xyz`` (n, 3) m; ``point``
        labels (1..n by default), ``session`` and ``marker`` indices (0 by default)."""
        angles = as_float64(angles, "point readings")
        xyz = as_float64(xyz, "measured points")
        if angles.ndim != 2 or xyz.shape != (angles.shape[0], 3):
            raise DataError(
                f"points: readings must be (n, num_joints) and positions (n, 3); got "
                f"{angles.shape} and {xyz.shape}"
            )
        if angles.shape[0] == 0:
            raise DataError("points: no measured points")
        n = angles.shape[0]
        point = np.arange(1, n + 1) if point is None else np.asarray(point, int)
        session = np.zeros(n, int) if session is None else np.asarray(session, int)
        marker = np.zeros(n, int) if marker is None else np.asarray(marker, int)
        if point.shape != (n,) or session.shape != (n,) or marker.shape != (n,):
            raise DataError(
                f"points: {n} readings, but {point.shape} point labels, {session.shape} "
                f"session indices and {marker.shape} marker indices"
            )
        return cls(
            jnp.asarray(angles),
            jnp.asarray(np.cos(angles)),
            jnp.asarray(np.sin(angles)),
            jnp.asarray(xyz),
            point,
            session,
            marker,
        )


def pair_rows(pose_config: np.ndarray, pose_hole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row indices ``(a, b)`` of every pair of poses in the same configuration, configurations in
    ascending order, within one by ascending hole (``a`` the lower hole): linear in the rows for a
    bounded number of holes per configuration, vectorised by configuration size."""
    order = np.lexsort((pose_hole, pose_config))
    config = pose_config[order]
    starts = np.flatnonzero(np.r_[True, config[1:] != config[:-1]])
    sizes = np.diff(np.r_[starts, config.size])
    firsts, seconds, group = [], [], []
    for size in np.unique(sizes):
        if size < 2:
            continue
        ia, ib = np.triu_indices(size, k=1)
        begin = starts[sizes == size]
        firsts.append((begin[:, None] + ia[None, :]).ravel())
        seconds.append((begin[:, None] + ib[None, :]).ravel())
        group.append(np.repeat(begin, ia.size))
    if not firsts:
        return np.zeros(0, int), np.zeros(0, int)
    first, second, group = (np.concatenate(v) for v in (firsts, seconds, group))
    keep = np.lexsort((second, first, group))  # configuration, then pairs in combination order
    return order[first[keep]], order[second[keep]]
