"""Artifact lengths: the paper's measurement (eqs. (5)-(10)).

A measured length's mean is ``l_ab(phi)``, the distance between the probe positions at the two
readings given the deviations ``phi``; in the paper its error is normal with sd ``exp(lambda)``,
independently across lengths (eqs. (9)-(10), (A1)-(A3): the :class:`~bayesarm.model.noise.Iid`
noise model), or per seating (:class:`~bayesarm.model.seating.Seating`). Lengths do not see
where the arm stands: they read the deviations only, and, where the artifact's certificate has
an uncertainty (``[errors] certificate_sd_mm``), the holes' errors (:mod:`bayesarm.model.holes`).
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.arms.serial import SerialArm, check_deviation
from bayesarm.errors import DataError, expect
from bayesarm.measurements.data import LengthData
from bayesarm.model.holes import BLOCK as HOLES
from bayesarm.model.holes import HoleErrors
from bayesarm.model.kind import Kind

__all__ = ["Lengths", "length_residuals", "predicted_lengths"]


def _distances(arm: SerialArm, deviation, data: LengthData):
    xa, ya, za = arm.probe(deviation, data.angles_a, data.cos_a, data.sin_a)
    xb, yb, zb = arm.probe(deviation, data.angles_b, data.cos_b, data.sin_b)
    return jnp.sqrt((xa - xb) ** 2 + (ya - yb) ** 2 + (za - zb) ** 2)


@dataclasses.dataclass(frozen=True)
class Lengths(Kind):
    """Lengths between probe positions, compared with the artifact's (m); noise ``lambda``.
    ``holes``: the certified holes' errors as random effects (None: the certificate exact)."""

    holes: HoleErrors | None = None

    def __post_init__(self):
        if self.holes is not None:
            expect(
                self.holes, HoleErrors, "Lengths: holes", "HoleErrors(certificate_sd_mm) or None"
            )

    key = "lengths"
    noise = "lambda"
    quantity = "length"
    dim = "length"
    group_name = "configuration"
    data_type = LengthData
    noise_defaults = MappingProxyType({"sigma_mm": 4.0, "sigma_halfrange_mm": 1.5})

    def placement_blocks(self, arm):
        return () if self.holes is None else (self.holes.block(),)

    def placement_prior(self, arm, settings):
        return {} if self.holes is None else self.holes.prior()

    def predict_values(self, arm, params, data):
        """The arm's distances; with hole errors, less what the true length exceeds the
        certified one by (the residual is then the true length less the arm's)."""
        distances = _distances(arm, params["deviation"], data)
        if self.holes is not None:
            distances = distances - self.holes.length_error(params[HOLES], data)
        return (distances,)

    def observed(self, data):
        return (data.length,)

    def with_observed(self, data, values):
        return data._replace(length=values[0])

    def num_measurements(self, data):
        return data.num_lengths

    def check(self, arm, data):
        if not isinstance(data, LengthData):
            raise DataError(f"lengths: expected LengthData, got {type(data).__name__}")
        if data.num_lengths == 0:
            raise DataError("no length measurements")
        if data.num_joints != arm.num_joints:
            raise DataError(f"readings have {data.num_joints} joints, the arm {arm.num_joints}")
        if self.holes is not None:
            unknown = sorted(set(np.r_[data.hole_a, data.hole_b].tolist()) - set(self.holes.holes))
            if unknown:
                raise DataError(f"lengths: holes {unknown} are not the certified holes")

    def sort_key(self, data):
        return np.asarray(data.length)

    def labels(self, data):
        return {"configuration": data.config, "hole_a": data.hole_a, "hole_b": data.hole_b}

    def label(self, labels):
        return f"c{labels['configuration']}:{labels['hole_a']}-{labels['hole_b']}"

    def readings(self, data):
        return np.r_[np.asarray(data.angles_a), np.asarray(data.angles_b)]

    def groups(self, data):
        """A configuration is measured whole (one plate pose, every hole in it), and its lengths
        are left out together (they share its seatings)."""
        return [f"c{c}" for c in np.asarray(data.config).tolist()]


_KIND = Lengths()


def predicted_lengths(deviation, arm: SerialArm, data: LengthData):
    """Distances between the probe positions of each pair, eq. (5)/(9); shape (m,), in m.

    Differentiable in ``deviation`` to any order (not in ``data``), through its forward-mode
    Jacobian (:mod:`bayesarm.model.kind`).
    """
    if not isinstance(deviation, jax.core.Tracer):
        deviation = check_deviation(arm, deviation, "predicted_lengths")
        expect(data, LengthData, "predicted_lengths: data", "dataset.lengths(split)")
    return _KIND.predict(arm, {"deviation": jnp.asarray(deviation)}, data)[0]


def length_residuals(deviation, arm: SerialArm, data: LengthData):
    """Length errors ``Y = L - l(phi)``, eq. (6); shape (m,), in m."""
    expect(data, LengthData, "length_residuals: data", "dataset.lengths(split)")
    return data.length - predicted_lengths(deviation, arm, data)
