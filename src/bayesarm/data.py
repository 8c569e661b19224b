"""Measurements in memory: artifact lengths, probe points, and the calibration/verification split.

A measurement is one placement of the probe in one hole of the artifact, for one artifact
configuration (a placement of the plate in the workspace). Within a configuration, every pair of
measured holes gives one length whose true value is the distance between the holes (eq. (5)-(6)).
A pair that involves a verification hole is verification data, all others calibration data
(paper sec. 5.5: hole 6 is the verification hole).

Points are probe positions measured by an external instrument (laser tracker, CMM) in its own
frame, each with the readings it was taken at (:mod:`bayesarm.points`); a point listed for
verification is held out of the fit.

Files on disk are read by :mod:`bayesarm.datasets`; this module holds the in-memory form.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from bayesarm.errors import DataError, as_float64
from bayesarm.kinematics import Arm

__all__ = ["SPLITS", "Dataset", "LengthData", "PointData"]

SPLITS = ("calibration", "verification")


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

    @property
    def num_lengths(self) -> int:
        return int(self.length.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.angles_a.shape[-1])

    @classmethod
    def create(cls, angles_a, angles_b, length, config=None, hole_a=None, hole_b=None):
        """From validated float64 arrays (see :meth:`from_pairs` for user input)."""
        m = len(length)
        labels = [
            np.zeros(m, dtype=int) if v is None else np.asarray(v, dtype=int)
            for v in (config, hole_a, hole_b)
        ]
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
    """

    angles: jnp.ndarray
    cos: jnp.ndarray
    sin: jnp.ndarray
    xyz: jnp.ndarray
    point: np.ndarray

    @property
    def num_points(self) -> int:
        return int(self.xyz.shape[0])

    @classmethod
    def from_arrays(cls, angles, xyz, point=None) -> PointData:
        """From readings ``angles`` (n, num_joints) rad and positions ``xyz`` (n, 3) m."""
        angles = as_float64(angles, "point readings")
        xyz = as_float64(xyz, "measured points")
        if angles.ndim != 2 or xyz.shape != (angles.shape[0], 3):
            raise DataError(
                f"points: readings must be (n, num_joints) and positions (n, 3); got "
                f"{angles.shape} and {xyz.shape}"
            )
        if angles.shape[0] == 0:
            raise DataError("points: no measured points")
        point = np.arange(1, angles.shape[0] + 1) if point is None else np.asarray(point, int)
        return cls(
            jnp.asarray(angles),
            jnp.asarray(np.cos(angles)),
            jnp.asarray(np.sin(angles)),
            jnp.asarray(xyz),
            point,
        )


@dataclasses.dataclass(frozen=True, eq=False)
class Dataset:
    """An arm, what was measured with it, and the split into calibration/verification.

    Two kinds of measurement, either or both: artifact lengths (an artifact's holes and the
    readings taken in them) and points (probe positions measured by an external instrument).

    Parameters
    ----------
    arm : Arm
    holes : (num_holes, 3) float64, optional
        Hole centres in the artifact's frame, m.
    hole_ids : (num_holes,) int
        Hole numbers as the files use them.
    angles : (num_poses, num_joints) float64
        Encoder readings, rad: one row per (configuration, hole) measured.
    pose_config, pose_hole : (num_poses,) int
        Configuration number and hole number of each row of ``angles``.
    verification_holes : tuple of int
        Hole numbers reserved for verification: every length that involves one is verification.
    verification_pairs : tuple of (int, int)
        Hole pairs whose lengths are verification data too.
    measured_points : PointData, optional
        Probe positions in the instrument's frame (m) with their readings; ``None`` if none.
    verification_points : tuple of int
        Point numbers reserved for verification.
    prior_settings : dict
        Keyword arguments for :func:`bayesarm.priors.make_prior` (and, with points,
        :func:`bayesarm.points.make_point_prior`) declared with the data.
    name, source : str
        For reports and messages.
    """

    arm: Arm
    holes: np.ndarray | None = None
    hole_ids: np.ndarray | None = None
    angles: np.ndarray | None = None
    pose_config: np.ndarray | None = None
    pose_hole: np.ndarray | None = None
    verification_holes: tuple[int, ...] = ()
    verification_pairs: tuple[tuple[int, int], ...] = ()
    measured_points: PointData | None = None
    verification_points: tuple[int, ...] = ()
    prior_settings: dict = dataclasses.field(default_factory=dict)
    name: str = "dataset"
    source: str = "<memory>"

    def __post_init__(self):
        length_fields = (self.holes, self.hole_ids, self.angles, self.pose_config, self.pose_hole)
        if all(v is None for v in length_fields):
            if self.measured_points is None:
                raise DataError(f"{self.source}: no measurements (neither lengths nor points)")
            if self.verification_holes or self.verification_pairs:
                raise DataError(f"{self.source}: verification holes given, but no artifact")
        elif any(v is None for v in length_fields):
            raise DataError(
                f"{self.source}: length data need holes, hole_ids, angles, pose_config and "
                "pose_hole together"
            )
        else:
            self._check_lengths()
        if self.measured_points is not None:
            self._check_points()
        elif self.verification_points:
            raise DataError(f"{self.source}: verification points given, but no points")

    def _check_lengths(self):
        where = self.source
        holes = as_float64(self.holes, f"{where}: hole coordinates")
        angles = as_float64(self.angles, f"{where}: encoder readings")
        hole_ids = np.asarray(self.hole_ids, dtype=int)
        pose_config = np.asarray(self.pose_config, dtype=int)
        pose_hole = np.asarray(self.pose_hole, dtype=int)
        if holes.ndim != 2 or holes.shape[1] != 3:
            raise DataError(f"{where}: hole coordinates must have shape (num_holes, 3)")
        if holes.shape[0] < 2:
            raise DataError(f"{where}: the artifact needs at least two holes, got {holes.shape[0]}")
        if hole_ids.shape != (holes.shape[0],) or len(set(hole_ids.tolist())) != hole_ids.size:
            raise DataError(f"{where}: hole numbers must be unique, one per hole")
        n = self.arm.num_joints
        if angles.ndim != 2 or angles.shape[1] != n:
            raise DataError(
                f"{where}: encoder readings must have shape (num_poses, {n}) for a {n}-joint arm; "
                f"got {angles.shape}"
            )
        if pose_config.shape != (angles.shape[0],) or pose_hole.shape != (angles.shape[0],):
            raise DataError(f"{where}: one configuration and hole number is needed per pose")
        unknown = sorted(set(pose_hole.tolist()) - set(hole_ids.tolist()))
        if unknown:
            raise DataError(
                f"{where}: readings refer to hole(s) {unknown} that the artifact does not have "
                f"(holes: {sorted(hole_ids.tolist())})"
            )
        keys = list(zip(pose_config.tolist(), pose_hole.tolist(), strict=True))
        if len(set(keys)) != len(keys):
            dup = next(k for k in keys if keys.count(k) > 1)
            raise DataError(f"{where}: configuration {dup[0]}, hole {dup[1]} is read twice")
        bad_ver = sorted(set(self.verification_holes) - set(hole_ids.tolist()))
        if bad_ver:
            raise DataError(f"{where}: verification hole(s) {bad_ver} are not artifact holes")
        for arr in (holes, angles, hole_ids, pose_config, pose_hole):
            arr.setflags(write=False)
        object.__setattr__(self, "holes", holes)
        object.__setattr__(self, "angles", angles)
        object.__setattr__(self, "hole_ids", hole_ids)
        object.__setattr__(self, "pose_config", pose_config)
        object.__setattr__(self, "pose_hole", pose_hole)
        object.__setattr__(
            self, "verification_holes", tuple(int(h) for h in self.verification_holes)
        )
        pairs = []
        for pair in self.verification_pairs:
            if len(pair) != 2 or pair[0] == pair[1] or not set(pair) <= set(hole_ids.tolist()):
                raise DataError(
                    f"{where}: verification pair {list(pair)} is not two artifact holes"
                )
            pairs.append((min(map(int, pair)), max(map(int, pair))))
        object.__setattr__(self, "verification_pairs", tuple(pairs))
        for split in SPLITS:
            if self.lengths(split).num_lengths == 0:
                raise DataError(
                    f"{where}: the {split} split is empty (verification holes "
                    f"{list(self.verification_holes)}; every configuration needs two measured "
                    f"holes for a {split} length)"
                )

    def _check_points(self):
        where, points = self.source, self.measured_points
        if points.angles.shape[-1] != self.arm.num_joints:
            raise DataError(
                f"{where}: point readings have {points.angles.shape[-1]} joints, the arm "
                f"{self.arm.num_joints}"
            )
        ids = points.point.tolist()
        if len(set(ids)) != len(ids):
            dup = next(i for i in ids if ids.count(i) > 1)
            raise DataError(f"{where}: point {dup} is measured twice")
        ver = tuple(int(v) for v in self.verification_points)
        unknown = sorted(set(ver) - set(ids))
        if unknown:
            raise DataError(f"{where}: verification point(s) {unknown} are not measured points")
        object.__setattr__(self, "verification_points", ver)
        for split in SPLITS:
            if self.point_data(split) is None:
                raise DataError(
                    f"{where}: the {split} split of the points is empty ({len(ids)} points, "
                    f"verification points {list(ver)})"
                )

    @property
    def has_lengths(self) -> bool:
        return self.holes is not None

    @property
    def has_points(self) -> bool:
        return self.measured_points is not None

    @property
    def num_configurations(self) -> int:
        """Number of artifact configurations (0 without lengths)."""
        return len(np.unique(self.pose_config)) if self.has_lengths else 0

    def point_data(self, split: str = "calibration") -> PointData | None:
        """The points of one split (``"calibration"``, ``"verification"`` or ``"all"``); None
        when the dataset has no points, or none in that split."""
        if split not in (*SPLITS, "all"):
            raise DataError(f"unknown split {split!r}: expected one of {(*SPLITS, 'all')}")
        if self.measured_points is None:
            return None
        points = self.measured_points
        is_ver = np.isin(points.point, self.verification_points)
        keep = np.ones_like(is_ver) if split == "all" else is_ver == (split == "verification")
        if not keep.any():
            return None
        return PointData(*(v[keep] for v in points))

    def artifact_lengths(self) -> dict[tuple[int, int], float]:
        """True length of every hole pair (m), keyed by (hole_a, hole_b) with hole_a < hole_b."""
        out = {}
        for (i, hi), (j, hj) in itertools.combinations(enumerate(self.hole_ids.tolist()), 2):
            out[(hi, hj)] = float(np.linalg.norm(self.holes[i] - self.holes[j]))
        return out

    def lengths(self, split: str = "calibration") -> LengthData:
        """The lengths of one split (``"calibration"``, ``"verification"`` or ``"all"``)."""
        if split not in (*SPLITS, "all"):
            raise DataError(f"unknown split {split!r}: expected one of {(*SPLITS, 'all')}")
        if not self.has_lengths:
            raise DataError(f"{self.source}: the dataset has no artifact lengths (points only)")
        true = self.artifact_lengths()
        ver, ver_pairs = set(self.verification_holes), set(self.verification_pairs)
        rows = []
        for config in np.unique(self.pose_config):
            poses = np.flatnonzero(self.pose_config == config)
            poses = poses[np.argsort(self.pose_hole[poses])]
            for pa, pb in itertools.combinations(poses.tolist(), 2):
                ha, hb = int(self.pose_hole[pa]), int(self.pose_hole[pb])
                is_ver = ha in ver or hb in ver or (min(ha, hb), max(ha, hb)) in ver_pairs
                if split == "all" or is_ver == (split == "verification"):
                    rows.append((pa, pb, true[(min(ha, hb), max(ha, hb))], int(config), ha, hb))
        cols = [np.array(c) for c in zip(*rows, strict=True)] if rows else [np.zeros(0, int)] * 6
        pa, pb = cols[0].astype(int), cols[1].astype(int)
        return LengthData.create(
            self.angles[pa],
            self.angles[pb],
            cols[2].astype(np.float64),
            config=cols[3],
            hole_a=cols[4],
            hole_b=cols[5],
        )

    def with_arm(self, arm: Arm) -> Dataset:
        """The same measurements with another arm model (e.g. another free set)."""
        if arm.num_joints != self.arm.num_joints:
            raise DataError(f"arm has {arm.num_joints} joints, the readings {self.arm.num_joints}")
        return dataclasses.replace(self, arm=arm)
