"""Errors bayesarm raises, and the float64 guard every entry point calls.

Two families, so that a caller (and the CLI) can tell them apart:

- :class:`DataError`: the input is wrong (a file, a field, a shape, a value). The message names
  where and what was expected.
- :class:`NumericalError`: the input was accepted but the numbers failed (a solver that did not
  converge, a Hessian that is not negative definite, a NaN). Never passed off as a result.
"""

from __future__ import annotations

import jax
import numpy as np

__all__ = [
    "FAR_M",
    "BayesarmError",
    "DataError",
    "NumericalError",
    "as_float64",
    "check_seed",
    "expect",
    "positive",
    "require_x64",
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
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**31:
        raise DataError(f"seed must be an integer in [0, 2^31), got {seed!r}")
    return int(seed)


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
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float | np.integer | np.floating)
        or not (np.isfinite(value) and value > 0)
    ):
        raise DataError(f"{what} must be a positive number, got {value!r}")
    return float(value)
