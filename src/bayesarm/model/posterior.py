"""The one result type every engine returns: a belief over the parameters and how it was made."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np

from bayesarm.errors import DataError, label_list, typed_fields
from bayesarm.model.layout import Layout

__all__ = ["Posterior"]


def _real_array(value, what: str) -> np.ndarray:
    """A belief's array as a new float64 array (non-finite values kept: a failed fit's NaN
    is reported by its engine), else a DataError naming it."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(
            f"Posterior: {what} must be an array of numbers, got {value!r:.80}"
        ) from None
    return arr


@dataclasses.dataclass(frozen=True, eq=False)
class Posterior:
    """Mean and/or covariance and/or draws over named parameters, with diagnostics.

    A point estimate (regression, MLE without curvature) has ``cov=None`` and ``draws=None``; a
    second-moment posterior (FSBM, the prior) has ``cov``; a sampler has ``draws``. Bounds,
    comparison and reports use whatever is there and never ask which engine made it.

    Attributes
    ----------
    names : tuple of str
        Parameter names, in the order of ``mean``, ``cov`` and the draws' last axis.
    mean : (p,) float64
    cov : (p, p) float64 or None
    draws : (num_chains, num_draws, p) float64 or None
    engine : str
        ``"prior"``, ``"regression"``, ``"mle"``, ``"fsbm"``, ...
    normalisation : str or None
        The likelihood normalisation used, where one was.
    converged : bool
        False is never silently returned by bayesarm's engines (they raise); it exists for
        results built by hand or loaded from files.
    diagnostics : mapping
        Engine-specific facts: iterations, gradient norm, eigenvalues, solver message, seconds.
    layout : Layout
        The parameter blocks (``deviation``, ``lambda``, ``base``, ...); one flat block when
        built by hand. Parameters are read by name: :meth:`value`, :meth:`marginal`,
        :attr:`deviation` (the ``deviation`` block).
    """

    names: tuple[str, ...]
    mean: np.ndarray
    cov: np.ndarray | None = None
    draws: np.ndarray | None = None
    engine: str = "unknown"
    normalisation: str | None = None
    converged: bool = True
    diagnostics: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    layout: Layout | None = None

    def __post_init__(self):
        names = label_list(self.names, "Posterior: names")
        p = len(names)
        layout = Layout.flat(names) if self.layout is None else self.layout
        if layout.names != names:
            raise DataError(f"layout {layout.names} does not match names {names}")
        object.__setattr__(self, "layout", layout)
        mean = _real_array(self.mean, "mean")
        if mean.shape != (p,):
            raise DataError(f"Posterior: mean has shape {mean.shape}, expected ({p},)")
        mean.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "mean", mean)
        if self.cov is not None:
            cov = _real_array(self.cov, "cov")
            if cov.shape != (p, p):
                raise DataError(f"Posterior: cov has shape {cov.shape}, expected ({p}, {p})")
            cov.setflags(write=False)
            object.__setattr__(self, "cov", cov)
        if self.draws is not None:
            draws = _real_array(self.draws, "draws")
            if draws.ndim != 3 or draws.shape[-1] != p:
                raise DataError(
                    f"Posterior: draws has shape {draws.shape}, expected (chains, draws, {p})"
                )
            draws.setflags(write=False)
            object.__setattr__(self, "draws", draws)
        if not isinstance(self.diagnostics, Mapping):
            raise DataError(
                f"Posterior: diagnostics must be a mapping, got {self.diagnostics!r:.80}"
            )
        object.__setattr__(self, "diagnostics", MappingProxyType(dict(self.diagnostics)))
        typed_fields(self)

    def value(self, name: str) -> float:
        """The mean of one parameter, by name."""
        if name not in self.names:
            raise DataError(f"{self.engine} result has no parameter {name!r}; it has {self.names}")
        return float(self.mean[self.layout.indices([name])[0]])

    def block(self, name: str) -> Posterior:
        """The belief over one parameter block (e.g. ``"deviation"``, ``"base"``)."""
        if name not in self.layout:
            blocks = [b.name for b in self.layout.blocks]
            raise DataError(f"{self.engine} result has no parameter block {name!r} ({blocks})")
        return self.marginal(self.layout.block(name).names)

    @property
    def num_kinematic(self) -> int:
        """Number of kinematic deviations (the ``deviation`` block)."""
        return len(self.block("deviation").names)

    @property
    def deviation(self) -> np.ndarray:
        """Mean kinematic deviations (m, rad): the ``deviation`` block."""
        return self.block("deviation").mean

    @property
    def lam(self) -> float:
        """Mean of ``lambda``, the log sd of a length (log m)."""
        return self.value("lambda")

    @property
    def covariance(self) -> np.ndarray | None:
        """The covariance: ``cov`` if given, else that of the draws (ddof 1), else None."""
        if self.cov is not None:
            return self.cov
        if self.draws is not None:
            return np.cov(self.draws.reshape(-1, len(self.names)), rowvar=False)
        return None

    @property
    def sd(self) -> np.ndarray | None:
        cov = self.covariance
        return None if cov is None else np.sqrt(np.diag(cov))

    @property
    def corr(self) -> np.ndarray | None:
        cov = self.covariance
        if cov is None:
            return None
        sd = np.sqrt(np.diag(cov))
        return cov / np.outer(sd, sd)

    def marginal(self, names) -> Posterior:
        """The belief over a subset of the parameters, in the order of ``names``."""
        names = label_list(names, "marginal: names")
        missing = [n for n in names if n not in self.names]
        if missing:
            raise DataError(
                f"{self.engine} result has no parameter(s) {missing}; it has {list(self.names)}"
            )
        idx = [self.names.index(n) for n in names]
        return Posterior(
            names=names,
            mean=self.mean[idx],
            cov=None if self.cov is None else self.cov[np.ix_(idx, idx)],
            draws=None if self.draws is None else self.draws[..., idx],
            engine=self.engine,
            normalisation=self.normalisation,
            converged=self.converged,
            diagnostics=self.diagnostics,
            layout=self.layout.subset(names),
        )

    def as_dict(self, values: np.ndarray) -> dict[str, float]:
        """``{name: value}`` for a vector in parameter order."""
        return {n: float(v) for n, v in zip(self.names, values, strict=True)}
