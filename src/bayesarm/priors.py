"""Gaussian priors on the free deviations and on lambda (paper sec. 4.1, eqs. (11)-(13), (31)).

The parameter vector is ``(deviation_1, ..., deviation_p, lambda)``: the free kinematic
deviations of the arm (m or rad) followed by ``lambda``, the log of the sd of a length (log m).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from bayesarm.errors import DataError, as_float64
from bayesarm.kinematics import Arm
from bayesarm.posterior import Posterior

__all__ = ["Prior", "block_correlation", "lambda_prior", "make_prior"]


@dataclasses.dataclass(frozen=True, eq=False)
class Prior:
    """A multivariate normal prior over ``names`` (eq. (13): Sigma_ij = rho_ij sd_i sd_j).

    Attributes
    ----------
    names : tuple of str
    mean : (p,) float64
    cov : (p, p) float64, symmetric positive definite
    """

    names: tuple[str, ...]
    mean: np.ndarray
    cov: np.ndarray

    def __post_init__(self):
        mean = as_float64(self.mean, "prior mean")
        cov = as_float64(self.cov, "prior covariance")
        p = len(self.names)
        if mean.shape != (p,) or cov.shape != (p, p):
            raise DataError(f"prior: mean must be ({p},) and cov ({p}, {p}) for names {self.names}")
        if not np.allclose(cov, cov.T, rtol=1e-12, atol=0.0):
            raise DataError("prior: covariance is not symmetric")
        try:
            np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise DataError(
                "prior: covariance is not positive definite (check rho and sds)"
            ) from None
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "cov", cov)
        object.__setattr__(self, "names", tuple(self.names))

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))

    @property
    def precision(self) -> np.ndarray:
        return np.linalg.inv(self.cov)

    def to_posterior(self) -> Posterior:
        """The prior as a result object, so bounds and reports treat it like any engine's."""
        return Posterior(names=self.names, mean=self.mean, cov=self.cov, engine="prior")


def lambda_prior(sigma_mm: float, halfrange_mm: float) -> tuple[float, float]:
    """Mean and sd of lambda from a central length sd and a +-2 sd range (sec. 6.2.1).

    ``exp(lambda)`` is believed to lie in ``sigma +- halfrange`` with 95 % probability, read as
    +- 2 sd of lambda: ``sd = (ln(sigma + h) - ln(sigma - h)) / 4``; ``mean = ln(sigma)``.
    The paper's 4 +- 1.5 mm gives mean ln 0.004 = -5.521 and sd 0.19711.
    """
    if not (sigma_mm > 0 and 0 < halfrange_mm < sigma_mm):
        raise DataError(
            f"prior on the length sd: need sigma_mm > halfrange_mm > 0, got sigma_mm={sigma_mm}, "
            f"halfrange_mm={halfrange_mm}"
        )
    s, h = sigma_mm * 1e-3, halfrange_mm * 1e-3
    return math.log(s), (math.log(s + h) - math.log(s - h)) / 4.0


def block_correlation(blocks, rho: float) -> np.ndarray:
    """Correlation matrix with ``rho`` between parameters of the same block, 0 across blocks.

    ``blocks`` labels every parameter (e.g. ``"length"``, ``"angle"``, ``"lambda"``); a block of
    one parameter has no partner. ``rho = 0`` is eq. (12), the identity.
    """
    blocks = np.asarray(blocks)
    if not -1.0 < rho < 1.0:
        raise DataError(f"prior correlation rho must lie in (-1, 1), got {rho}")
    same = blocks[:, None] == blocks[None, :]
    corr = np.where(same, rho, 0.0)
    np.fill_diagonal(corr, 1.0)
    return corr


def make_prior(
    arm: Arm,
    *,
    length_sd_mm: float = 1.0,
    angle_sd_rad: float = 0.00314,
    sigma_mm: float = 4.0,
    sigma_halfrange_mm: float = 1.5,
    rho: float = 0.0,
    sd: dict[str, float] | None = None,
) -> Prior:
    """The prior of sec. 4.1: zero-mean deviations, sds by kind, lambda from ``sigma_mm``.

    Parameters
    ----------
    arm : Arm
        Its free deviations, then ``lambda``, are the parameters.
    length_sd_mm, angle_sd_rad : float
        Prior sd of length (a, d; in mm) and angle (alpha, gamma, beta; in rad) deviations.
        Defaults are eq. (31): 1 mm and half the encoder resolution 0.00314 rad.
    sigma_mm, sigma_halfrange_mm : float
        See :func:`lambda_prior` (Table VI varies ``sigma_mm`` over 2, 4, 6 mm).
    rho : float
        Correlation within the length block and within the angle block (Table V: 0, 0.2, 0.5);
        lambda is uncorrelated with everything.
    sd : dict, optional
        Per-parameter sds (SI units) overriding the defaults.
    """
    for label, value in (("length_sd_mm", length_sd_mm), ("angle_sd_rad", angle_sd_rad)):
        if not (math.isfinite(value) and value > 0):
            raise DataError(f"prior {label} must be a positive number, got {value}")
    is_length = arm.is_length()
    sds = np.where(is_length, length_sd_mm * 1e-3, angle_sd_rad)
    for name, value in (sd or {}).items():
        if name not in arm.free:
            raise DataError(f"prior sd given for {name!r}, which is not a free parameter")
        if not (math.isfinite(value) and value > 0):
            raise DataError(f"prior sd of {name} must be positive, got {value}")
        sds[arm.free.index(name)] = value
    lam_mean, lam_sd = lambda_prior(sigma_mm, sigma_halfrange_mm)
    sds = np.append(sds, lam_sd)
    blocks = [*np.where(is_length, "length", "angle"), "lambda"]
    corr = block_correlation(blocks, rho)
    mean = np.append(np.zeros(arm.num_free), lam_mean)
    return Prior(names=(*arm.free, "lambda"), mean=mean, cov=corr * np.outer(sds, sds))
