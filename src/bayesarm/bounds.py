"""Predicted lengths with their sd and confidence bounds, eqs. (21)-(27), for any belief.

For a Gaussian belief (mean ``mu``, covariance ``Sigma`` over ``(phi, lambda)``) the first-order
second-moment prediction of a length is (eqs. (21)-(27))::

    E l   = l(mu_phi)
    sd(l) = sqrt(s1^2 + s2 + s3),   s1 = exp(E lambda)                 noise at the mean
                                     s2 = exp(2 E lambda) var(lambda)   uncertainty of the noise
                                     s3 = J^T Sigma_phi J,  J = dl/dphi uncertainty of the arm

For a belief given by draws (a sampler), the same three terms are the exact moments over the
draws: ``E l = mean l(phi_s)``, ``s1 = mean exp(lambda_s)``, ``s2 = var exp(lambda_s)``,
``s3 = var l(phi_s)`` (law of total variance). A point estimate has ``s2 = s3 = 0``.

Bounds are ``E l +- k sd(l)``; the paper uses ``k = 2`` and calls it 95 %.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import norm

from bayesarm.data import LengthData
from bayesarm.errors import DataError, NumericalError, require_x64
from bayesarm.kinematics import Arm
from bayesarm.likelihood import predicted_lengths
from bayesarm.posterior import Posterior

__all__ = ["LengthPrediction", "Prediction", "gaussian_length_moments", "k_for_level", "predict"]


def k_for_level(level: float) -> float:
    """Half-width in sds of a central normal interval with this probability (0.95 -> 1.95996)."""
    if not 0.0 < level < 1.0:
        raise DataError(f"confidence level must lie in (0, 1), got {level}")
    return float(norm.ppf(0.5 + 0.5 * level))


@dataclasses.dataclass(frozen=True, eq=False)
class Prediction:
    """Predicted values with their sd components and +-k sd bounds (m): what lengths and
    point coordinates share. ``sd^2 = s1^2 + s2 + s3`` (eq. (27)); ``error`` is measured minus
    predicted, ``covered`` whether the measured value lies within the bounds."""

    data: object
    mean: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    s3: np.ndarray
    k: float
    engine: str

    @property
    def measured(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def sd(self) -> np.ndarray:
        """Total sd of each predicted value, eq. (27)."""
        return np.sqrt(self.s1**2 + self.s2 + self.s3)

    @property
    def lower(self) -> np.ndarray:
        return self.mean - self.k * self.sd

    @property
    def upper(self) -> np.ndarray:
        return self.mean + self.k * self.sd

    @property
    def error(self) -> np.ndarray:
        """Measured minus predicted (for lengths ``L - E l``, eq. (6))."""
        return np.asarray(self.measured) - self.mean

    @property
    def covered(self) -> np.ndarray:
        """Whether each measured value lies within the bounds."""
        return np.abs(self.error) <= self.k * self.sd

    def coverage(self) -> float:
        """Fraction of measured values within the +-k sd bounds."""
        return float(np.mean(self.covered))


@dataclasses.dataclass(frozen=True, eq=False)
class LengthPrediction(Prediction):
    """Predicted lengths of a set of measurements and their uncertainty (all in m).

    Attributes
    ----------
    data : LengthData
        The measurements predicted (true lengths, labels).
    mean : (m,) predicted length E l.
    s1 : (m,) exp(E lambda), or mean exp(lambda_s) for draws.
    s2 : (m,) variance contribution of lambda.
    s3 : (m,) variance contribution of the kinematic deviations.
    k : float, the half-width of the bounds in sds.
    engine : str, what made the belief.
    """

    data: LengthData

    @property
    def measured(self) -> np.ndarray:
        """The true (artifact) lengths."""
        return self.data.length

    def rms_error(self) -> float:
        """RMS of ``L - E l`` (m): the paper's Err of the mean prediction."""
        return float(np.sqrt(np.mean(self.error**2)))

    def summary_mm(self) -> dict[str, float]:
        """Table V/VI entries in mm: s1, sqrt(s2), mean and RMS of sqrt(s3), mean total sd."""
        return {
            "s1": float(np.mean(self.s1) * 1e3),
            "s2": float(np.sqrt(np.mean(self.s2)) * 1e3),
            "s3": float(np.mean(np.sqrt(self.s3)) * 1e3),
            "s3_rms": float(np.sqrt(np.mean(self.s3)) * 1e3),
            "total_mean": float(np.mean(self.sd) * 1e3),
        }


def gaussian_length_moments(mean, cov, arm: Arm, data: LengthData):
    """Eqs. (21)-(27) for a Gaussian belief, in JAX (traceable, vmappable).

    ``mean`` (p + 1,) and ``cov`` (p + 1, p + 1) over ``(deviations, lambda)``; returns
    ``(E l, s1, s2, s3)``, each (m,). A point estimate is ``cov = 0``.
    """
    p = arm.num_free
    deviation, lam = mean[:p], mean[p]

    def lengths(x):
        return predicted_lengths(x, arm, data)

    length, jac = lengths(deviation), jax.jacfwd(lengths)(deviation)
    s1 = jnp.full_like(length, jnp.exp(lam))
    s2 = jnp.full_like(length, jnp.exp(2 * lam) * cov[p, p])
    s3 = jnp.einsum("mi,ij,mj->m", jac, cov[:p, :p], jac)
    return length, s1, s2, s3


@functools.lru_cache(maxsize=32)
def _moments_fns(arm: Arm):
    def draws_lengths(x, data):
        return predicted_lengths(x, arm, data)

    return (
        jax.jit(functools.partial(gaussian_length_moments, arm=arm)),
        jax.jit(jax.vmap(draws_lengths, in_axes=(0, None))),
    )


def predict(arm: Arm, belief: Posterior, data: LengthData, *, k: float = 2.0) -> LengthPrediction:
    """Predicted lengths with sd components and +-k sd bounds, eqs. (21)-(27).

    Parameters
    ----------
    arm : Arm
        The arm whose free deviations ``belief`` is about.
    belief : Posterior
        Any engine's result, or ``Prior.to_posterior()``. Draws are used if present, else the
        covariance, else the mean as a point estimate.
    data : LengthData
        Calibration, verification, or new pairs (:meth:`LengthData.from_pairs`).
    k : float
        Half-width of the bounds in sds (2 in the paper; :func:`k_for_level` for a level).
    """
    require_x64()
    if belief.names[:-1] != arm.free or belief.names[-1] != "lambda":
        raise DataError(f"belief is over {belief.names}, the arm's free set is {arm.free}")
    if not (np.isfinite(k) and k > 0):
        raise DataError(f"k must be a positive number of sds, got {k}")
    if data.num_joints != arm.num_joints:
        raise DataError(f"readings have {data.num_joints} joints, the arm {arm.num_joints}")
    gaussian_fn, batch_fn = _moments_fns(arm)
    p = arm.num_free
    if belief.draws is not None:
        flat = belief.draws.reshape(-1, p + 1)
        lengths = np.asarray(batch_fn(jnp.asarray(flat[:, :p]), data))
        noise = np.exp(flat[:, p])
        mean = lengths.mean(axis=0)
        s1 = np.full_like(mean, noise.mean())
        s2 = np.full_like(mean, noise.var(ddof=1))
        s3 = lengths.var(axis=0, ddof=1)
    else:
        cov = np.zeros((p + 1, p + 1)) if belief.cov is None else belief.cov
        mean, s1, s2, s3 = (
            np.asarray(v)
            for v in gaussian_fn(jnp.asarray(belief.mean), jnp.asarray(cov), data=data)
        )
    result = LengthPrediction(
        data=data, mean=mean, s1=s1, s2=s2, s3=s3, k=float(k), engine=belief.engine
    )
    if not np.all(np.isfinite(result.sd)) or not np.all(np.isfinite(mean)):
        raise NumericalError(f"{belief.engine}: predicted lengths or sds are not finite")
    return result
