"""A kind of measurement: what it predicts from which parameter blocks, its data, its labels.

A kind knows nothing of its errors: a noise model (:mod:`bayesarm.model.noise`) says how the
observed values scatter about the predicted ones, and a :class:`~bayesarm.model.term.Term`
composes the two. Kinds are the artifact lengths of the paper (:mod:`bayesarm.model.lengths`)
and points measured by an external instrument (:mod:`bayesarm.model.points`).

Predictions are differentiated by their forward-mode Jacobian (:func:`_predicted`, one pass with
as many tangents as parameters): reverse mode then only transposes it instead of running
backwards through the kinematics, and second derivatives (the FSBM Hessian) differentiate through
the Jacobian exactly. The programs that take many gradients and nothing else (NUTS, SVI,
Pathfinder) differentiate predictions that read many parameters by JAX's own reverse mode
instead (:data:`REVERSE_ABOVE`). Values are tuples of arrays, one per component (a length; x, y,
z of a point).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero

from bayesarm.arms.serial import SerialArm
from bayesarm.errors import refuse_interface
from bayesarm.model.layout import Block

__all__ = ["REVERSE_ABOVE", "Kind"]

#: Predictions that read more parameters than this are differentiated by JAX's own reverse mode
#: where the arm is compiled unrolled, i.e. in the programs that take many gradients (NUTS, SVI,
#: Pathfinder: :mod:`bayesarm.compilation`), instead of through their forward-mode Jacobian,
#: which costs one pass per parameter read. The reverse pass runs the joint loop rolled at every
#: size (``arm.rolled(every_size=True)``): unrolled, XLA fused the backward pass of a UR5e URDF
#: with an unknown tool point (27 parameters read) into kernels of 20 MB of LLVM IR and compiled
#: NUTS's program for over 10 minutes; rolled, it compiles in seconds and runs faster too.
#: Measured on the bundled datasets (benchmarks/bench_gradient_modes.py, docs/speed.md
#: "Gradients"). None: never.
#: Programs called a few times (least squares, Hessians: a rolled arm) keep the Jacobian, whose
#: one trace they share.
REVERSE_ABOVE: int | None = 20


def _split_theta(static, theta) -> dict:
    kind, arm = static
    out, start = {}, 0
    for name, size in kind.read_sizes(arm):
        out[name] = theta[start : start + size]
        start += size
    return out


@functools.partial(jax.jit, static_argnums=0)
def _predicted_values(static, theta, data):
    """Jitted on its own: traced once per kind, arm and shapes, and that trace reused by every
    program that predicts (the MLE's, the Hessian's, the bounds'...), not traced again in each."""
    kind, arm = static
    return tuple(kind.predict_values(arm, _split_theta(static, theta), data))


@functools.partial(jax.jit, static_argnums=0)
def _predicted_jacobian(static, theta, data):
    """The forward-mode Jacobian of :func:`_predicted_values` in ``theta``, jitted alike."""
    return jax.jacfwd(_predicted_values, argnums=1)(static, theta, data)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def _predicted(static, theta, data):
    """A kind's predicted values, differentiable in ``theta`` (the blocks it reads, ravelled)
    through their forward-mode Jacobian; not differentiable in ``data``."""
    return _predicted_values(static, theta, data)


def _predicted_jvp(static, primals, tangents):
    theta, data = primals
    t_theta, t_data = tangents
    if any(not isinstance(t, SymbolicZero) for t in jax.tree_util.tree_leaves(t_data)):
        raise NotImplementedError("predictions are differentiable in the parameters only")
    values = _predicted_values(static, theta, data)
    if isinstance(t_theta, SymbolicZero):
        return values, tuple(jnp.zeros_like(v) for v in values)
    jac = _predicted_jacobian(static, theta, data)
    return values, tuple(j @ t_theta for j in jac)


_predicted.defjvp(_predicted_jvp, symbolic_zeros=True)


class Kind:
    """What one kind of measurement predicts, and its data and labels. A subclass is a frozen
    dataclass (equal and hashable by value: compiled functions are cached by it), sets the class
    attributes and defines :meth:`predict_values`, :meth:`observed`, :meth:`with_observed`,
    :meth:`num_measurements` and :meth:`check`; placements (:meth:`placement_blocks`,
    :meth:`place`, :meth:`placement_prior`) where its instrument has a frame of its own.
    Parameters are passed as ``{block name: array}``.
    """

    def __new__(cls, *args, **kwargs):
        refuse_interface(cls, Kind, "use Lengths() or Points(), or subclass it (docs/models.md)")
        return super().__new__(cls)

    #: Key of the kind in a model's data and in reports ("lengths", "points").
    key: ClassVar[str]
    #: Name of its noise block (and of the block's first parameter, the log sd of one value).
    noise: ClassVar[str]
    #: What one value is, for labels ("length", "coordinate").
    quantity: ClassVar[str]
    #: Components of one measurement: ("",) for a scalar, ("x", "y", "z") for a point.
    components: ClassVar[tuple[str, ...]] = ("",)
    #: Name of the measurements' dimension in InferenceData files ("length", "point").
    dim: ClassVar[str]
    #: What a group of measurements taken together is, in words (a design's candidate).
    group_name: ClassVar[str]
    #: The data type (a pytree of arrays).
    data_type: ClassVar[type]
    #: Prior settings of independent errors of one sd, and their defaults: the central sd and
    #: its half-range (mm).
    noise_defaults: ClassVar[Mapping[str, float]]
    #: Prior settings of the placement blocks and their defaults.
    placement_defaults: ClassVar[Mapping[str, float]] = {}

    # --- what a kind defines -----------------------------------------------------------------

    def placement_blocks(self, arm: SerialArm) -> tuple[Block, ...]:
        """Blocks besides the deviations that its predictions read (e.g. a base transform)."""
        return ()

    def predict_values(self, arm: SerialArm, params: dict, data) -> tuple:
        """Predicted values, one array (num_measurements,) per component (JAX)."""
        raise NotImplementedError

    def observed(self, data) -> tuple:
        """Observed values, as :meth:`predict_values` (arrays per component)."""
        raise NotImplementedError

    def with_observed(self, data, values: tuple):
        """The same design with other observed values (simulation)."""
        raise NotImplementedError

    def num_measurements(self, data) -> int:
        raise NotImplementedError

    def check(self, arm: SerialArm, data) -> None:
        """Raise DataError if ``data`` cannot be this kind's data for ``arm``."""
        raise NotImplementedError

    def place(self, arm: SerialArm, data, deviation, near: dict) -> dict:
        """Initial values of the placement blocks for the arm with ``deviation`` (NumPy), the
        representation nearest ``near`` (prior means) where there are several; a kind that
        sees the tool point may return a ``deviation`` with it registered too."""
        return {}

    def placement_prior(self, arm: SerialArm, settings: dict) -> dict:
        """``{block: (mean, sd)}`` of the placement blocks from the prior settings."""
        return {}

    def sort_key(self, data) -> np.ndarray | None:
        """A value to order measurements by in figures (e.g. the artifact length), or None."""
        return None

    def labels(self, data) -> dict:
        """Identifying labels of each measurement, for reports."""
        return {}

    def label(self, labels: dict) -> str:
        """One measurement's name from its :meth:`labels` (a row of them)."""
        return ",".join(f"{k}={v}" for k, v in labels.items())

    def groups(self, data) -> list[str]:
        """The group every measurement belongs to: what is measured together (a design's
        candidate, :mod:`bayesarm.analysis.design`) and left out together in PSIS-LOO
        (:mod:`bayesarm.workflows.model_selection`); here each measurement alone."""
        return self.ids(data)

    def readings(self, data) -> np.ndarray:
        """Every joint reading the measurements were taken at, ``(num, joints)``."""
        raise NotImplementedError

    def from_readings(self, readings):
        """Data of this kind at new joint readings (``(n, joints)``, values unknown), for a
        design's sampled candidates; None where one reading is not one measurement."""
        return None

    # --- written once ------------------------------------------------------------------------

    def ids(self, data) -> list[str]:
        """A unique name of every measurement (repeats numbered ``#2``, ``#3``, ...), for the
        coordinates of InferenceData files."""
        labels = {k: np.asarray(v).tolist() for k, v in self.labels(data).items()}
        n = self.num_measurements(data)
        names = [self.label({k: v[i] for k, v in labels.items()}) or str(i) for i in range(n)]
        seen: dict[str, int] = {}
        out = []
        for name in names:
            seen[name] = seen.get(name, 0) + 1
            out.append(name if seen[name] == 1 else f"{name}#{seen[name]}")
        return out

    def read_sizes(self, arm: SerialArm) -> tuple[tuple[str, int], ...]:
        """(block name, size) of every block the predictions read, in order."""
        blocks = self.placement_blocks(arm)
        return (("deviation", arm.num_free), *((b.name, len(b.names)) for b in blocks))

    def num_values(self, data) -> int:
        return self.num_measurements(data) * len(self.components)

    def predict(self, arm: SerialArm, params: dict, data) -> tuple:
        """Predicted values, differentiable in ``params``: through their forward-mode Jacobian
        (:func:`_predicted`), except where :data:`REVERSE_ABOVE` says JAX's own reverse mode is
        cheaper."""
        theta = jnp.concatenate([jnp.atleast_1d(params[name]) for name, _ in self.read_sizes(arm)])
        if REVERSE_ABOVE is not None and arm.unroll and theta.shape[0] > REVERSE_ABOVE:
            return _predicted_values((self, arm.rolled(every_size=True)), theta, data)
        return _predicted((self, arm), theta, data)

    def residuals(self, arm: SerialArm, params: dict, data) -> tuple:
        """Observed minus predicted values, per component."""
        pred = self.predict(arm, params, data)
        return tuple(o - p for o, p in zip(self.observed(data), pred, strict=True))

    def take(self, data, index):
        """The measurements at ``index`` (integers) as data of this kind: every per-measurement
        array indexed, what a noise model attached reset (it prepares it again)."""
        index = np.asarray(index, dtype=int)
        return self._per_measurement([data], lambda values: values[0][index])

    def concatenate(self, parts):
        """The measurements of ``parts`` (data of this kind) one after another: every
        per-measurement array joined, what a noise model attached reset (it prepares it again).
        Labels are kept as they are: measurements that share a seating or a configuration
        number share it in the whole."""

        def join(values):
            return (np.concatenate if isinstance(values[0], np.ndarray) else jnp.concatenate)(
                values
            )

        return self._per_measurement(parts, join)

    def _per_measurement(self, parts, combine):
        """Data of this kind whose per-measurement arrays are ``combine`` of the parts' (a list
        of one field's arrays), other arrays those of the first part, every other field (what a
        noise model attached) at its default."""
        first = parts[0]
        n = self.num_measurements(first)
        fields = {}
        for name, value in first._asdict().items():
            if hasattr(value, "shape") and value.shape[:1] == (n,):
                fields[name] = combine([getattr(p, name) for p in parts])
            elif hasattr(value, "shape"):
                fields[name] = value
            else:
                fields[name] = first._field_defaults.get(name, value)
        return type(first)(**fields)

    def flat(self, values: tuple) -> np.ndarray:
        """Per-component arrays as one NumPy array: (n,) for a scalar kind, (n, c) otherwise."""
        arrays = [np.asarray(v) for v in values]
        return arrays[0] if len(arrays) == 1 else np.stack(arrays, axis=-1)
