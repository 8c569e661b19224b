"""Heavy-tailed errors: a Student-t per measurement, for the odd mis-seated probe or lost reading.

Every measurement's error vector ``e`` (its ``d`` components: a length, ``d = 1``; a point's
x, y, z, ``d = 3``) is multivariate Student-t with ``nu`` degrees of freedom and scale ``s =
exp(lambda)``, independently across measurements: a normal of covariance ``s^2 / w I`` with a
precision weight ``w ~ Gamma(nu/2, rate nu/2)`` of its own (a scale mixture). Most measurements
have ``w`` near 1 and scatter as iid errors of sd ``s`` would; a few have small ``w``: an
outlier is a measurement whose weight the data find small, not one a threshold removes. Per
measurement::

    log p(e) = log G((nu + d)/2) - log G(nu/2) - d/2 log(nu pi) - d lambda
               - (nu + d)/2 log(1 + |e|^2 / (nu s^2))

The sd of one value is ``s sqrt(nu / (nu - 2))``, finite for ``nu > 2`` only (bounds need it):
``nu`` is an option (``[errors] nu``, default 4), not estimated. At ``nu = 4`` +-2 sd covers
95.3 % of a value's errors, so the bounds' claim holds as for normal errors.

Fits every kind. Its least-squares stage is iteratively reweighted: the whitening at a start
weighs each measurement by its expected precision given its residual, ``E[w | e] = (nu + d) /
(nu + |e|^2 / s^2)`` (:meth:`StudentT.whitener` with residuals), and the MLE's rounds of
(least squares, noise profile) are the EM algorithm of the mixture (:attr:`StudentT.rounds`),
which the exact Newton polish finishes. Without residuals the whitening is the expected (Fisher)
information, ``(nu + d) / (nu + d + 2) / s^2`` per component: what the marginal expansion and
the design use.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp

from bayesarm.errors import DataError, is_number
from bayesarm.model.noise import NoiseModel, maximise_levels, one_level_prior

__all__ = ["DEFAULT_NU", "StudentT", "check_nu"]

#: Degrees of freedom by default: tails heavy enough to down-weigh an outlier of 5 sd to a
#: seventh of a good measurement's weight, light enough that +-2 sd covers 95 %.
DEFAULT_NU = 4.0


def check_nu(value, what: str = "student-t error model: nu") -> float:
    """The degrees of freedom, a number > 2 (the sd of a value, which bounds need, is finite
    only there), else a DataError naming ``what``."""
    if not (is_number(value) and math.isfinite(value) and value > 2):
        raise DataError(
            f"{what} must be a number > 2 (degrees of freedom; the sd of a value is finite "
            f"only above 2), got {value!r}"
        )
    return float(value)


def _squared_norms(residuals: tuple):
    """``|e|^2`` of every measurement: the squares of its components summed."""
    return sum(r * r for r in residuals)


@dataclasses.dataclass(frozen=True)
class StudentT(NoiseModel):
    """Multivariate Student-t errors per measurement (see the module docstring); noise level
    ``lambda`` (the log of the scale ``s``, m) with the iid model's prior settings, read as the
    scale: the sd of the measurements that are not outliers.

    Parameters
    ----------
    nu : float
        Degrees of freedom, > 2 (default 4): smaller is heavier-tailed.
    """

    nu: float = DEFAULT_NU

    name = "student-t"
    #: Rounds of (reweighted least squares, noise profile) in the MLE: EM iterations, which
    #: converge linearly; the Newton polish takes over from the last.
    rounds = 30

    def __post_init__(self):
        object.__setattr__(self, "nu", check_nu(self.nu))

    def prior_defaults(self, kind):
        return kind.noise_defaults

    def prior(self, kind, settings):
        return one_level_prior(kind, settings, f"a {kind.quantity} (the Student-t scale)")

    @property
    def _sd_per_scale(self) -> float:
        """The sd of a value in scales, ``sqrt(nu / (nu - 2))``."""
        return math.sqrt(self.nu / (self.nu - 2.0))

    def _information(self, d: int, noise):
        """``sqrt((nu + d) / (nu + d + 2)) / s``: the root of a component's expected (Fisher)
        information about its location, per unit residual."""
        return math.sqrt((self.nu + d) / (self.nu + d + 2.0)) * jnp.exp(-noise[0])

    def _constant(self, d: int) -> float:
        nu = self.nu
        return math.lgamma((nu + d) / 2) - math.lgamma(nu / 2) - 0.5 * d * math.log(nu * math.pi)

    def pointwise_log_likelihood(self, kind, residuals, noise, data, normalisation):
        """The log-density of every measurement's error vector (its components together)."""
        d = len(residuals)
        q = _squared_norms(residuals) * jnp.exp(-2.0 * noise[0])
        value = self._constant(d) - d * noise[0] - 0.5 * (self.nu + d) * jnp.log1p(q / self.nu)
        return (value,)

    def pointwise_units(self, kind, data):
        """The measurements (a point's coordinates are one unit: their errors share a weight)."""
        return kind.dim, kind.ids(data)

    def whiten(self, kind, residuals, noise, data):
        """Scaled by the expected information: ``sqrt((nu + d) / (nu + d + 2)) / s``."""
        scale = self._information(len(residuals), noise)
        return tuple(r * scale for r in residuals)

    def whitener(self, kind, noise, data, residuals=None):
        """The factor of every measurement (n,): with ``residuals``, ``sqrt(E[w | e]) / s``
        (held: not differentiated), the reweighting of a least-squares solve; without, the
        expected information's (as :meth:`whiten`)."""
        if residuals is None:
            factor = self._information(len(kind.components), noise)
            return jnp.full((kind.num_measurements(data),), factor)
        weight = self.weights(kind, residuals, noise, data)
        return jax.lax.stop_gradient(jnp.sqrt(weight) * jnp.exp(-noise[0]))

    def weights(self, kind, residuals, noise, data):
        """``E[w | e] = (nu + d) / (nu + |e|^2 / s^2)``: near 1 for an error of the scale's
        size, small for an outlier."""
        d = len(residuals)
        q = _squared_norms(residuals) * jnp.exp(-2.0 * noise[0])
        return (self.nu + d) / (self.nu + q)

    def whiten_with(self, kind, whitener, residuals, data):
        return tuple(r * whitener for r in residuals)

    def profile(self, kind, residuals, data, normalisation):
        """The scale maximising the likelihood of ``residuals`` (Newton in ``lambda`` from the
        log RMS, :func:`~bayesarm.model.noise.maximise_levels`)."""

        def log_likelihood(v):
            return jnp.sum(self.pointwise_log_likelihood(kind, residuals, v, data, "gaussian")[0])

        d = len(residuals)
        rms = 0.5 * jnp.log(jnp.mean(_squared_norms(residuals)) / d + 1e-300)
        return maximise_levels(log_likelihood, jnp.reshape(rms, (1,)), (-math.inf,))

    def sd(self, kind, noise, data):
        n = kind.num_measurements(data)
        value = jnp.exp(noise[0]) * self._sd_per_scale
        return tuple(jnp.full((n,), value) for _ in kind.components)

    def covariance(self, kind, noise, data):
        return jnp.diag(jnp.concatenate(self.sd(kind, noise, data)) ** 2)

    def simulate(self, rng_key, kind, predicted, noise, data):
        """Every measurement's weight ``w ~ Gamma(nu/2, rate nu/2)``, then normal errors of sd
        ``s / sqrt(w)`` in each of its components."""
        key_w, key_e = jax.random.split(rng_key)
        n = predicted[0].shape[0]
        w = jax.random.gamma(key_w, self.nu / 2.0, (n,)) / (self.nu / 2.0)
        sd = jnp.exp(noise[0]) / jnp.sqrt(w)
        keys = jax.random.split(key_e, len(predicted))
        return tuple(
            p + sd * jax.random.normal(k, p.shape) for p, k in zip(predicted, keys, strict=True)
        )

    def describe_levels(self, values):
        scale = math.exp(float(values[0])) * 1e3
        return {
            "sigma_mm": scale * self._sd_per_scale,
            "scale_mm": scale,
            "nu": self.nu,
        }
