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
from bayesarm.errors import DataError, expect, integers, label_list
from bayesarm.measurements.data import LengthData, PointData, pair_rows
from bayesarm.measurements.length_checks import checked_lengths
from bayesarm.measurements.point_checks import checked_points, point_is_verification

__all__ = ["ERROR_MODEL_NAMES", "SPLITS", "Dataset"]

#: The noise models' names (``[errors] model``), filled in by :mod:`bayesarm.model.registry`
#: when it is imported (the registry is a later layer); :meth:`Dataset.with_error_model` refuses
#: other names at once rather than at the model's first use.
ERROR_MODEL_NAMES: set[str] = set()

SPLITS = ("calibration", "verification")
_ALL = (*SPLITS, "all")


def _check_split(split: str) -> None:
    if split not in _ALL:
        raise DataError(f"unknown split {split!r}: expected one of {_ALL}")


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
        self._check_field_types()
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

    def _check_field_types(self):
        """The fields beside the measurements' arrays (those are checked with what they hold):
        labels, settings tables, the points' data type, the verification lists."""
        for field in ("name", "source"):
            expect(getattr(self, field), str, f"Dataset: {field}", "a label for reports")
        optional = ("compliance_settings", "encoder_settings")
        for field in ("session_settings", "prior_settings", "error_settings", *optional):
            if field not in optional or getattr(self, field) is not None:
                expect(getattr(self, field), dict, f"{self.source}: {field}", "a settings table")
        if self.measured_points is not None:
            expect(self.measured_points, PointData, f"{self.source}: measured_points", "PointData")
        for field in ("verification_holes", "verification_points"):
            ids = integers(getattr(self, field), f"{self.source}: {field}")
            object.__setattr__(self, field, tuple(ids.reshape(-1).tolist()))
        pairs = integers(self.verification_pairs, f"{self.source}: verification_pairs")
        if pairs.size and (pairs.ndim != 2 or pairs.shape[1] != 2):
            raise DataError(f"{self.source}: verification_pairs must be pairs of hole numbers")
        object.__setattr__(self, "verification_pairs", tuple(map(tuple, pairs.tolist())))
        for field in ("sessions", "verification_sessions", "markers"):
            names = label_list(getattr(self, field), f"{self.source}: {field}")
            object.__setattr__(self, field, names)

    def _check_lengths(self):
        for field, value in checked_lengths(self).items():
            object.__setattr__(self, field, value)
        where = self.source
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
            if not isinstance(name, str) or (ERROR_MODEL_NAMES and name not in ERROR_MODEL_NAMES):
                known = ", ".join(sorted(ERROR_MODEL_NAMES))
                raise DataError(f"with_error_model: unknown error model {name!r} ({known})")
            settings["model"] = name
        settings.update({k: v for k, v in options.items() if v is not None})
        return dataclasses.replace(self, error_settings=settings)

    def with_arm(self, arm: SerialArm) -> Dataset:
        """The same measurements with another arm model (e.g. another free set)."""
        expect(arm, SerialArm, "with_arm: arm", "an Arm or a UrdfArm")
        if arm.num_joints != self.arm.num_joints:
            raise DataError(f"arm has {arm.num_joints} joints, the readings {self.arm.num_joints}")
        return dataclasses.replace(self, arm=arm)
