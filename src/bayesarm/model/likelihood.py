"""THE Gaussian log-likelihood core, written once: independent normal errors of sd
``exp(lambda)``. With residuals ``Y = observed - predicted`` (eq. (6)) and ``m`` of them:

- ``"gaussian"`` (default, correct; eq. (B1) with its sign typo fixed)::

      l = -1/2 exp(-2 lambda) sum Y^2 - m lambda - m/2 ln(2 pi)

- ``"paper"``: the normalisation behind the paper's published posterior (eq. (34), Tables V-VI),
  which halves the information about every parameter (see shared/REPRODUCTION.md)::

      l = -1/2 exp(-2 lambda) sum Y^2 - m/2 lambda - m/2 ln(2 pi)

The iid noise model (:class:`bayesarm.model.noise.Iid`) is these functions; other noise models
(:mod:`bayesarm.model.seating`) have their own densities. A :class:`~bayesarm.model.model.Model`
sums its terms' log-likelihoods, and every engine derives from that sum.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.errors import DataError, is_number

__all__ = [
    "NORMALISATIONS",
    "gaussian_log_likelihood",
    "gaussian_pointwise_log_likelihood",
    "lambda_prior",
    "profile_lambda",
    "split_key",
]

NORMALISATIONS = ("gaussian", "paper")
#: Weight of the ``lambda`` term per residual, and the profile's ``exp(2 lambda) = S / (c m)``.
_WEIGHT = {"gaussian": 1.0, "paper": 0.5}


def _sum_squares(residuals):
    return sum(jnp.sum(r * r) for r in jax.tree_util.tree_leaves(residuals))


def _size(residuals) -> int:
    return sum(int(np.prod(r.shape)) for r in jax.tree_util.tree_leaves(residuals))


def gaussian_pointwise_log_likelihood(residuals, lam, normalisation: str = "gaussian"):
    """``log N(r_i; 0, exp(2 lam))`` of every entry of ``residuals`` (a pytree of arrays, the
    same structure returned); with the "paper" normalisation the ``lam`` term weighs half. Its
    sum is :func:`gaussian_log_likelihood`."""
    weight = _WEIGHT[normalisation]

    def each(r):
        return -0.5 * jnp.exp(-2.0 * lam) * r * r - weight * lam - 0.5 * jnp.log(2 * jnp.pi)

    return jax.tree_util.tree_map(each, residuals)


def gaussian_log_likelihood(residuals, lam, normalisation: str = "gaussian"):
    """``sum log N(r_i; 0, exp(2 lam))`` over every entry of ``residuals`` (any pytree of
    arrays): the sum of :func:`gaussian_pointwise_log_likelihood` (tests check it), in closed
    form: one sum of squares instead of m exponentials to differentiate."""
    m = _size(residuals)
    return (
        -0.5 * jnp.exp(-2.0 * lam) * _sum_squares(residuals)
        - _WEIGHT[normalisation] * m * lam
        - 0.5 * m * jnp.log(2 * jnp.pi)
    )


def profile_lambda(residuals, normalisation: str = "gaussian"):
    """The lambda that maximises the likelihood for fixed residuals: ``d l / d lambda =
    exp(-2 lambda) S - c m = 0``, so ``exp(lambda) = RMS`` ("gaussian") or ``sqrt(2) RMS``
    ("paper"). JAX-traceable."""
    m = _size(residuals)
    return 0.5 * jnp.log(_sum_squares(residuals) / (_WEIGHT[normalisation] * m))


def lambda_prior(
    sigma_mm: float,
    halfrange_mm: float,
    what: str = "a length",
    keys: tuple[str, str] = ("sigma_mm", "halfrange_mm"),
) -> tuple:
    """Mean and sd of a noise level's lambda from a central sd and a +-2 sd range (sec. 6.2.1).

    ``exp(lambda)`` is believed to lie in ``sigma +- halfrange`` with 95 % probability, read as
    +- 2 sd of lambda: ``sd = (ln(sigma + h) - ln(sigma - h)) / 4``; ``mean = ln(sigma)``.
    The paper's 4 +- 1.5 mm gives mean ln 0.004 = -5.521 and sd 0.19711. ``keys``: the two
    settings' names, for the message.
    """
    if not isinstance(what, str) or not (isinstance(keys, tuple) and len(keys) == 2):
        raise DataError(f"lambda_prior: what must be a label and keys two names, got {what!r}")
    values = (sigma_mm, halfrange_mm)
    ok = all(is_number(v) and math.isfinite(v) for v in values)
    if not (ok and sigma_mm > 0 and 0 < halfrange_mm < sigma_mm):
        k1, k2 = keys
        raise DataError(
            f"prior on the sd of {what}: need {k1} > {k2} > 0, got {k1}={sigma_mm!r}, "
            f"{k2}={halfrange_mm!r}"
        )
    s, h = sigma_mm * 1e-3, halfrange_mm * 1e-3
    return math.log(s), (math.log(s + h) - math.log(s - h)) / 4.0


def split_key(rng_key, num: int):
    """``num`` keys from one: the key itself when one is needed (so that a one-kind, one-component
    model draws what it drew before kinds had components), else ``jax.random.split``."""
    return [rng_key] if num == 1 else list(jax.random.split(rng_key, num))
