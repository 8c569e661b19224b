"""A dataset in memory: an arm, what was measured with it, and the calibration/verification split.

A length measurement is one placement of the probe in one hole of the artifact, for one artifact
configuration (a placement of the plate in the workspace). Within a configuration, every pair of
measured holes gives one length whose true value is the distance between the holes (eq. (5)-(6)).
A pair that involves a verification hole (or is a verification pair) is verification data, all
others calibration data (paper sec. 5.5: hole 6 is the verification hole).

Points are probe positions measured by an external instrument (laser tracker, CMM) in its own
frame, each with the readings it was taken at; a point listed for verification is held out, and
so is every point of a verification session (a held-out session: tomorrow's measurements).

:meth:`Dataset.measurements` gives a split as ``{kind: data}`` (``"lengths"``: LengthData,
``"points"``: PointData), the form every model and engine takes. Files on disk are read by
:mod:`bayesarm.datasets`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bayesarm.arms.serial import SerialArm
from bayesarm.errors import DataError, as_float64, check_size
from bayesarm.measurements.data import LengthData, PointData, pair_rows
from bayesarm.measurements.point_checks import checked_points, point_is_verification

__all__ = ["SPLITS", "Dataset"]

SPLITS = ("calibration", "verification")
_ALL = (*SPLITS, "all")


def _check_split(split: str) -> None:
    if split not in _ALL:
        raise DataError(f"unknown split {split!r}: expected one of {_ALL}")


def _unit_axes(axes, num_holes: int, where: str) -> np.ndarray:
    """The holes' axes as unit vectors (num_holes, 3), read-only, else a DataError."""
    axes = as_float64(axes, f"{where}: hole axes")
    if axes.shape != (num_holes, 3):
        raise DataError(f"{where}: hole axes must have shape ({num_holes}, 3); got {axes.shape}")
    norm = np.linalg.norm(axes, axis=1)
    if np.any(norm < 1e-12):
        raise DataError(f"{where}: a hole axis is the zero vector; give its direction")
    out = axes / norm[:, None]
    out.setflags(write=False)
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class Dataset:
    """An arm, what was measured with it, and the split into calibration/verification.

    Two kinds of measurement, either or both: artifact lengths (an artifact's holes and the
    readings taken in them) and points (probe positions measured by an external instrument).

    Parameters
    ----------
    arm : SerialArm
    holes : (num_holes, 3) float64, optional
        Hole centres in the artifact's frame, m.
    hole_ids : (num_holes,) int
        Hole numbers as the files use them.
    hole_axes : (num_holes, 3) float64, optional
        Every hole's axis in the artifact's frame (any length, made a unit vector; the sign
        does not matter): what an axial seating error runs along
        (:class:`bayesarm.model.seating.AnisotropicSeating`); None when not known.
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
    sessions : tuple of str
        Names of the measurement sessions (``measured_points.session`` indexes them); empty
        when the data name none.
    verification_sessions : tuple of str
        Sessions whose points are all verification data.
    session_settings : dict
        Which effects a session has (``[sessions]`` in dataset.toml: ``offsets``, ``base``;
        :class:`bayesarm.model.sessions.Sessions`).
    markers : tuple of str
        Names of the markers of a rigid body (``measured_points.marker`` indexes them), the
        reference (the arm's tool point) first; empty when the data name none
        (:mod:`bayesarm.model.markers`).
    compliance_settings : dict or None
        ``[compliance]`` in dataset.toml (``joints``, ``payload_kg``, ``gravity``): the joints'
        give under gravity (:mod:`bayesarm.model.compliance`); None: no compliance model.
    encoder_settings : dict or None
        ``[encoder]`` in dataset.toml (``joints``, ``harmonics``): the readings' periodic errors
        (:mod:`bayesarm.model.encoders`); None: no encoder harmonics.
    prior_settings : dict
        Keyword arguments of :func:`bayesarm.model.priors.make_prior` declared with the data.
    error_settings : dict
        The error model (``model``: "iid" by default, or "seating") and its options
        (``floor_mm``), as ``[errors]`` in dataset.toml; :func:`bayesarm.model.registry.model_for`
        reads
        them.
    name, source : str
        For reports and messages.
    """

    arm: SerialArm
    holes: np.ndarray | None = None
    hole_ids: np.ndarray | None = None
    hole_axes: np.ndarray | None = None
    angles: np.ndarray | None = None
    pose_config: np.ndarray | None = None
    pose_hole: np.ndarray | None = None
    verification_holes: tuple[int, ...] = ()
    verification_pairs: tuple[tuple[int, int], ...] = ()
    measured_points: PointData | None = None
    verification_points: tuple[int, ...] = ()
    sessions: tuple[str, ...] = ()
    verification_sessions: tuple[str, ...] = ()
    session_settings: dict = dataclasses.field(default_factory=dict)
    markers: tuple[str, ...] = ()
    compliance_settings: dict | None = None
    encoder_settings: dict | None = None
    prior_settings: dict = dataclasses.field(default_factory=dict)
    error_settings: dict = dataclasses.field(default_factory=dict)
    name: str = "dataset"
    source: str = "<memory>"

    def __post_init__(self):
        if not isinstance(self.arm, SerialArm):
            raise DataError(
                f"{self.source}: arm must be a bayesarm.Arm or UrdfArm, got {type(self.arm)}"
            )
        object.__setattr__(self, "_lengths", {})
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
        elif self.sessions or self.verification_sessions or self.markers:
            raise DataError(f"{self.source}: sessions or markers given, but no points")
        for table in ("compliance", "encoder"):
            settings = getattr(self, f"{table}_settings")
            if settings is not None and (self.has_lengths or not self.has_points):
                raise DataError(
                    f"{self.source}: [{table}] is a model of points (yet): these data have "
                    "artifact lengths"
                )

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
        if hole_ids.shape != (holes.shape[0],) or len(np.unique(hole_ids)) != hole_ids.size:
            raise DataError(f"{where}: hole numbers must be unique, one per hole")
        check_size(holes, f"{where}: hole coordinates")
        ia, ib = np.triu_indices(holes.shape[0], k=1)
        close = np.linalg.norm(holes[ia] - holes[ib], axis=-1) < 1e-6
        if np.any(close):
            i, j = ia[np.argmax(close)], ib[np.argmax(close)]
            raise DataError(
                f"{where}: holes {hole_ids[i]} and {hole_ids[j]} are at the same position "
                "(less than 1 um apart): their length is zero; check the artifact file"
            )
        if self.hole_axes is not None:
            object.__setattr__(self, "hole_axes", _unit_axes(self.hole_axes, holes.shape[0], where))
        n = self.arm.num_joints
        if angles.ndim != 2 or angles.shape[1] != n:
            raise DataError(
                f"{where}: encoder readings must have shape (num_poses, {n}) for a {n}-joint arm; "
                f"got {angles.shape}"
            )
        if pose_config.shape != (angles.shape[0],) or pose_hole.shape != (angles.shape[0],):
            raise DataError(f"{where}: one configuration and hole number is needed per pose")
        unknown = np.setdiff1d(pose_hole, hole_ids)
        if unknown.size:
            raise DataError(
                f"{where}: readings refer to hole(s) {unknown.tolist()} that the artifact does "
                f"not have (holes: {sorted(hole_ids.tolist())})"
            )
        keys = np.stack([pose_config, pose_hole], axis=1)
        uniq, counts = np.unique(keys, axis=0, return_counts=True)
        if np.any(counts > 1):
            dup = uniq[np.argmax(counts > 1)]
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
        for field, value in checked_points(self).items():
            object.__setattr__(self, field, value)
        for split in SPLITS:
            if self.point_data(split) is None:
                held = f", verification sessions {list(self.verification_sessions)}"
                raise DataError(
                    f"{self.source}: the {split} split of the points is empty "
                    f"({np.unique(self.measured_points.point).size} points, verification points "
                    f"{list(self.verification_points)}{held if self.sessions else ''})"
                )

    @property
    def has_lengths(self) -> bool:
        return self.holes is not None

    @property
    def has_points(self) -> bool:
        return self.measured_points is not None

    @property
    def kinds(self) -> tuple[str, ...]:
        """The kinds of measurement the dataset has, in model order: lengths, then points."""
        kinds = (("lengths", self.has_lengths), ("points", self.has_points))
        return tuple(k for k, has in kinds if has)

    @property
    def num_configurations(self) -> int:
        """Number of artifact configurations (0 without lengths)."""
        return len(np.unique(self.pose_config)) if self.has_lengths else 0

    def measurements(self, split: str = "calibration") -> dict:
        """``{kind: data}`` of one split: ``"lengths"`` (LengthData) and/or ``"points"``
        (PointData), as every model and engine takes them."""
        _check_split(split)
        out = {}
        if self.has_lengths:
            out["lengths"] = self.lengths(split)
        if self.has_points:
            out["points"] = self.point_data(split)
        return out

    def split_index(self, kind: str, split: str) -> np.ndarray:
        """Positions, in ``measurements("all")[kind]``, of the measurements of ``split`` (in
        that split's own order)."""
        _check_split(split)
        if kind == "lengths":
            pa, pb = pair_rows(self.pose_config, self.pose_hole)
            is_ver = self._is_verification_pair(self.pose_hole[pa], self.pose_hole[pb])
        elif kind == "points":
            is_ver = point_is_verification(self)
        else:
            raise DataError(f"unknown kind of measurement {kind!r}")
        if split == "all":
            return np.arange(is_ver.size)
        return np.flatnonzero(is_ver == (split == "verification"))

    def _is_verification_pair(self, ha: np.ndarray, hb: np.ndarray) -> np.ndarray:
        lo, hi = np.minimum(ha, hb), np.maximum(ha, hb)
        is_ver = np.isin(ha, self.verification_holes) | np.isin(hb, self.verification_holes)
        for a, b in self.verification_pairs:
            is_ver |= (lo == a) & (hi == b)
        return is_ver

    def point_data(self, split: str = "calibration") -> PointData | None:
        """The points of one split (``"calibration"``, ``"verification"`` or ``"all"``); None
        when the dataset has no points, or none in that split."""
        _check_split(split)
        if self.measured_points is None:
            return None
        points = self.measured_points
        is_ver = point_is_verification(self)
        keep = np.ones_like(is_ver) if split == "all" else is_ver == (split == "verification")
        if not keep.any():
            return None
        return PointData(*(v[keep] for v in points))

    def artifact_lengths(self) -> dict[tuple[int, int], float]:
        """True length of every hole pair (m), keyed by (hole_a, hole_b) with hole_a < hole_b."""
        ids = self.hole_ids.tolist()
        ia, ib = np.triu_indices(len(ids), k=1)
        dist = np.linalg.norm(self.holes[ia] - self.holes[ib], axis=-1)
        return {
            (min(ids[i], ids[j]), max(ids[i], ids[j])): float(v)
            for i, j, v in zip(ia, ib, dist, strict=True)
        }

    def lengths(self, split: str = "calibration") -> LengthData:
        """The lengths of one split (``"calibration"``, ``"verification"`` or ``"all"``), in
        order of configuration, then hole pair; built once per split (linear in the readings)."""
        _check_split(split)
        if not self.has_lengths:
            raise DataError(f"{self.source}: the dataset has no artifact lengths (points only)")
        if split not in self._lengths:
            self._lengths[split] = self._build_lengths(split)
        return self._lengths[split]

    def _build_lengths(self, split: str) -> LengthData:
        pa, pb = pair_rows(self.pose_config, self.pose_hole)
        ha, hb = self.pose_hole[pa], self.pose_hole[pb]
        is_ver = self._is_verification_pair(ha, hb)
        keep = np.ones_like(is_ver) if split == "all" else is_ver == (split == "verification")
        pa, pb, ha, hb = pa[keep], pb[keep], ha[keep], hb[keep]
        sorter = np.argsort(self.hole_ids)
        ia, ib = (sorter[np.searchsorted(self.hole_ids, h, sorter=sorter)] for h in (ha, hb))
        between = self.holes[ia] - self.holes[ib]
        true = np.linalg.norm(between, axis=-1)
        return LengthData.create(
            self.angles[pa],
            self.angles[pb],
            true,
            config=self.pose_config[pa],
            hole_a=ha,
            hole_b=hb,
            seat_a=pa,
            seat_b=pb,
            direction=between / true[:, None],
            axes=None
            if self.hole_axes is None
            else np.stack([self.hole_axes[ia], self.hole_axes[ib]], 1),
        )

    def describe(self) -> dict:
        """Name, source and counts per kind and split (report.json's ``dataset``)."""
        out: dict = {"name": self.name, "source": self.source}
        if self.has_lengths:
            out["num_lengths"] = {s: self.lengths(s).num_lengths for s in SPLITS}
            out["num_configurations"] = self.num_configurations
            out["verification_holes"] = list(self.verification_holes)
        if self.has_points:
            out["num_points"] = {s: self.point_data(s).num_points for s in SPLITS}
            out["verification_points"] = list(self.verification_points)
        if self.sessions:
            out["sessions"] = list(self.sessions)
            out["verification_sessions"] = list(self.verification_sessions)
        if self.markers:
            out["markers"] = list(self.markers)
            out["num_postures"] = {s: int(np.unique(self.point_data(s).point).size) for s in SPLITS}
        return out

    def plausibility(self) -> list[str]:
        """Warnings about legal but implausible input (:func:`bayesarm.measurements.plausibility.
        dataset_notes`)."""
        from bayesarm.measurements.plausibility import dataset_notes

        return dataset_notes(self)

    def with_error_model(self, name: str | None, **options) -> Dataset:
        """The same measurements under another error model ("iid", "seating"; None keeps the
        declared one), with its options (e.g. ``floor_mm``) replacing the declared ones."""
        settings = dict(self.error_settings)
        if name is not None:
            settings["model"] = name
        settings.update({k: v for k, v in options.items() if v is not None})
        return dataclasses.replace(self, error_settings=settings)

    def with_arm(self, arm: SerialArm) -> Dataset:
        """The same measurements with another arm model (e.g. another free set)."""
        if arm.num_joints != self.arm.num_joints:
            raise DataError(f"arm has {arm.num_joints} joints, the readings {self.arm.num_joints}")
        return dataclasses.replace(self, arm=arm)
