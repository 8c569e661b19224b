"""The checks of a dataset's artifact lengths (used by :class:`~bayesarm.measurements.dataset.
Dataset`): the artifact's holes and axes, the readings taken in them, and which holes and pairs
are held out for verification.
"""

from __future__ import annotations

import numpy as np

from bayesarm.errors import DataError, as_float64, check_size, integers

__all__ = ["checked_lengths"]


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


def checked_lengths(dataset) -> dict:
    """The dataset's length fields checked and converted (read-only arrays, unit hole axes,
    sorted verification pairs), by field name (the verification lists' types are the
    Dataset's own check); else a DataError naming the
    dataset's source and what is wrong."""
    where = dataset.source
    holes = as_float64(dataset.holes, f"{where}: hole coordinates")
    angles = as_float64(dataset.angles, f"{where}: encoder readings")
    hole_ids = integers(dataset.hole_ids, f"{where}: hole numbers")
    pose_config = integers(dataset.pose_config, f"{where}: pose configurations")
    pose_hole = integers(dataset.pose_hole, f"{where}: pose hole numbers")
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
    axes = None if dataset.hole_axes is None else _unit_axes(dataset.hole_axes, len(holes), where)
    n = dataset.arm.num_joints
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
    bad_ver = sorted(set(dataset.verification_holes) - set(hole_ids.tolist()))
    if bad_ver:
        raise DataError(f"{where}: verification hole(s) {bad_ver} are not artifact holes")
    pairs = []
    for pair in dataset.verification_pairs:
        if len(pair) != 2 or pair[0] == pair[1] or not set(pair) <= set(hole_ids.tolist()):
            raise DataError(f"{where}: verification pair {list(pair)} is not two artifact holes")
        pairs.append((min(map(int, pair)), max(map(int, pair))))
    for arr in (holes, angles, hole_ids, pose_config, pose_hole):
        arr.setflags(write=False)
    return {
        "holes": holes,
        "angles": angles,
        "hole_ids": hole_ids,
        "pose_config": pose_config,
        "pose_hole": pose_hole,
        "hole_axes": axes,
        "verification_pairs": tuple(pairs),
    }
