"""A term of a model's log-likelihood: a kind of measurement composed with a noise model.

``Term(Lengths())`` is the paper's model (independent errors, :class:`~bayesarm.model.noise.Iid`);
``Term(Lengths(), Seating(floor_mm=0.005))`` the same lengths under per-seating errors. Any noise
model that :meth:`~bayesarm.model.noise.NoiseModel.fits` a kind combines with it; neither knows
the other's class. The :class:`~bayesarm.model.model.Model` sums its terms, and engines see
only the model.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from bayesarm.arms.serial import SerialArm
from bayesarm.errors import DataError
from bayesarm.model.kind import Kind
from bayesarm.model.layout import Block
from bayesarm.model.noise import Iid, NoiseModel

__all__ = ["Term"]


@dataclasses.dataclass(frozen=True)
class Term:
    """One kind of measurement and the noise model of its values. Equal (and hashable) by
    value: compiled functions are cached by it.

    Parameters
    ----------
    kind : Kind
        What is measured (:class:`~bayesarm.model.lengths.Lengths`,
        :class:`~bayesarm.model.points.Points`).
    noise_model : NoiseModel
        How its values scatter (default :class:`~bayesarm.model.noise.Iid`).
    """

    kind: Kind
    noise_model: NoiseModel = dataclasses.field(default_factory=Iid)

    def __post_init__(self):
        if not isinstance(self.kind, Kind):
            raise DataError(f"term: kind must be a bayesarm Kind, got {type(self.kind).__name__}")
        if not isinstance(self.noise_model, NoiseModel):
            raise DataError(
                f"term: noise_model must be a bayesarm NoiseModel, got "
                f"{type(self.noise_model).__name__}"
            )
        if not self.noise_model.fits(self.kind):
            raise DataError(
                f"the {self.noise_model.name} error model does not apply to {self.kind.key}"
            )

    # --- names (what is the kind's alone: ``term.kind``) --------------------------------------

    @property
    def key(self) -> str:
        return self.kind.key

    @property
    def noise(self) -> str:
        """Name of the noise block."""
        return self.kind.noise

    @property
    def error_model(self) -> str:
        return self.noise_model.name

    @property
    def prior_defaults(self) -> dict[str, float]:
        """Its prior settings and their defaults: the noise model's (central values, then
        half-ranges), then the kind's placements'."""
        return {**self.noise_model.prior_defaults(self.kind), **self.kind.placement_defaults}

    def noise_block(self) -> Block:
        return self.noise_model.block(self.kind)

    def lower_bounds(self) -> tuple[float, ...]:
        return self.noise_model.lower_bounds(self.kind)

    def prepare(self, data):
        """``data`` with what the noise model precomputes from the design attached (NumPy)."""
        return self.noise_model.prepare(self.kind, data)

    def predict(self, arm: SerialArm, params: dict, data) -> tuple:
        return self.kind.predict(arm, params, data)

    def residuals(self, arm: SerialArm, params: dict, data) -> tuple:
        return self.kind.residuals(arm, params, data)

    # --- what the noise model says -----------------------------------------------------------

    @property
    def closed_form_profile(self) -> bool:
        return self.noise_model.closed_form_profile

    @property
    def independent(self) -> bool:
        """Whether every value's error is independent of the others'."""
        return self.noise_model.independent

    def noise_prior(self, settings: Mapping):
        return self.noise_model.prior(self.kind, settings)

    def pointwise_log_likelihood(self, arm: SerialArm, params: dict, data, normalisation: str):
        return self.noise_model.pointwise_log_likelihood(
            self.kind, self.residuals(arm, params, data), params[self.noise], data, normalisation
        )

    def whiten(self, residuals: tuple, params: dict, data) -> tuple:
        """Residual-shaped values mapped linearly so that, at ``params``' noise levels, the
        residuals less the errors' mean are independent standard normal."""
        return self.noise_model.whiten(self.kind, residuals, params[self.noise], data)

    def whitening(self, params: dict, data, residuals: tuple | None = None):
        """``(mean, whitener)`` of the errors at ``params``' noise levels: what
        :meth:`whitened_residuals` needs, computed once for many evaluations at fixed noise.
        ``residuals`` (at a least-squares start, the mean not taken off): what a noise model
        that reweighs measurements by their residuals weighs them by."""
        noise = params[self.noise]
        mean = self.noise_mean(params, data)
        if residuals is not None and mean is not None:
            residuals = tuple(r - m for r, m in zip(residuals, mean, strict=True))
        return mean, self.noise_model.whitener(self.kind, noise, data, residuals)

    def noise_mean(self, params: dict, data) -> tuple | None:
        """The errors' mean per component, or None where it is zero."""
        return self.noise_model.mean(self.kind, params[self.noise], data)

    def whitened_residuals(self, arm: SerialArm, params: dict, data, whitening=None) -> tuple:
        """Residuals less the errors' mean, whitened: their sum of squares is ``-2 x`` the
        log-likelihood's data part with the noise levels held, so least squares on them is
        the MLE given the noise. ``whitening``: a :meth:`whitening` computed before (its noise
        levels then replace ``params``')."""
        mean, whitener = self.whitening(params, data) if whitening is None else whitening
        residuals = self.residuals(arm, params, data)
        if mean is not None:
            residuals = tuple(r - m for r, m in zip(residuals, mean, strict=True))
        return self.noise_model.whiten_with(self.kind, whitener, residuals, data)

    def profile_noise(self, arm: SerialArm, params: dict, data, normalisation: str):
        """The noise block maximising the likelihood given the other parameters, (k,)."""
        return self.noise_model.profile(
            self.kind, self.residuals(arm, params, data), data, normalisation
        )

    def noise_sd(self, params: dict, data) -> tuple:
        return self.noise_model.sd(self.kind, params[self.noise], data)

    def noise_covariance(self, params: dict, data):
        return self.noise_model.covariance(self.kind, params[self.noise], data)

    def simulate(self, rng_key, arm: SerialArm, params: dict, data):
        """``data`` with observed values drawn from this term's model at ``params``."""
        predicted = self.predict(arm, params, data)
        values = self.noise_model.simulate(rng_key, self.kind, predicted, params[self.noise], data)
        return self.kind.with_observed(data, values)

    def pointwise_units(self, data) -> tuple[str, list[str]] | None:
        return self.noise_model.pointwise_units(self.kind, data)

    def loo_groups(self, data) -> list[str]:
        """The group of every unit of :meth:`pointwise_log_likelihood`, left out together in
        PSIS-LOO: the kind's groups where the units are its values or its measurements (the
        kind's own dimension), else the units (a configuration)."""
        units = self.pointwise_units(data)
        if units is None or units[0] == self.kind.dim:
            return self.kind.groups(data)
        return units[1]

    def describe_noise(self, values) -> dict[str, float]:
        return self.noise_model.describe_levels(values)

    def describe(self) -> dict[str, Any]:
        return {
            "noise": self.noise,
            "quantity": self.kind.quantity,
            "components": self.kind.components,
            "error_model": self.error_model,
            **self.noise_model.options(),
        }
