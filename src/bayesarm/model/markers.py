"""Several markers on the arm's end: a rigid body of markers tracked by motion capture.

A motion-capture system tracks a rigid body of markers fixed to the arm's last link; each
measured position is of one marker. The first marker (the reference: the first one the data
name, or ``[markers] reference``) is the arm's tool point, with whatever tool deviations the arm
frees; every other marker ``k`` sits at its own unknown point in the tip link, an offset ``m_k``
from the reference::

    y = R(omega) p(phi, q; tool + m_k) + t + e,        m_k ~ N(0, marker_sd^2 I3)

(``p(phi, q; c)``: the arm's probe with ``c`` the point in the tip link; the probe is affine in
it). The offsets are a placement block (``markers``, ``x@B``, ``y@B``, ...: m), known from the data
alone: every posture sees every marker, so a few postures fix them, and a body of three markers
or more also tells the tip link's orientation. The prior sd is ``[prior] marker_sd_mm``
(default 200 mm: a marker anywhere on a hand-sized body).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import jax.numpy as jnp
import numpy as np

from bayesarm.errors import distinct_names, positive
from bayesarm.model.layout import Block

__all__ = ["MARKERS", "PRIOR_DEFAULTS", "Markers", "markers_for"]

#: Block name of the marker offsets.
MARKERS = "markers"
#: The prior sd of each offset coordinate (mm).
PRIOR_DEFAULTS = MappingProxyType({"marker_sd_mm": 200.0})


@dataclasses.dataclass(frozen=True)
class Markers:
    """The markers of a dataset, the reference first; equal and hashable by value.

    Parameters
    ----------
    names : tuple of str
        The markers, in the order the data's ``marker`` indices use; ``names[0]`` is the
        reference: the arm's tool point.
    """

    names: tuple[str, ...]

    def __post_init__(self):
        object.__setattr__(self, "names", distinct_names(self.names, "marker"))

    @property
    def reference(self) -> str:
        return self.names[0]

    def block(self) -> Block:
        """``markers``: x, y, z of every marker but the reference (``x@B``, ...), m."""
        names = tuple(f"{c}@{m}" for m in self.names[1:] for c in "xyz")
        return Block(MARKERS, names, "placement", ("m",) * len(names))

    def prior(self, settings: Mapping) -> dict:
        """``{markers: (mean, sd)}``: zero-mean offsets, ``marker_sd_mm`` each."""
        sd = positive(settings["marker_sd_mm"], "prior marker_sd_mm") * 1e-3
        size = 3 * (len(self.names) - 1)
        return {MARKERS: (np.zeros(size), np.full(size, sd))}

    def offsets(self, params: Mapping, marker):
        """(n, 3) offset of each measurement's marker from the reference (JAX; ``marker`` the
        data's indices): zero for the reference."""
        table = params[MARKERS].reshape(len(self.names) - 1, 3)
        return jnp.concatenate([jnp.zeros((1, 3), table.dtype), table])[marker]

    def describe(self, mean, sd, tool=None) -> dict:
        """Every marker's offset from the reference in the tip link, with sds (mm); with
        ``tool`` (the calibrated arm's tool point, m), every marker's point in the tip link."""
        mean, sd = np.asarray(mean).reshape(-1, 3), np.asarray(sd).reshape(-1, 3)
        others = self.names[1:]
        out = {
            "description": (
                f"Each marker's offset in the tip link from the reference marker "
                f"{self.reference!r} (the arm's tool point), and its point there, mm"
            ),
            "reference": self.reference,
            "offset_mm": {m: (mean[k] * 1e3).tolist() for k, m in enumerate(others)},
            "sd_mm": {m: (sd[k] * 1e3).tolist() for k, m in enumerate(others)},
        }
        if tool is not None:
            at = np.asarray(tool) + np.concatenate([np.zeros((1, 3)), mean])
            out["point_mm"] = {m: (at[k] * 1e3).tolist() for k, m in enumerate(self.names)}
        return out


def markers_for(names: Sequence[str]) -> Markers | None:
    """The marker model of data with these marker names, or None for one marker (the tool)."""
    return Markers(tuple(names)) if len(names) >= 2 else None
