"""Named parameter blocks: how a model's parameter vector is laid out, addressed by name.

A model's parameters are blocks (the arm's free deviations, a base transform, one noise level per
kind of measurement, ...), ravelled in a fixed order into one float64 vector for the engines.
Every consumer addresses them by block or parameter name through a :class:`Layout`, never by
position: a new block changes positions, not code.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from bayesarm.errors import DataError, label_list, one_of

__all__ = ["KINDS", "Block", "Layout"]

#: Kinds of block. ``kinematic``: the arm's deviations (m, rad). ``placement``: where an
#: instrument's frame sits (a nuisance known only from the data, e.g. a tracker's base
#: transform). ``noise``: a log sd (log m). ``random``: random effects (a session's re-homed
#: joint zeros, :mod:`bayesarm.model.sessions`), known through their prior: a fit from data
#: alone holds them at their prior mean, since the data cannot tell them from the kinematic and
#: placement parameters they add to.
KINDS = ("kinematic", "placement", "noise", "random")
#: Units of parameters: lengths, angles, log sds, logs of fractions, and compliances (a joint's
#: give per unit load: :mod:`bayesarm.model.compliance`).
UNITS = ("m", "rad", "log m", "log", "rad/N m", "m/N")
_UNITS = UNITS


@dataclasses.dataclass(frozen=True)
class Block:
    """A named group of parameters of one kind, each with its unit (``"m"``, ``"rad"``, ``"log
    m"``, ``"log"``: the log of a fraction, e.g. of a length; ``"rad/N m"``, ``"m/N"``: a
    compliance)."""

    name: str
    names: tuple[str, ...]
    kind: str
    units: tuple[str, ...]

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise DataError(f"Block: name must be a non-empty string, got {self.name!r}")
        names = label_list(self.names, f"Block {self.name!r}: names")
        units = label_list(self.units, f"Block {self.name!r}: units")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "units", units)
        one_of(self.kind, KINDS, f"Block {self.name!r}: kind")
        if not names:
            raise DataError(f"Block {self.name!r}: names must name one parameter or more")
        if len(units) != len(names):
            raise DataError(
                f"Block {self.name!r}: {len(units)} units for {len(names)} names (one each)"
            )
        for unit in units:
            one_of(unit, _UNITS, f"Block {self.name!r}: units")


@dataclasses.dataclass(frozen=True)
class Layout:
    """The blocks of a parameter vector, in order; equal (and hashable) by value.

    ``split(x)`` gives ``{block name: x[block]}`` (works on JAX tracers: the slices are static),
    ``indices(names)`` the positions of parameters by name.
    """

    blocks: tuple[Block, ...]

    def __post_init__(self):
        if not isinstance(self.blocks, tuple | list) or not all(
            isinstance(b, Block) for b in self.blocks
        ):
            raise DataError(f"Layout: blocks must be a list of Block, got {self.blocks!r}")
        blocks = tuple(self.blocks)
        object.__setattr__(self, "blocks", blocks)
        block_names = [b.name for b in blocks]
        if len(set(block_names)) != len(block_names):
            raise DataError(f"parameter blocks named twice: {block_names}")
        names = [n for b in blocks for n in b.names]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise DataError(f"parameters named twice: {', '.join(dup)}")

    @classmethod
    def flat(cls, names: Sequence[str], units: Sequence[str] | None = None) -> Layout:
        """One block ``"parameters"`` of kind ``kinematic`` (for beliefs built by hand)."""
        names = tuple(names)
        return cls((Block("parameters", names, "kinematic", units or ("m",) * len(names)),))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for b in self.blocks for n in b.names)

    @property
    def units(self) -> tuple[str, ...]:
        return tuple(u for b in self.blocks for u in b.units)

    @property
    def size(self) -> int:
        return sum(len(b.names) for b in self.blocks)

    def __contains__(self, block_name: str) -> bool:
        return any(b.name == block_name for b in self.blocks)

    def block(self, name: str) -> Block:
        for b in self.blocks:
            if b.name == name:
                return b
        raise DataError(f"no parameter block {name!r}; blocks: {[b.name for b in self.blocks]}")

    def slice(self, name: str) -> slice:
        start = 0
        for b in self.blocks:
            if b.name == name:
                return slice(start, start + len(b.names))
            start += len(b.names)
        raise DataError(f"no parameter block {name!r}; blocks: {[b.name for b in self.blocks]}")

    def of_kind(self, *kinds: str) -> tuple[Block, ...]:
        return tuple(b for b in self.blocks if b.kind in kinds)

    def indices(self, names: Iterable[str]) -> np.ndarray:
        """Positions of ``names`` in the vector; a name that is not a parameter is an error."""
        names = tuple(names)
        own = self.names
        missing = [n for n in names if n not in own]
        if missing:
            raise DataError(f"no parameter(s) {missing}; parameters: {', '.join(own)}")
        return np.array([own.index(n) for n in names], dtype=int)

    def kind_indices(self, *kinds: str) -> np.ndarray:
        """Positions of every parameter in blocks of these kinds."""
        return self.indices(n for b in self.of_kind(*kinds) for n in b.names)

    def split(self, x) -> dict:
        """``{block name: x[slice]}`` for a vector ``x`` (NumPy or JAX) of this layout."""
        assert x.shape[-1] == self.size, (x.shape, self.size)
        return {b.name: x[..., self.slice(b.name)] for b in self.blocks}

    def join(self, values: Mapping[str, object], xp=np):
        """The vector of ``{block name: values}`` (every block given), in layout order."""
        return xp.concatenate([xp.atleast_1d(xp.asarray(values[b.name])) for b in self.blocks])

    def subset(self, names: Sequence[str]) -> Layout:
        """The layout of a subset of the parameters, in the order of ``names``: blocks keep their
        names, kinds and units, with only the parameters kept (a block split by the order of
        ``names`` is named ``block``, ``block:2``, ...)."""
        self.indices(names)
        where = {n: (b, i) for b in self.blocks for i, n in enumerate(b.names)}
        out: list[tuple[Block, list[str], list[str]]] = []
        for n in names:
            b, i = where[n]
            if out and out[-1][0] is b:
                out[-1][1].append(n)
                out[-1][2].append(b.units[i])
            else:
                out.append((b, [n], [b.units[i]]))
        seen: dict[str, int] = {}
        blocks = []
        for b, ns, us in out:
            seen[b.name] = seen.get(b.name, 0) + 1
            label = b.name if seen[b.name] == 1 else f"{b.name}:{seen[b.name]}"
            blocks.append(Block(label, tuple(ns), b.kind, tuple(us)))
        return Layout(tuple(blocks))
