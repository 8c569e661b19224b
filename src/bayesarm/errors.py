"""Errors bayesarm raises, and the float64 guard every entry point calls.

Two families, so that a caller (and the CLI) can tell them apart:

- :class:`DataError`: the input is wrong (a file, a field, a shape, a value). The message names
  where and what was expected.
- :class:`NumericalError`: the input was accepted but the numbers failed (a solver that did not
  converge, a Hessian that is not negative definite, a NaN). Never passed off as a result.

The one vocabulary of argument checks, each returning the checked value or raising a
DataError that names what was checked: :func:`number` (a finite real), :func:`positive`,
:func:`between` (inside an open interval), :func:`count` (an integer, not a boolean, at least
some value), :func:`expect` (an instance of a type), :func:`as_float64` (a real array),
:func:`check_seed`, :func:`check_size`, :func:`one_of` (a name among options),
:func:`label_list` (a list of strings), :func:`typed_fields` (a dataclass's fields against their
annotations, for result types); :func:`is_number` and :func:`is_integer` as predicates.
"""

from __future__ import annotations

import builtins
import dataclasses
import functools
import re
import sys
from collections.abc import Sequence

import jax
import numpy as np

__all__ = [
    "FAR_M",
    "BayesarmError",
    "DataError",
    "NumericalError",
    "as_float64",
    "between",
    "check_seed",
    "check_size",
    "count",
    "distinct_names",
    "expect",
    "integers",
    "is_integer",
    "is_number",
    "label_list",
    "number",
    "one_of",
    "positive",
    "refuse_interface",
    "require_x64",
    "typed_fields",
]


#: No length on or measured by an arm is this large (m): a unit or typing mistake, and squares of
#: such numbers overflow. Coordinates, link lengths and tools beyond it are refused.
FAR_M = 1e6


class BayesarmError(Exception):
    """Base class of every error bayesarm raises on purpose."""


class DataError(BayesarmError, ValueError):
    """Bad input: the message names the file/field and what was expected."""


class NumericalError(BayesarmError, ArithmeticError):
    """A numerical failure: non-convergence, a singular or indefinite matrix, a non-finite value."""


def require_x64() -> None:
    """Raise unless JAX computes in float64 (calibration lives at the micrometre level)."""
    if not jax.config.read("jax_enable_x64"):
        raise NumericalError(
            "JAX is running in float32 (jax_enable_x64 is off); bayesarm needs float64. "
            "Do not disable x64 after importing bayesarm."
        )


def as_float64(value, name: str) -> np.ndarray:
    """Return ``value`` as a float64 NumPy array; refuse lower precision and non-finite values.

    Parameters
    ----------
    value : array_like
        Any real array. Integer input is promoted; float16/float32 input is refused because the
        precision is already lost.
    name : str
        What the array is, for the error message.
    """
    arr = np.asarray(value)
    if arr.dtype.kind == "f" and arr.dtype.itemsize < 8:
        raise DataError(f"{name}: got {arr.dtype} values; float64 is required (precision lost)")
    if arr.dtype.kind not in "fiub":
        raise DataError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise DataError(f"{name}: non-finite value at index {tuple(int(i) for i in bad)}")
    return arr


def check_seed(seed) -> int:
    """A random seed as an int in [0, 2^31) (what a JAX PRNG key takes), else a DataError."""
    if not is_integer(seed) or not 0 <= seed < 2**31:
        raise DataError(f"seed must be an integer in [0, 2^31), got {seed!r}")
    return int(seed)


def is_integer(value) -> bool:
    """An integer (Python's or NumPy's), not a boolean."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def is_number(value) -> bool:
    """A real number (Python's or NumPy's), not a boolean; finite or not."""
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


def number(value, what: str) -> float:
    """A finite real number (not a boolean), else a DataError naming ``what``."""
    if not is_number(value):
        raise DataError(f"{what}: expected a number, got {value!r}")
    if not np.isfinite(value):
        raise DataError(f"{what}: expected a finite number, got {value!r}")
    return float(value)


def between(value, what: str, low: float, high: float) -> float:
    """A real number strictly between ``low`` and ``high``, else a DataError naming ``what``."""
    if not (is_number(value) and low < value < high):
        raise DataError(f"{what} must lie in ({low:g}, {high:g}), got {value!r}")
    return float(value)


def count(value, what: str, least: int = 0) -> int:
    """An integer (not a boolean) ``>= least``, else a DataError naming ``what``."""
    if not is_integer(value) or value < least:
        raise DataError(f"{what} must be an integer >= {least}, got {value!r}")
    return int(value)


def check_size(values, what: str) -> np.ndarray:
    """Lengths or coordinates (m) within :data:`FAR_M`, else a DataError naming ``what`` and the
    first value beyond (with its row, for a table)."""
    values = np.asarray(values, dtype=np.float64)
    far = np.abs(values) > FAR_M
    if far.any():
        i = tuple(np.argwhere(far)[0])
        row = f" (row {i[0] + 1} of the data)" if values.ndim > 1 else ""
        raise DataError(
            f"{what}: {values[i]:.6g} m{row} is beyond {FAR_M:.0e} m: check the unit and the number"
        )
    return values


def distinct_names(names, what: str, least: int = 2) -> tuple[str, ...]:
    """``names`` (a list of labels: sessions, markers) as a tuple of ``least`` or more distinct
    strings, else DataError naming ``what``."""
    if isinstance(names, str) or not isinstance(names, Sequence):
        raise DataError(f"{what}s: names must be a list of {what} names, got {names!r}")
    names = tuple(str(n) for n in names)
    if len(names) < least or len(set(names)) != len(names):
        raise DataError(f"{what}s: needs {least} or more distinct {what} names, got {names}")
    return names


def expect(value, kind, what: str, hint: str = ""):
    """``value`` when it is a ``kind`` (a class or a tuple of them), else a DataError: ``what``
    (the function and argument), what was expected (``hint``: how to get one) and what came."""
    if isinstance(value, kind):
        return value
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = " or ".join(k.__name__ for k in kinds)
    shown = f" {value!r}" if isinstance(value, str | int | float | type(None)) else ""
    raise DataError(
        f"{what}: expected a {names}{f' ({hint})' if hint else ''}, got "
        f"{type(value).__name__}{shown[:80]}"
    )


def positive(value, what: str) -> float:
    """A positive finite real number (not a boolean), else a DataError naming ``what``."""
    if not (is_number(value) and np.isfinite(value) and value > 0):
        raise DataError(f"{what} must be a positive number, got {value!r}")
    return float(value)


def one_of(value, options, what: str):
    """``value`` when it is one of ``options`` (names: a dict's keys, a tuple), else a DataError
    naming ``what`` and listing them (an unhashable value is refused, not a TypeError)."""
    if not isinstance(value, str) or value not in options:
        raise DataError(f"{what} must be one of {', '.join(map(str, options))}; got {value!r}")
    return value


def label_list(values, what: str) -> tuple[str, ...]:
    """``values`` (parameter, joint or session names) as a tuple of strings, else a DataError
    naming ``what``: a single string is refused (it would be read as its characters)."""
    if isinstance(values, str) or not isinstance(values, Sequence | np.ndarray):
        raise DataError(f"{what} must be a list of names, got {values!r}")
    values = tuple(values)
    bad = [v for v in values if not isinstance(v, str | np.str_)]
    if bad:
        raise DataError(f"{what} must be a list of names (strings), got {bad[0]!r} among them")
    return tuple(str(v) for v in values)


_NAME = re.compile(r"[A-Za-z_][\w.]*$")
_ARRAY = (np.ndarray, np.generic, jax.Array)


def _top_level_union(annotation: str) -> list[str]:
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(annotation):
        if ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        elif ch == "|" and depth == 0:
            parts.append(annotation[start:i])
            start = i + 1
    return [p.strip() for p in [*parts, annotation[start:]]]


def _resolve(name: str, namespace: dict):
    head, *rest = name.split(".")
    obj = namespace.get(head, getattr(builtins, head, None))
    for attr in rest:
        obj = getattr(obj, attr, None)
    return obj if isinstance(obj, type) else None


@functools.cache
def _field_classes(cls) -> tuple:
    """``(field, classes)`` for each field of dataclass ``cls`` whose annotation names classes
    its module knows (the subscripts of generics dropped: ``tuple[str, ...]`` is a tuple); a field
    whose annotation does not resolve (a name imported for type checking only) is left out."""
    namespace = vars(sys.modules[cls.__module__])
    out = []
    for field in dataclasses.fields(cls):
        annotation = (
            field.type if isinstance(field.type, str) else getattr(field.type, "__name__", "")
        )
        classes = []
        for part in _top_level_union(annotation):
            name = part.split("[", 1)[0].strip()
            kind = (
                type(None)
                if name == "None"
                else (_resolve(name, namespace) if _NAME.match(name) else None)
            )
            if kind is None:
                break
            if kind is np.ndarray:
                classes.extend(_ARRAY)
            elif kind is float:
                classes.extend((float, int, np.floating, np.integer))
            elif kind is int:
                classes.extend((int, np.integer))
            elif kind is bool:
                classes.extend((bool, np.bool_))
            else:
                classes.append(kind)
        else:
            out.append((field.name, tuple(classes)))
    return tuple(out)


def typed_fields(obj) -> None:
    """Refuse, with a DataError naming the class and the field, a dataclass ``obj`` whose field
    is not an instance of its annotated class (``Posterior | None``, ``tuple[str, ...]``: a
    tuple; ``np.ndarray``: a NumPy or JAX array; ``float``: any real). Contents of containers
    are not checked: this guards the result types' constructors against arguments in the wrong
    place or of the wrong kind, not their values."""
    for name, classes in _field_classes(type(obj)):
        value = getattr(obj, name)
        boolean = isinstance(value, bool) and not {bool, object} & set(classes)
        if boolean or not isinstance(value, classes):
            wanted = " or ".join(sorted({c.__name__ for c in classes}))
            raise DataError(
                f"{type(obj).__name__}: {name} must be a {wanted}, got {type(value).__name__}"
            )


def refuse_interface(cls, interface: type, hint: str) -> None:
    """A DataError when ``cls`` is the ``interface`` class itself (an abstract base: Kind,
    NoiseModel, SerialArm), which has nothing to compute; its subclasses pass. Called from the
    interface's ``__new__`` so that arguments of any kind get the same answer."""
    if cls is interface:
        raise DataError(f"{interface.__name__} is an interface, not something to build: {hint}")


def integers(values, what: str) -> np.ndarray:
    """``values`` (hole numbers, configuration indices, verification lists) as an int array,
    else a DataError naming ``what``; whole floats (as a CSV reader gives) pass."""
    if isinstance(values, str):
        raise DataError(f"{what} must be integers, got {values!r}")
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError):
        raise DataError(f"{what} must be integers, got {values!r:.80}") from None
    if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
        return arr.astype(int)
    if arr.dtype.kind not in "iu":
        raise DataError(f"{what} must be integers, got {values!r:.80}")
    return arr.astype(int)
