"""Certified holes: each hole's true position off its certificate by an error of its own.

An artifact's hole positions come from a certificate (a CMM measurement) with an uncertainty of
its own: the true centre of hole ``h`` is its certified one plus ``delta_h ~ N(0, sigma_c^2
I3)`` (the artifact's frame), the same error in every configuration the artifact is placed in.
A length's true value is then ``|d_ab + delta_a - delta_b|`` (``d_ab`` the certified hole-to-hole
vector), not the certified ``|d_ab|``: every configuration's lengths share the holes' errors,
which independent or per-seating errors cannot express. The errors are random effects of the
lengths (block ``holes``: ``hole<h>.x``, ``.y``, ``.z``, m), with the certificate's sd as their
prior (``[errors] certificate_sd_mm``): FSBM expands at their mode given that prior and NUTS
samples them, so they are integrated out exactly, under any noise model of the lengths.
Rigid motions of the whole artifact change no length: the prior alone fixes those directions.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from bayesarm.errors import positive
from bayesarm.model.layout import Block

__all__ = ["BLOCK", "HoleErrors", "check_certificate_sd"]

#: The block of the holes' errors.
BLOCK = "holes"


def check_certificate_sd(value, where: str = "") -> float:
    """The certificate's sd (mm), a positive number, else a DataError naming the key."""
    what = "[errors] certificate_sd_mm (the sd of a certified hole coordinate, mm)"
    return positive(value, f"{where}: {what}" if where else what)


@dataclasses.dataclass(frozen=True)
class HoleErrors:
    """The artifact's holes (their labels, sorted) and the sd of their certificate (mm, per
    coordinate)."""

    holes: tuple[int, ...]
    certificate_sd_mm: float

    def __post_init__(self):
        object.__setattr__(self, "certificate_sd_mm", check_certificate_sd(self.certificate_sd_mm))
        object.__setattr__(self, "holes", tuple(sorted(int(h) for h in self.holes)))

    def block(self) -> Block:
        names = tuple(f"hole{h}.{c}" for h in self.holes for c in "xyz")
        return Block(BLOCK, names, "random", ("m",) * len(names))

    def prior(self) -> dict:
        n = 3 * len(self.holes)
        return {BLOCK: (np.zeros(n), np.full(n, self.certificate_sd_mm * 1e-3))}

    def length_error(self, errors, data):
        """``|d_ab + delta_a - delta_b| - |d_ab|`` of every length (m): what the true length
        exceeds the certified one by, ``errors`` the block's values (3 per hole)."""
        delta = jnp.reshape(errors, (-1, 3))
        holes = jnp.asarray(np.asarray(self.holes))
        a = jnp.searchsorted(holes, jnp.asarray(data.hole_a))
        b = jnp.searchsorted(holes, jnp.asarray(data.hole_b))
        d = data.length[:, None] * data.direction
        return jnp.linalg.norm(d + delta[a] - delta[b], axis=-1) - data.length
