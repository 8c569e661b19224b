"""Which kinematic parameters can length data identify? SVD of the scaled residual Jacobian.

At the nominal arm, the Jacobian ``J = d residuals / d deviation`` of the calibration lengths is
scaled column by column by each parameter's prior sd (so that a millimetre and an encoder step
weigh alike), then decomposed: ``J S = U diag(s) V^T``. Its numerical rank is the number of
directions in parameter space that the data constrain. Columns that are zero are parameters that
do not move lengths (to first order at the nominal pose); right singular vectors with (near) zero
singular values name the groups of parameters that move lengths only together (collinear
groups). QR with column pivoting picks one maximal identifiable set, in order of how strongly
the data determine each parameter.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from bayesarm.data import Dataset
from bayesarm.kinematics import FIELDS
from bayesarm.likelihood import length_residuals
from bayesarm.points import BASE_NAMES, place_base, predicted_points

__all__ = ["Identifiability", "all_parameters", "free_set_advice", "identifiability"]


def all_parameters(num_joints: int, convention: str = "generalized-dh") -> tuple[str, ...]:
    """Every parameter of an arm: alpha1, a1, d1, gamma1, beta1, alpha2, ... (no beta outside
    the generalized-DH convention)."""
    fields = FIELDS if convention == "generalized-dh" else FIELDS[:4]
    return tuple(f"{field}{j + 1}" for j in range(num_joints) for field in fields)


@dataclasses.dataclass(frozen=True)
class Identifiability:
    """What the data can identify among ``names``.

    Attributes
    ----------
    names : tuple of str
        The parameters examined.
    singular_values : (p,) array
        Of the sd-scaled Jacobian, descending (units: metres of length error per prior sd).
    rank : int
        Numerical rank: singular values above ``rtol`` times the largest.
    no_effect : tuple of str
        Parameters whose scaled column is below ``rtol`` times the largest singular value.
    collinear_groups : tuple of tuple of str
        For each unidentified direction among the remaining parameters, those that carry it.
    identifiable_set : tuple of str
        A maximal identifiable subset (QR with column pivoting), strongest first.
    """

    names: tuple[str, ...]
    singular_values: np.ndarray
    rank: int
    no_effect: tuple[str, ...]
    collinear_groups: tuple[tuple[str, ...], ...]
    identifiable_set: tuple[str, ...]
    rtol: float
    scaled_jacobian: np.ndarray = dataclasses.field(repr=False)

    def rank_of(self, subset) -> int:
        """Numerical rank of the columns of ``subset`` (same threshold as :attr:`rank`)."""
        cols = [self.names.index(n) for n in subset]
        if not cols:
            return 0
        s = np.linalg.svd(self.scaled_jacobian[:, cols], compute_uv=False)
        return int(np.sum(s > self.rtol * self.singular_values[0]))

    def to_dict(self) -> dict:
        return {
            "names": list(self.names),
            "rank": self.rank,
            "num_parameters": len(self.names),
            "singular_values": self.singular_values.tolist(),
            "rtol": self.rtol,
            "no_effect": list(self.no_effect),
            "collinear_groups": [list(g) for g in self.collinear_groups],
            "identifiable_set": list(self.identifiable_set),
        }


def _jacobian(dataset: Dataset, arm) -> np.ndarray:
    """Residual Jacobian of the calibration data at the nominal arm: the lengths' (m, p), then
    with points the points' (3n, p + 6) (columns: deviations, base; length rows padded)."""
    p = arm.num_free
    blocks = []
    if dataset.has_lengths:
        jac_fn = jax.jit(jax.jacfwd(lambda x, d: length_residuals(x, arm, d)))
        jac = np.asarray(jac_fn(jnp.zeros(p), dataset.lengths("calibration")))
        blocks.append(np.c_[jac, np.zeros((len(jac), 6))] if dataset.has_points else jac)
    if dataset.has_points:
        points = dataset.point_data("calibration")
        base, _ = place_base(arm, points, np.zeros(p))

        def positions(x, pts):
            return predicted_points(x[:p], x[p:], arm, pts).reshape(-1)

        jac_fn = jax.jit(jax.jacfwd(positions))
        blocks.append(np.asarray(jac_fn(jnp.asarray(np.r_[np.zeros(p), base]), points)))
    return np.concatenate(blocks, axis=0)


def identifiability(
    dataset: Dataset,
    names=None,
    *,
    length_sd_mm: float = 1.0,
    angle_sd_rad: float = 0.00314,
    rtol: float = 1e-5,
    loading: float = 0.1,
) -> Identifiability:
    """Identifiability of ``names`` (default: every generalized-DH parameter; with points, the
    six base parameters too) from the dataset's calibration data, at the nominal arm.

    Parameters
    ----------
    dataset : Dataset
    names : sequence of str, optional
    length_sd_mm, angle_sd_rad : float
        Column scales (prior sds) of lengths and angles.
    rtol : float
        Relative threshold on singular values and column norms: a parameter that moves lengths
        by less than ``rtol`` of the strongest direction (per prior sd) counts as no effect.
    loading : float
        A parameter belongs to a collinear group when its weight in the unidentified direction
        exceeds this.
    """
    if names is None:
        names = all_parameters(dataset.arm.num_joints, dataset.arm.convention)
    arm = dataset.arm.with_free(tuple(names))
    jac = _jacobian(dataset, arm)
    names, is_length = arm.free, arm.is_length()
    if dataset.has_points:  # the base: three rotations, then three translations
        names, is_length = (*names, *BASE_NAMES), np.r_[is_length, [False] * 3, [True] * 3]
    scale = np.where(is_length, length_sd_mm * 1e-3, angle_sd_rad)
    scaled = jac * scale
    s = np.linalg.svd(scaled, compute_uv=False)
    tol = rtol * s[0]
    rank = int(np.sum(s > tol))
    col_norm = np.linalg.norm(scaled, axis=0)
    effect = col_norm > tol
    no_effect = tuple(n for n, e in zip(names, effect, strict=True) if not e)
    groups = []
    kept = [n for n, e in zip(names, effect, strict=True) if e]
    if kept:
        _, s_kept, vt = np.linalg.svd(scaled[:, effect], full_matrices=True)
        s_full = np.zeros(len(kept))
        s_full[: len(s_kept)] = s_kept
        for v, sv in zip(vt, s_full, strict=True):
            if sv <= tol:
                members = {kept[i] for i in np.flatnonzero(np.abs(v) > loading)}
                # Directions that share parameters describe one group.
                for g in [g for g in groups if g & members]:
                    groups.remove(g)
                    members |= g
                groups.append(members)
    groups = [tuple(n for n in names if n in g) for g in groups]
    _, _, piv = scipy.linalg.qr(scaled, pivoting=True, mode="economic")
    return Identifiability(
        names=names,
        singular_values=s,
        rank=rank,
        no_effect=no_effect,
        collinear_groups=tuple(groups),
        identifiable_set=tuple(names[i] for i in piv[:rank]),
        rtol=rtol,
        scaled_jacobian=scaled,
    )


def free_set_advice(dataset: Dataset, ident: Identifiability) -> dict:
    """Compare the dataset's free set with what the data identify.

    Returns ``{"free": [...], "free_rank": r, "not_identifiable": [...], "could_free": {name:
    {"rms_mm": {"calibration", "verification"}, "deviation": value}}, "rms_mm": {...}}``:
    free parameters the data cannot separate (when the free set is rank deficient), and
    parameters outside the free set whose addition keeps it identifiable, each with the
    regression RMS (mm) and its fitted deviation when freed (lengths only: with points the
    entries are empty and there is no ``rms_mm``; the base parameters count as free).
    """
    from bayesarm.bounds import predict
    from bayesarm.likelihood import LengthModel
    from bayesarm.regression import fit_regression

    base = BASE_NAMES if dataset.has_points else ()
    free = (*dataset.arm.free, *base)
    free_rank = ident.rank_of(free)
    not_identifiable = []
    if free_rank < len(free):
        not_identifiable = [
            n for n in free if ident.rank_of([f for f in free if f != n]) == free_rank
        ]

    def regression_rms(arm):
        model = LengthModel(arm, dataset.lengths("calibration"))
        reg = fit_regression(model)
        ver = predict(arm, reg, dataset.lengths("verification")).rms_error()
        return reg, {"calibration": reg.diagnostics["rms"] * 1e3, "verification": ver * 1e3}

    # Regression RMS values are those of the paper's least squares on lengths; with points
    # (where a refit per candidate means a new compiled point model) only the ranks are given.
    refit = not dataset.has_points
    advice = {
        "free": list(free),
        "free_rank": free_rank,
        "not_identifiable": not_identifiable,
        "could_free": {},
    }
    if free_rank == len(free):
        if refit:
            advice["rms_mm"] = regression_rms(dataset.arm)[1]
        for name in ident.names:
            if name not in free and ident.rank_of([*free, name]) == len(free) + 1:
                entry = {}
                if refit:
                    reg, rms_mm = regression_rms(dataset.arm.with_free([*dataset.arm.free, name]))
                    entry = {"rms_mm": rms_mm, "deviation": float(reg.deviation[-1])}
                advice["could_free"][name] = entry
    return advice
