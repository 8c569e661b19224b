"""THE log-likelihood of length data, written once; every engine derives from it.

Model (eqs. (9)-(10), (A1)-(A3)): a measured length is normal with mean ``l_ab(phi)``, the
distance between the two probe positions given the deviations ``phi``, and sd ``exp(lambda)``,
independently across lengths. With residuals ``Y = L - l(phi)`` (eq. (6)) and ``m`` lengths:

- ``"gaussian"`` (default, correct; eq. (B1) with its sign typo fixed)::

      l = -1/2 exp(-2 lambda) sum Y^2 - m lambda - m/2 ln(2 pi)

- ``"paper"``: the normalisation behind the paper's published posterior (eq. (34), Tables V-VI),
  which halves the information about every parameter (see shared/REPRODUCTION.md)::

      l = -1/2 exp(-2 lambda) sum Y^2 - m/2 lambda - m/2 ln(2 pi)

Regression minimises ``sum Y^2`` of the same residual function; FSBM differentiates this
log-likelihood twice; bounds differentiate the same predicted lengths.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

from bayesarm.data import LengthData
from bayesarm.errors import DataError, require_x64
from bayesarm.kinematics import Arm, probe_xyz

__all__ = [
    "NORMALISATIONS",
    "LengthModel",
    "gaussian_log_likelihood",
    "length_residuals",
    "log_likelihood",
    "predicted_lengths",
]

NORMALISATIONS = ("gaussian", "paper")


def _lengths(deviation, arm: Arm, data: LengthData):
    table = arm.table(deviation)
    xa, ya, za = probe_xyz(table, data.cos_a, data.sin_a, arm.tool, arm.convention)
    xb, yb, zb = probe_xyz(table, data.cos_b, data.sin_b, arm.tool, arm.convention)
    return jnp.sqrt((xa - xb) ** 2 + (ya - yb) ** 2 + (za - zb) ** 2)


@functools.partial(jax.custom_jvp, nondiff_argnums=(1,))
def predicted_lengths(deviation, arm: Arm, data: LengthData):
    """Distances between the probe positions of each pair, eq. (5)/(9); shape (m,), in m.

    Differentiable in ``deviation`` to any order (not in ``data``). Its derivative is the
    forward-mode Jacobian ``J = dl/dphi`` (one pass with ``num_free`` tangents): reverse mode
    then only transposes ``J``, which makes the log-likelihood's gradient ~1.7x faster and its
    program ~8x smaller than reverse-mode through the kinematics, for NUTS. Second derivatives
    (the FSBM Hessian) differentiate through ``J`` exactly.
    """
    return _lengths(deviation, arm, data)


def _predicted_lengths_jvp(arm, primals, tangents):
    deviation, data = primals
    t_deviation, t_data = tangents
    if any(not isinstance(t, SymbolicZero) for t in jax.tree_util.tree_leaves(t_data)):
        raise NotImplementedError("predicted_lengths is differentiable in the deviations only")
    lengths = _lengths(deviation, arm, data)
    if isinstance(t_deviation, SymbolicZero):
        return lengths, jnp.zeros_like(lengths)
    jac = jax.jacfwd(_lengths)(deviation, arm, data)
    return lengths, jac @ t_deviation


predicted_lengths.defjvp(_predicted_lengths_jvp, symbolic_zeros=True)


def length_residuals(deviation, arm: Arm, data: LengthData):
    """Length errors ``Y = L - l(phi)``, eq. (6); shape (m,), in m."""
    return data.length - predicted_lengths(deviation, arm, data)


def log_likelihood(params, arm: Arm, data: LengthData, normalisation: str = "gaussian"):
    """Log-likelihood of the lengths at ``params = (deviation..., lambda)``; a scalar.

    Parameters
    ----------
    params : (num_free + 1,) array
        Free kinematic deviations (m, rad) in ``arm.free`` order, then lambda (log m).
    arm : Arm
    data : LengthData
    normalisation : {"gaussian", "paper"}
        See the module docstring.
    """
    assert params.shape == (arm.num_free + 1,), params.shape
    deviation, lam = params[:-1], params[-1]
    return gaussian_log_likelihood(length_residuals(deviation, arm, data), lam, normalisation)


def gaussian_log_likelihood(residuals, lam, normalisation: str = "gaussian"):
    """``sum log N(r_i; 0, exp(2 lam))`` over all entries of ``residuals`` (any shape); with the
    "paper" normalisation the ``lam`` term weighs half (see the module docstring). The core of
    the length log-likelihood and of the point one (:mod:`bayesarm.points`)."""
    m = residuals.size
    weight = {"gaussian": m, "paper": 0.5 * m}[normalisation]
    return (
        -0.5 * jnp.exp(-2.0 * lam) * jnp.sum(residuals * residuals)
        - weight * lam
        - 0.5 * m * jnp.log(2 * jnp.pi)
    )


@dataclasses.dataclass(frozen=True, eq=False)
class LengthModel:
    """An arm, the calibration lengths and a normalisation: the likelihood that engines share.

    Its jitted entry points are shared by every model of the same arm and normalisation, and
    take the data as an argument: JAX compiles each once per arm and data shape (a sensitivity
    study or a second calibration of the same arm compiles nothing).
    """

    arm: Arm
    data: LengthData
    normalisation: str = "gaussian"

    def __post_init__(self):
        require_x64()
        if self.normalisation not in NORMALISATIONS:
            raise DataError(
                f"unknown likelihood normalisation {self.normalisation!r}: expected one of "
                f"{', '.join(NORMALISATIONS)}"
            )
        if self.data.num_lengths == 0:
            raise DataError("no length measurements to calibrate on")
        if self.data.num_joints != self.arm.num_joints:
            raise DataError(
                f"readings have {self.data.num_joints} joints, the arm {self.arm.num_joints}"
            )

    @property
    def names(self) -> tuple[str, ...]:
        return (*self.arm.free, "lambda")

    @property
    def num_params(self) -> int:
        return self.arm.num_free + 1

    @property
    def log_likelihood_fn(self):
        """``params, data -> scalar``, jitted."""
        return _compiled(self.arm, self.normalisation)[0]

    @property
    def residuals_fn(self):
        """``deviation, data -> (m,)`` residuals, jitted."""
        return _compiled(self.arm, self.normalisation)[1]

    @property
    def residuals_jacobian_fn(self):
        """``deviation, data -> (m, num_free)`` Jacobian of the residuals, jitted."""
        return _compiled(self.arm, self.normalisation)[2]

    @property
    def grad_hessian_fn(self):
        """``params, data -> (gradient, Hessian)`` of the log-likelihood, exact, jitted."""
        return _compiled(self.arm, self.normalisation)[3]

    def log_likelihood(self, params) -> float:
        return float(self.log_likelihood_fn(jnp.asarray(params), self.data))


@functools.lru_cache(maxsize=64)
def _compiled(arm: Arm, normalisation: str):
    """The jitted functions of a model: log-likelihood, residuals, their Jacobian, grad+Hessian."""

    def f(p, d):
        return log_likelihood(p, arm, d, normalisation)

    def residuals(x, d):
        return length_residuals(x, arm, d)

    return (
        jax.jit(f),
        jax.jit(residuals),
        jax.jit(jax.jacfwd(residuals)),
        jax.jit(lambda p, d: (jax.grad(f)(p, d), jax.hessian(f)(p, d))),
    )
