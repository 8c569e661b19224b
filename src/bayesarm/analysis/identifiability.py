"""Which parameters can the data identify? SVD of the scaled residual Jacobian, for any model.

At the nominal arm (each placement fitted by Kabsch), the Jacobian ``J = d residuals / d theta``
of the calibration measurements (every kind's, in metres) with respect to the deviations and
placements is scaled column by column by a typical size (``length_sd_mm`` for parameters in m,
``angle_sd_rad`` for those in rad: a millimetre and an encoder step weigh alike), then
decomposed: ``J S = U diag(s) V^T``. Its numerical rank is the number of
directions in parameter space that the data constrain. Columns that are zero are parameters that
do not move lengths (to first order at the nominal pose); right singular vectors with (near) zero
singular values name the groups of parameters that move lengths only together (collinear
groups). QR with column pivoting picks one maximal identifiable set, in order of how strongly
the data determine each parameter.

:func:`free_set_advice` refits the regression for each parameter that could be freed with one
compiled solver for every free set (:func:`bayesarm.inference.regression.least_squares_fn`'s mask).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from bayesarm.analysis.prediction import predict
from bayesarm.compilation import model_program
from bayesarm.errors import NumericalError, between, expect, label_list, positive, typed_fields
from bayesarm.inference.regression import least_squares_fn
from bayesarm.measurements.dataset import SPLITS, Dataset
from bayesarm.model.model import Model, compiled
from bayesarm.model.posterior import Posterior
from bayesarm.model.registry import model_for

__all__ = [
    "Identifiability",
    "all_parameters",
    "free_set_advice",
    "identifiability",
    "preferred_identifiable_set",
    "prior_preference",
]


def all_parameters(arm) -> tuple[str, ...]:
    """Every parameter of an arm's description (DH: alpha1, a1, d1, gamma1, beta1, alpha2, ...,
    no beta outside the generalized-DH convention; URDF: per movable joint its origin's x, y, z,
    roll, pitch, yaw and its offset, then the tool's x, y, z)."""
    return arm.parameter_names()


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

    def __post_init__(self):
        typed_fields(self)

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


def _residual_jacobian(model: Model):
    idx = jnp.asarray(model.layout.kind_indices("kinematic", "placement"))

    def jac(x, data):
        out = jax.jacfwd(lambda v: model.residuals(x.at[idx].set(v), data))(x[idx])
        return jnp.concatenate(jax.tree_util.tree_leaves(out), axis=0)

    return jac


def _jacobian_fn(model: Model):
    return model_program(_residual_jacobian, model)


def _model(dataset: Dataset, names) -> Model:
    if names is None:
        names = all_parameters(dataset.arm)
    names = label_list(names, "identifiability: names")
    return model_for(dataset.with_arm(dataset.arm.with_free(tuple(names))))


def identifiability(
    dataset: Dataset,
    names=None,
    *,
    length_sd_mm: float = 1.0,
    angle_sd_rad: float = 0.00314,
    rtol: float = 1e-5,
    loading: float = 0.1,
) -> Identifiability:
    """Identifiability of ``names`` (default: every parameter of the arm's convention) and of the
    placements (with points, the six base parameters) from the dataset's calibration data, at
    the nominal arm.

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
    expect(dataset, Dataset, "identifiability: dataset", "bayesarm.load_dataset(path)")
    positive(length_sd_mm, "identifiability: length_sd_mm")
    positive(angle_sd_rad, "identifiability: angle_sd_rad")
    between(rtol, "identifiability: rtol", 0.0, 1.0)
    between(loading, "identifiability: loading", 0.0, 1.0)
    model = _model(dataset, names)
    data = dataset.measurements("calibration")
    jac = np.asarray(_jacobian_fn(model)(jnp.asarray(model.initial_point(data)), data))
    idx = model.layout.kind_indices("kinematic", "placement")
    names = tuple(model.names[i] for i in idx)
    units = np.array([model.layout.units[i] for i in idx])
    # a compliance's scale: a joint load of ~10 N m (N) moves it by an angle_sd_rad (length)
    scale = np.select(
        [units == "m", units == "rad", units == "m/N"],
        [length_sd_mm * 1e-3, angle_sd_rad, length_sd_mm * 1e-4],
        angle_sd_rad / 10.0,
    )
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


def prior_preference(
    dataset: Dataset, *, length_sd_mm: float = 1.0, angle_sd_rad: float = 0.00314
) -> tuple[str, ...]:
    """Every parameter of the arm, least known first: the arm's
    :meth:`~bayesarm.arms.serial.SerialArm.preference` (offsets, then lengths, then angles),
    stably sorted by the decade of each deviation's prior sd per typical size
    (``length_sd_mm`` for those in m, ``angle_sd_rad`` for those in rad: the scales
    :func:`identifiability` weighs columns by), largest first.

    So of two parameters that move the data alike, the one the prior says is an order of
    magnitude less known is calibrated: an unknown tool point (``tool_sd_mm = 200``) as the tool
    point, not as a joint origin with a 2 mm prior that would stand in for it tens of prior sds
    out. Prior sds within a factor of ~3 of each other keep the arm's order.
    """
    from bayesarm.model.priors import prior_for

    arm = dataset.arm.with_free(dataset.arm.parameter_names())
    prior = prior_for(dataset.with_arm(arm))
    model = model_for(dataset.with_arm(arm))
    idx = model.layout.indices(model.layout.block("deviation").names)
    sd = np.sqrt(np.diag(prior.cov))[idx]
    typical = np.where(arm.is_length(), length_sd_mm * 1e-3, angle_sd_rad)
    decade = dict(zip(arm.free, np.rint(np.log10(sd / typical)), strict=True))
    return tuple(sorted(arm.preference(), key=lambda n: -decade[n]))


def preferred_identifiable_set(
    dataset: Dataset, *, order=None, rtol: float = 1e-5, **scales
) -> tuple[str, ...]:
    """A maximal identifiable set of the arm's parameters, taken greedily in ``order`` (default
    :func:`prior_preference`: the least known first, else offsets, then lengths, then angles):
    each is kept when it raises the rank of the kept columns (the placements always kept
    first), so that of two parameters that move the data alike the preferred one is calibrated
    and the other is held at its nominal value. Returned in the arm's parameter order; its size
    is the rank :func:`identifiability` reports less the placements'.

    ``rtol`` and ``scales`` (``length_sd_mm``, ``angle_sd_rad``) as in :func:`identifiability`.
    """
    arm = dataset.arm
    names = arm.parameter_names()
    ident = identifiability(dataset, names, rtol=rtol, **scales)
    kept = [n for n in ident.names if n not in names]
    rank = ident.rank_of(kept)
    for name in prior_preference(dataset, **scales) if order is None else order:
        if name in kept:
            continue
        new = ident.rank_of([*kept, name])
        if new > rank:
            kept.append(name)
            rank = new
    return tuple(n for n in names if n in kept)


def _masked_refit(model: Model):
    fit = least_squares_fn(model)
    return lambda data, x0, mask: fit(data, x0, mask=mask)[:2]


def _refit_fn(model: Model):
    return model_program(_masked_refit, model)


def free_set_advice(dataset: Dataset, ident: Identifiability) -> dict:
    """Compare the dataset's free set with what the data identify.

    Returns ``{"free": [...], "free_rank": r, "not_identifiable": [...], "could_free": {name:
    {"rms_mm": {"calibration", "verification"}, "deviation": value}}, "rms_mm": {...}}``:
    free parameters (placements included) the data cannot separate (when the free set is rank
    deficient), and parameters outside the free set whose addition keeps it identifiable, each
    with the regression RMS error (mm; of 3-D distances for points) and its fitted deviation
    when freed. A model with several kinds has no regression: the entries are empty and there
    is no ``rms_mm``.
    """
    expect(dataset, Dataset, "free_set_advice: dataset", "bayesarm.load_dataset(path)")
    expect(
        ident,
        Identifiability,
        "free_set_advice: ident",
        "bayesarm.analysis.identifiability(dataset)",
    )
    model = model_for(dataset)
    placements = tuple(n for b in model.layout.of_kind("placement") for n in b.names)
    free = (*dataset.arm.free, *placements)
    examined = [n for n in ident.names if n not in placements]
    missing = [n for n in dataset.arm.free if n not in examined]
    if missing:  # ident examined a subset (``identify --params``): the free set joins it
        ident = identifiability(dataset, [*examined, *missing], rtol=ident.rtol)
    free_rank = ident.rank_of(free)
    not_identifiable = []
    if free_rank < len(free):
        not_identifiable = [
            n for n in free if ident.rank_of([f for f in free if f != n]) == free_rank
        ]
    advice = {
        "free": list(free),
        "free_rank": free_rank,
        "not_identifiable": not_identifiable,
        "could_free": {},
    }
    if free_rank < len(free):
        return advice
    candidates = [
        n for n in ident.names if n not in free and ident.rank_of([*free, n]) == len(free) + 1
    ]
    if not model.closed_form_profile:
        advice["could_free"] = {n: {} for n in candidates}
        return advice
    # One solver over every examined parameter; each free set is a mask.
    full = _model(dataset, [n for n in ident.names if n not in placements])
    data = dataset.measurements("calibration")
    x0 = jnp.asarray(full.initial_point(data))
    moving = [full.names[i] for i in full.layout.kind_indices("kinematic", "placement")]

    def regression_rms(names) -> tuple[np.ndarray, dict]:
        mask = jnp.asarray([1.0 if n in names else 0.0 for n in moving])
        x, ok = _refit_fn(full)(data, x0, mask)
        if not bool(ok):
            raise NumericalError(f"regression with {', '.join(names)} free did not converge")
        x = compiled(full).profile_noise(x, data, normalisation="gaussian")
        belief = Posterior(names=full.names, mean=np.asarray(x), layout=full.layout)
        out = {}
        for split in SPLITS:
            (pred,) = predict(full, belief, dataset.measurements(split)).values()
            out[split] = pred.rms_error() * 1e3
        return np.asarray(x), out

    advice["rms_mm"] = regression_rms(free)[1]
    for name in candidates:
        x, rms_mm = regression_rms([*free, name])
        advice["could_free"][name] = {
            "rms_mm": rms_mm,
            "deviation": float(x[full.names.index(name)]),
        }
    return advice
