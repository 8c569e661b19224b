"""Per-seating length errors: the error model that matches how artifact lengths are taken.

In one configuration the probe is seated once in each hole, and that seating's 3-D position
error ``e ~ N(0, sigma_p^2 I3)`` (ball in cone, encoder noise at that pose) enters every length
that uses the hole: the arm measures ``|d + e_a - e_b|`` where the artifact has ``L = |d|``.
The residuals ``Y = L - l`` of one configuration are modelled as normal with their exact first
two moments to second order in ``sigma_p / L`` (the exact law is the reference: data are
simulated from it, and `bayesarm validate` measures what the approximation costs)::

    E Y_i      = -2 sigma_p^2 / L_i                       (the out-of-line error lengthens)
    Cov Y_c    = sigma_p^2 G_c + sigma_p^4 H_c + sigma_l^2 I
    G_c[i, j]  = s_ij u_i . u_j,    H_c[i, j] = s_ij^2 (1 + (u_i . u_j)^2) / (2 L_i L_j)
    s_ij       = d(a_i, a_j) - d(a_i, b_j) - d(b_i, a_j) + d(b_i, b_j)

with ``u_i`` the unit vector from hole b to hole a, ``d`` "the same seating", independently
across configurations. ``G_c = B B^T`` is the first-order (linearised) part, ``H_c`` the
covariance of the second-order part ``|P_perp (e_a - e_b)|^2 / 2L`` (Gaussian quadratic forms).
Both depend only on the artifact's certified geometry (dot products of hole directions do not
change with where the plate stands), so they are computed once per dataset. ``G_c`` is
rank-deficient (the 10 lengths between 5 coplanar holes respond to first order to only 7
combinations of in-plane seating errors), so the per-length noise ``sigma_l`` and the
second-order part carry the rest: ``sigma_l = sqrt(floor^2 + exp(2 lambda))`` with a floor the
user states (the artifact certificate, the encoder resolution), and the likelihood stays
defined as ``lambda`` falls. Every configuration's covariance is factored (Cholesky) at every
evaluation of the noise levels: ``K^3 / 3`` flops for ``K`` lengths in a configuration; where
the levels are held (a least-squares solve) the factors are computed once
(:meth:`Seating.whitener`), and the profile's derivatives in the levels are in closed form
(:meth:`Seating.level_derivatives`), not differentiated through the factorisation.

Parameters: ``lambda`` (log of the per-length part of ``sigma_l`` above the floor) and
``lambda_seating`` (log ``sigma_p``, per coordinate); both with lognormal priors from a central
value and a +-2 sd range (``length_noise_mm``, ``seating_sd_mm`` and their half-ranges). Only
the "gaussian" normalisation applies.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.errors import positive
from bayesarm.measurements.data import LengthData
from bayesarm.model.likelihood import lambda_prior
from bayesarm.model.linalg import cholesky, forward_solve, lower_inverse
from bayesarm.model.noise import NoiseModel, maximise_levels
from bayesarm.model.seatings import Seatings, grouped, seatings_of

__all__ = ["DEFAULT_FLOOR_MM", "Seating", "SeatingScale"]

#: The per-length noise floor by default (mm): a length known to 1 um at best.
DEFAULT_FLOOR_MM = 0.001
_LOG_2PI = math.log(2 * math.pi)
#: The prior settings (mm) of the two noise levels and their defaults.
_PRIOR_DEFAULTS = MappingProxyType(
    {
        "length_noise_mm": 0.1,
        "length_noise_halfrange_mm": 0.09,
        "seating_sd_mm": 1.0,
        "seating_sd_halfrange_mm": 0.9,
    }
)
#: The scale error's prior settings (mm per m of length) and their defaults: 95 % between
#: 0.01 and 1.99 mm/m (10 to 1990 ppm).
_SCALE_PRIOR_DEFAULTS = MappingProxyType({"scale_mm_per_m": 1.0, "scale_halfrange_mm_per_m": 0.99})
#: Lengths above this (m) are not expected: where the scale level stops mattering.
_LONGEST_M = 10.0


@dataclasses.dataclass(frozen=True)
class Seating(NoiseModel):
    """Artifact lengths with a shared 3-D error per seating and a per-length noise above a
    floor (see the module docstring); noise levels ``lambda`` (per length) and
    ``lambda_seating``. Fits a kind whose data carry seatings (:class:`LengthData`).

    Parameters
    ----------
    floor_mm : float
        Smallest per-length sd (mm), > 0: what the artifact certificate or the encoder
        resolution allows.
    """

    floor_mm: float = DEFAULT_FLOOR_MM

    name = "seating"
    #: Whether a configuration's lengths also share a scale error (:class:`SeatingScale`).
    scale: ClassVar[bool] = False

    def __post_init__(self):
        what = f"{self.name} error model: the per-length noise floor (floor_mm, mm)"
        object.__setattr__(self, "floor_mm", positive(self.floor_mm, what))

    def fits(self, kind):
        return kind.data_type is LengthData

    def parameter_names(self, kind):
        names = (kind.noise, f"{kind.noise}_seating")
        return (*names, f"{kind.noise}_scale") if self.scale else names

    def units(self, kind):
        return ("log m", "log m", "log") if self.scale else ("log m", "log m")

    def lower_bounds(self, kind):
        """Every level is inert 8 below the floor's log (a variance 1e-7 of the floor's, itself
        a lower bound of every length's variance): good instruments put the per-length noise
        there (quantised encoders), and an artifact held without play the seating error; the
        scale level (a fraction of a length) as far below the floor over a 10 m length."""
        inert = math.log(self.floor_mm * 1e-3) - 8.0
        return (inert, inert, inert - math.log(_LONGEST_M)) if self.scale else (inert, inert)

    def prior_defaults(self, kind):
        if self.scale:
            return MappingProxyType({**_PRIOR_DEFAULTS, **_SCALE_PRIOR_DEFAULTS})
        return _PRIOR_DEFAULTS

    def prior(self, kind, settings):
        keys = list(self.prior_defaults(kind))
        whats = (
            "a length's own noise",
            "a seating error per coordinate",
            "a configuration's scale error (mm per m)",
        )
        levels = [
            lambda_prior(settings[k1], settings[k2], what, (k1, k2))
            for k1, k2, what in zip(keys[0::2], keys[1::2], whats[: len(keys) // 2], strict=True)
        ]
        return np.array([m for m, _ in levels]), np.array([sd for _, sd in levels])

    def prepare(self, kind, data):
        if data.seatings is None:
            data = data._replace(seatings=seatings_of(data))
        return data

    def _variances(self, noise):
        """``(sigma_l^2, sigma_p^2[, sigma_s^2])`` at the noise block's values: per length
        (m^2), per seating coordinate (m^2), of the scale (a fraction of the length, squared)."""
        floor = self.floor_mm * 1e-3
        own = floor**2 + jnp.exp(2.0 * noise[0])
        return (own, *(jnp.exp(2.0 * noise[i]) for i in range(1, len(noise))))

    @staticmethod
    def _covariance_parts(s: Seatings, variances):
        """``d Cov / d theta_k`` of every level's variance ``theta_k`` (g, K, K), zero over
        the padding: ``I``, ``G + 2 sigma_p^2 H``, ``L L^T``."""
        mask = s.mask.astype(s.gram.dtype)
        parts = [mask[:, :, None] * jnp.eye(s.mask.shape[1]), s.gram + 2.0 * variances[1] * s.quad]
        return tuple(parts + [s.outer] * (len(variances) - 2))

    @staticmethod
    def _moments(s: Seatings, variances):
        """Every group's residual mean (g, K) and Cholesky factor of its covariance (g, K, K),
        the identity over the padding."""
        own, seat, *scale = variances
        eye = jnp.eye(s.mask.shape[1])
        cov = seat * s.gram + seat**2 * s.quad + own * eye
        if scale:
            cov = cov + scale[0] * s.outer
        cov = jnp.where(s.mask[:, :, None] & s.mask[:, None, :], cov, eye)
        return -2.0 * seat * s.inv_length, cholesky(cov)

    @staticmethod
    def _group_log_likelihood(residual, s: Seatings, variances):
        mean, chol = Seating._moments(s, variances)
        z = forward_solve(chol, jnp.where(s.mask, grouped(residual, s) - mean, 0.0))
        logdet = 2.0 * jnp.sum(jnp.where(s.mask, jnp.log(jnp.diagonal(chol, 0, 1, 2)), 0.0), 1)
        return -0.5 * (jnp.sum(z * z, axis=1) + logdet + jnp.sum(s.mask, axis=1) * _LOG_2PI)

    def _level_derivatives(self, residual, s: Seatings, v):
        """The log-likelihood of ``residual`` and its exact gradient and Hessian in the levels
        ``v`` (log m), in closed form from each configuration's inverse covariance ``P`` (one
        Cholesky factor, no derivative through it): with ``theta`` the levels' variances
        (``sigma_l^2, sigma_p^2[, sigma_s^2]``), ``e = Y - E Y`` and ``alpha = P e``,

            dl/dtheta_k = -e_k . alpha + alpha^T S_k alpha / 2 - tr(P S_k) / 2
            d2l/dtheta_k dtheta_j = -e_k . alpha_j + alpha_j^T S_k alpha
                + alpha^T S_kj alpha / 2 + tr(P S_j P S_k) / 2 - tr(P S_kj) / 2,

        ``alpha_j = P (e_j - S_j alpha)``, ``S_k = dCov/dtheta_k`` (``I``, ``G + 2 sigma_p^2
        H``, ``L L^T``), ``S_pp = 2 H`` the only second derivative, ``e_p = 2 / L`` the only
        mean's; then the chain rule to the log sds. Second-order automatic differentiation
        through the column-by-column Cholesky factorisation costs far more than these few
        matrix products (the profile's Newton steps run on them)."""
        variances = self._variances(v)
        mean, chol = self._moments(s, variances)
        inv = lower_inverse(chol)
        prec = jnp.einsum("gki,gkj->gij", inv, inv)
        e = jnp.where(s.mask, grouped(residual, s) - mean, 0.0)
        alpha = jnp.einsum("gij,gj->gi", prec, e)
        cov_d = self._covariance_parts(s, variances)
        levels = len(cov_d)
        zero = jnp.zeros_like(e)
        e_d = (zero, 2.0 * s.inv_length, *([zero] * (levels - 2)))  # d e / d theta
        alpha_d = tuple(
            jnp.einsum("gij,gj->gi", prec, ed - jnp.einsum("gij,gj->gi", sd, alpha))
            for sd, ed in zip(cov_d, e_d, strict=True)
        )
        ps = tuple(jnp.einsum("gij,gjk->gik", prec, sd) for sd in cov_d)
        quad = tuple(jnp.einsum("gi,gij,gj->", alpha, sd, alpha) for sd in cov_d)
        grad = jnp.stack(
            [
                -jnp.vdot(e_d[i], alpha) + 0.5 * quad[i] - 0.5 * jnp.trace(ps[i], 0, 1, 2).sum()
                for i in range(levels)
            ]
        )

        def second(i, j):
            out = -jnp.vdot(e_d[i], alpha_d[j])
            out += jnp.einsum("gi,gij,gj->", alpha_d[j], cov_d[i], alpha)
            out += 0.5 * jnp.einsum("gij,gji->", ps[j], ps[i])
            if i == 1 and j == 1:  # S_pp = 2 H
                out += jnp.einsum("gi,gij,gj->", alpha, s.quad, alpha)
                out -= jnp.einsum("gij,gji->", prec, s.quad)
            return out

        hess = jnp.array([[second(i, j) for j in range(levels)] for i in range(levels)])
        hess = 0.5 * (hess + hess.T)
        # to the log sds: theta_0 = floor^2 + exp(2 v0), theta_k = exp(2 v_k)
        d1 = 2.0 * jnp.exp(2.0 * v)
        logdet = 2.0 * jnp.sum(jnp.where(s.mask, jnp.log(jnp.diagonal(chol, 0, 1, 2)), 0.0))
        value = -0.5 * (jnp.vdot(e, alpha) + logdet + jnp.sum(s.mask) * _LOG_2PI)
        return value, grad * d1, hess * jnp.outer(d1, d1) + jnp.diag(grad * 2.0 * d1)

    def level_derivatives(self, kind, residuals, noise, data, normalisation):
        return self._level_derivatives(residuals[0], _seatings(data), noise)

    def pointwise_log_likelihood(self, kind, residuals, noise, data, normalisation):
        """The log-likelihood of every configuration (its lengths are not independent)."""
        s = _seatings(data)
        return (self._group_log_likelihood(residuals[0], s, self._variances(noise)),)

    def mean(self, kind, noise, data):
        s = _seatings(data)
        seat = self._variances(noise)[1]
        return (jnp.zeros(data.num_lengths).at[s.index].add(-2.0 * seat * s.inv_length),)

    def whiten(self, kind, residuals, noise, data):
        """``L_c^-1`` of every configuration (``Sigma_c = L_c L_c^T``): (g K,), zero padding."""
        return self.whiten_with(kind, self.whitener(kind, noise, data), residuals, data)

    def whitener(self, kind, noise, data, residuals=None):
        """``L_c^-1`` of every configuration (g, K, K), the identity over the padding."""
        _, chol = self._moments(_seatings(data), self._variances(noise))
        return lower_inverse(chol)

    def whiten_with(self, kind, whitener, residuals, data):
        values = grouped(residuals[0], _seatings(data))
        return (jnp.einsum("gij,gj->gi", whitener, values).reshape(-1),)

    def profile(self, kind, residuals, data, normalisation):
        """Every noise level at their joint maximum given the residuals, each stopped at its
        :meth:`lower_bounds` (:func:`~bayesarm.model.noise.maximise_levels`: in good
        instruments' data one or more likelihoods are flat below them)."""
        s = _seatings(data)
        residual = residuals[0]

        def log_likelihood(v):
            return jnp.sum(self._group_log_likelihood(residual, s, self._variances(v)))

        def derivatives(v):
            return self._level_derivatives(residual, s, v)

        rms = 0.5 * jnp.log(jnp.mean(residual**2))
        start = rms + jnp.array([-1.0, -0.5])
        if self.scale:  # a scale that makes an RMS length err by e^-1 of the residuals' RMS
            start = jnp.r_[start, rms - 1.0 - jnp.log(jnp.sqrt(jnp.mean(s.length**2)))]
        return maximise_levels(
            log_likelihood, start, self.lower_bounds(kind), derivatives=derivatives
        )

    def describe_levels(self, values):
        own = math.sqrt(self.floor_mm**2 + math.exp(2.0 * float(values[0])) * 1e6)
        seat = math.exp(float(values[1])) * 1e3
        out = {
            "sigma_mm": math.sqrt(2.0 * seat**2 + own**2),
            "length_noise_mm": own,
            "seating_sd_mm": seat,
            "floor_mm": self.floor_mm,
        }
        if self.scale:
            out["scale_mm_per_m"] = math.exp(float(values[2])) * 1e3
        return out

    def sd(self, kind, noise, data):
        """The marginal sd of every length: ``sqrt(2 sigma_p^2 + 4 sigma_p^4 / L^2 +
        sigma_l^2 [+ sigma_s^2 L^2])``."""
        own, seat, *scale = self._variances(noise)
        length = _seatings(data).length
        var = 2.0 * seat + 4.0 * seat**2 / length**2 + own
        return (jnp.sqrt(var + scale[0] * length**2 if scale else var),)

    def covariance(self, kind, noise, data):
        """``Cov Y`` over the lengths (m^2), block-diagonal by configuration."""
        s = _seatings(data)
        own, seat, *scale = self._variances(noise)
        both = s.mask[:, :, None] & s.mask[:, None, :]
        block = seat * s.gram + seat**2 * s.quad + (scale[0] * s.outer if scale else 0.0)
        block = jnp.where(both, block, 0.0)
        rows = jnp.broadcast_to(s.index[:, :, None], block.shape)
        cols = jnp.broadcast_to(s.index[:, None, :], block.shape)
        m = data.num_lengths
        return jnp.zeros((m, m)).at[rows, cols].add(block) + own * jnp.eye(m)

    def simulate(self, rng_key, kind, predicted, noise, data):
        """New lengths from the EXACT (non-linear) seating model, not its linearisation: every
        seating's error ``e ~ N(0, sigma_p^2 I3)`` moves the probe, so a residual is ``|d| -
        |d + e_a - e_b| (1 + s_c)`` (``d`` the hole-to-hole vector, in the artifact's frame,
        where the isotropic errors have the same law; ``s_c ~ N(0, sigma_s^2)`` the
        configuration's scale error, where the model has one), plus the per-length noise.
        Validation on such data measures the error of the linearisation the engines fit."""
        s = _seatings(data)
        pred = predicted[0]
        own, seat, *scale = self._variances(noise)
        key_seat, key_own = jax.random.split(rng_key)
        e = jnp.sqrt(seat) * jax.random.normal(key_seat, (s.seats.shape[0], 3))
        d = s.length[:, None] * data.direction
        moved = jnp.linalg.norm(d + e[s.seat_a] - e[s.seat_b], axis=-1)
        if scale:
            key_scale = jax.random.fold_in(rng_key, 1)
            factor = jnp.sqrt(scale[0]) * jax.random.normal(key_scale, (s.config.shape[0],))
            moved = moved * (1.0 + factor[s.group])
        noise_own = jnp.sqrt(own) * jax.random.normal(key_own, pred.shape)
        return (pred + s.length - moved + noise_own,)

    def pointwise_units(self, kind, data):
        return "configuration", [f"c{c}" for c in np.asarray(_seatings(data).config).tolist()]


@dataclasses.dataclass(frozen=True)
class SeatingScale(Seating):
    """The seating model with a scale error shared by a configuration's lengths: a length
    ``L`` errs by ``s_c L`` besides its seatings and its own noise, ``s_c ~ N(0, sigma_s^2)``
    independently across configurations (``Cov Y_c += sigma_s^2 L L^T``). What a placement's
    temperature or an error of the arm that varies smoothly over the artifact does (the
    gradient of a position error across the plate, its isotropic part); the seating error is
    the same field's pointwise part. Third noise level ``lambda_scale`` (log of ``sigma_s``)
    with its lognormal prior (``scale_mm_per_m`` and its half-range)."""

    name = "seating-scale"
    scale = True


def _seatings(data) -> Seatings:
    s = data.seatings
    assert s is not None, "seating data not prepared (Model.check_data)"
    return s
