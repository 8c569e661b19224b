"""The measurements a heavy-tailed error model weighs as outliers, named for the user to check.

Under a scale mixture (:class:`~bayesarm.model.student.StudentT`) every measurement has a weight
given its residual (:meth:`~bayesarm.model.noise.NoiseModel.weights`): near 1 for an error of the
scale's size, small for one far beyond it. A measurement is listed as an outlier where its
residual lies beyond the :data:`QUANTILE` radius of a normal of the model's scale (``|e|^2 /
s^2`` above the chi-square quantile of its ``d`` components): a normal error would put 0.1 % of
the measurements there by chance. The fit has already down-weighed them; the list says which
readings (a mis-seated probe, a beam that clipped an edge) to look at.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import scipy.stats

from bayesarm.model.model import Model

__all__ = ["QUANTILE", "Outliers", "outliers"]

#: The normal's quantile beyond which a residual is an outlier.
QUANTILE = 0.999


@dataclasses.dataclass(frozen=True)
class Outliers:
    """One kind's measurements, the outliers among them first: ``ids``, ``weights`` and
    ``errors`` (the norm of each residual, m) of every measurement; ``radius``: the
    :data:`QUANTILE` radius of the scale's normal (m), beyond which a measurement is an outlier
    (:attr:`found`: their positions, largest error first)."""

    ids: tuple[str, ...]
    weights: np.ndarray
    errors: np.ndarray
    radius: float

    @property
    def num(self) -> int:
        return len(self.ids)

    @property
    def found(self) -> np.ndarray:
        hit = np.flatnonzero(self.errors > self.radius)
        return hit[np.argsort(-self.errors[hit])]

    def subset(self, index) -> Outliers:
        """The measurements at ``index`` (e.g. one split's, :meth:`Dataset.split_index`)."""
        index = np.asarray(index, dtype=int)
        return Outliers(
            tuple(self.ids[i] for i in index), self.weights[index], self.errors[index], self.radius
        )

    def as_dict(self) -> dict:
        return {
            "num": self.num,
            "radius_mm": self.radius * 1e3,
            "outliers": [
                {
                    "id": self.ids[i],
                    "weight": float(self.weights[i]),
                    "error_mm": float(self.errors[i]) * 1e3,
                }
                for i in self.found
            ],
        }


def outliers(model: Model, x, data) -> dict[str, Outliers]:
    """``{kind: Outliers}`` of the measurements ``data`` (a model's data) at the parameters ``x``,
    for every kind whose noise model weighs measurements (:meth:`NoiseModel.weights`; its first
    noise level the log of the scale)."""
    data = model.check_data(data)
    params = model.split(jnp.asarray(x))
    out = {}
    for term in model.terms:
        d = data[term.key]
        residuals = term.residuals(model.arm, params, d)
        weights = term.noise_model.weights(term.kind, residuals, params[term.noise], d)
        if weights is None:
            continue
        scale = float(np.exp(params[term.noise][0]))
        radius = scale * float(np.sqrt(scipy.stats.chi2.ppf(QUANTILE, len(residuals))))
        errors = np.sqrt(sum(np.asarray(r) ** 2 for r in residuals))
        out[term.key] = Outliers(tuple(term.kind.ids(d)), np.asarray(weights), errors, radius)
    return out
