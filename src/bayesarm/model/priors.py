"""Gaussian priors over a model's parameter blocks (paper sec. 4.1, eqs. (11)-(13), (31)).

- ``deviation``: zero mean, sd by kind (``length_sd_mm`` for a and d, ``angle_sd_rad`` for the
  angles; per parameter in ``sd``), correlation ``rho`` within the length and within the angle
  parameters (Table V), eq. (13): ``Sigma_ij = rho_ij sd_i sd_j``.
- each kind's noise level: ``lambda`` from a central sd and its +-2 sd half-range
  (:func:`bayesarm.model.likelihood.lambda_prior`: ``sigma_mm``, ``sigma_halfrange_mm`` for lengths,
  ``sigma_points_mm``, ``sigma_points_halfrange_mm`` for points).
- placements (``base`` for points): a wide zero-mean prior (``base_rotation_sd_rad``,
  ``base_translation_sd_m``): the instrument may stand anywhere.

Blocks are uncorrelated with each other.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from bayesarm.errors import DataError, as_float64, between, expect, label_list, positive
from bayesarm.model.layout import Layout
from bayesarm.model.likelihood import lambda_prior
from bayesarm.model.model import Model, check_model
from bayesarm.model.posterior import Posterior
from bayesarm.model.registry import model_for, settings_of_kind

__all__ = [
    "KINEMATIC_DEFAULTS",
    "Prior",
    "block_correlation",
    "lambda_prior",
    "make_prior",
    "prior_for",
    "prior_settings_keys",
    "unused_settings",
]

#: Settings of the deviations' prior and their defaults (eq. (31)), and the per-group sds of a
#: URDF arm's deviations (:meth:`bayesarm.arms.urdf.UrdfArm.prior_group`; unset: length_sd_mm for
#: those in m, angle_sd_rad for those in rad).
KINEMATIC_DEFAULTS = {
    "length_sd_mm": 1.0,
    "angle_sd_rad": 0.00314,
    "rho": 0.0,
    "sd": None,
    "xyz_sd_mm": None,
    "rpy_sd_mrad": None,
    "offset_sd_mrad": None,
    "offset_sd_mm": None,
    "tool_sd_mm": None,
}
#: Each group sd setting's unit, as the factor to m or rad.
GROUP_SDS = {
    "xyz_sd_mm": 1e-3,
    "rpy_sd_mrad": 1e-3,
    "offset_sd_mrad": 1e-3,
    "offset_sd_mm": 1e-3,
    "tool_sd_mm": 1e-3,
}


@dataclasses.dataclass(frozen=True, eq=False)
class Prior:
    """A multivariate normal prior over ``names`` (eq. (13)); equal and hashable by value.

    Attributes
    ----------
    names : tuple of str
    mean : (p,) float64
    cov : (p, p) float64, symmetric positive definite
    layout : Layout
        The parameter blocks (one flat block when built by hand).
    """

    names: tuple[str, ...]
    mean: np.ndarray
    cov: np.ndarray
    layout: Layout | None = None

    def __post_init__(self):
        mean = as_float64(self.mean, "prior mean")
        cov = as_float64(self.cov, "prior covariance")
        names = label_list(self.names, "prior: names")
        p = len(names)
        if mean.shape != (p,) or cov.shape != (p, p):
            raise DataError(f"prior: mean must be ({p},) and cov ({p}, {p}) for names {names}")
        if not np.allclose(cov, cov.T, rtol=1e-12, atol=0.0):
            raise DataError("prior: covariance is not symmetric")
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise DataError(
                "prior: covariance is not positive definite (check rho and sds)"
            ) from None
        layout = Layout.flat(names) if self.layout is None else self.layout
        if layout.names != names:
            raise DataError(f"prior: layout {layout.names} does not match names {names}")
        for arr in (mean, cov):
            arr.setflags(write=False)
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "layout", layout)

    def _key(self):
        return (self.names, self.mean.tobytes(), self.cov.tobytes(), self.layout)

    def __eq__(self, other):
        return isinstance(other, Prior) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))

    @property
    def precision(self) -> np.ndarray:
        return np.linalg.inv(self.cov)

    def to_posterior(self) -> Posterior:
        """The prior as a result object, so bounds and reports treat it like any engine's."""
        return Posterior(
            names=self.names, mean=self.mean, cov=self.cov, engine="prior", layout=self.layout
        )


def block_correlation(blocks, rho: float) -> np.ndarray:
    """Correlation matrix with ``rho`` between parameters of the same block, 0 across blocks.

    ``blocks`` labels every parameter (e.g. ``"length"``, ``"angle"``, ``"lambda"``); a block of
    one parameter has no partner. ``rho = 0`` is eq. (12), the identity.
    """
    if isinstance(blocks, str) or np.ndim(blocks) != 1:
        raise DataError(
            f"block_correlation: blocks must be one label per parameter, got {blocks!r}"
        )
    blocks = np.asarray(blocks)
    between(rho, "prior correlation rho", -1.0, 1.0)
    same = blocks[:, None] == blocks[None, :]
    corr = np.where(same, rho, 0.0)
    np.fill_diagonal(corr, 1.0)
    return corr


def prior_settings_keys(model: Model) -> tuple[str, ...]:
    """Every setting :func:`make_prior` takes for this model."""
    keys = list(KINEMATIC_DEFAULTS)
    for term in model.terms:
        keys += [k for k in term.prior_defaults if k not in keys]
    return tuple(keys)


def unused_settings(model: Model, settings) -> list[str]:
    """Settings of ``settings`` that another error model of the model's kinds takes but this
    model does not (e.g. ``sigma_mm`` under the seating model): a dataset declares the prior of
    its usual error model, and these do not apply when it is calibrated under another."""
    own = set(prior_settings_keys(model))
    other = set().union(*(settings_of_kind(key) for key in model.keys))
    return sorted(k for k in settings if k in other - own)


def _positive(label: str, value) -> float:
    return positive(value, f"prior {label}")


def _any_group(arm) -> set:
    return {arm.prior_group(n) for n in arm.parameter_names()}


def make_prior(model: Model, **settings) -> Prior:
    """The prior of sec. 4.1 over a model's blocks (see the module docstring).

    Parameters
    ----------
    model : Model
    **settings
        ``length_sd_mm``, ``angle_sd_rad`` (defaults eq. (31): 1 mm and half the encoder
        resolution, 0.00314 rad), ``rho`` (Table V: 0, 0.2, 0.5), ``sd`` (``{name: sd}`` in m or
        rad), and each kind's own (:attr:`Term.prior_defaults`): ``sigma_mm`` (Table VI: 2, 4,
        6), ``sigma_halfrange_mm``, ``sigma_points_mm``, ``sigma_points_halfrange_mm``,
        ``base_rotation_sd_rad``, ``base_translation_sd_m``. An unknown setting is an error.
    """
    if not isinstance(model, Model):
        raise DataError(f"make_prior takes a bayesarm Model, got {type(model).__name__}")
    known = prior_settings_keys(model)
    unknown = sorted(k for k in settings if k not in known and k != "base_mean")
    if unknown:
        raise DataError(
            f"prior setting(s) {', '.join(unknown)} do not apply to this model "
            f"(kinds {', '.join(model.keys)}); expected some of {', '.join(known)}"
        )
    values = {**KINEMATIC_DEFAULTS, **{k: v for k, v in settings.items() if v is not None}}
    for term in model.terms:
        values = {**term.prior_defaults, **values}
    arm, layout = model.arm, model.layout
    length_sd = _positive("length_sd_mm", values["length_sd_mm"]) * 1e-3
    angle_sd = _positive("angle_sd_rad", values["angle_sd_rad"])
    is_length = arm.is_length()
    dev_sd = np.where(is_length, length_sd, angle_sd)
    groups = [arm.prior_group(n) for n in arm.free]
    for key, factor in GROUP_SDS.items():
        if values[key] is None:
            continue
        if key not in groups and key not in _any_group(arm):
            raise DataError(f"prior setting {key} does not apply to this arm ({arm.name})")
        sd = _positive(key, values[key]) * factor
        dev_sd = np.where([g == key for g in groups], sd, dev_sd)
    if values["sd"] is not None and not isinstance(values["sd"], Mapping):
        raise DataError(f"prior sd must be a table {{name: sd}} (m, rad), got {values['sd']!r}")
    for name, value in (values["sd"] or {}).items():
        if name not in arm.free:
            raise DataError(f"prior sd given for {name!r}, which is not a free parameter")
        dev_sd[arm.free.index(name)] = _positive(f"sd of {name}", value)
    means = {"deviation": np.zeros(arm.num_free)}
    sds = {"deviation": dev_sd}
    for term in model.terms:
        for block, (mean, sd) in term.kind.placement_prior(arm, values).items():
            means[block], sds[block] = mean, sd
        means[term.noise], sds[term.noise] = term.noise_prior(values)
    mean, sd = layout.join(means), layout.join(sds)
    # rho within the length and within the angle deviations; every other parameter alone.
    labels = np.array([f"#{n}" for n in layout.names], dtype=object)
    labels[layout.slice("deviation")] = np.where(is_length, "length", "angle")
    corr = block_correlation(labels, values["rho"])
    with np.errstate(over="ignore", invalid="ignore"):
        cov = corr * np.outer(sd, sd)
    if not np.all(np.isfinite(cov)):
        raise DataError(
            f"prior sds up to {sd.max():.3g} (m, rad) are too large: their squares overflow"
        )
    return Prior(names=layout.names, mean=mean, cov=cov, layout=layout)


def prior_for(dataset, model: Model | None = None, **overrides) -> Prior:
    """The prior declared with the dataset (its ``[prior]`` settings), with keyword overrides
    (None = keep), over ``model`` (the dataset's, :func:`bayesarm.model.registry.model_for`, by
    default)."""
    from bayesarm.measurements.dataset import Dataset

    expect(dataset, Dataset, "prior_for: dataset", "bayesarm.load_dataset(path)")
    model = model_for(dataset) if model is None else check_model(model, "prior_for")
    settings = dict(dataset.prior_settings)
    for key in unused_settings(model, settings):
        del settings[key]
    if settings.get("sd"):  # free = "auto" may hold some at nominal: their sds do not apply
        settings["sd"] = {n: v for n, v in settings["sd"].items() if n in model.arm.free}
    settings.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return make_prior(model, **settings)
    except DataError as err:
        raise DataError(f"{dataset.source}: {err}") from None
