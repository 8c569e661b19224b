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
the "gaussian" normalisation applies. :class:`SeatingScale` adds a scale error per
configuration; :class:`AnisotropicSeating` an sd of its own along each hole's axis (the
moments of a seating error with several shapes: :mod:`bayesarm.model.seatings`).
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
from bayesarm.model.seatings import NO_AXES, Seatings, grouped, scattered, seatings_of

__all__ = ["DEFAULT_FLOOR_MM", "AnisotropicSeating", "Seating", "SeatingScale"]

#: The per-length noise floor by default (mm): a length known to 1 um at best.
DEFAULT_FLOOR_MM = 0.001
_LOG_2PI = math.log(2 * math.pi)
#: Every level's prior settings (a central value and a +-2 sd half-range, mm; the scale's in mm
#: per m of length, 95 % between 0.01 and 1.99 mm/m: 10 to 1990 ppm), their defaults and what
#: the level is (for messages).
_LEVELS = MappingProxyType(
    {
        "own": ("length_noise_mm", 0.1, "length_noise_halfrange_mm", 0.09, "a length's own noise"),
        "seating": (
            "seating_sd_mm", 1.0, "seating_sd_halfrange_mm", 0.9, "a seating error per coordinate"
        ),
        "axial": (
            "axial_sd_mm", 1.0, "axial_sd_halfrange_mm", 0.9, "a seating error along the hole axis"
        ),
        "scale": (
            "scale_mm_per_m", 1.0, "scale_halfrange_mm_per_m", 0.99,
            "a configuration's scale error (mm per m)",
        ),
    }
)  # fmt: skip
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
    #: The seating error's shapes (:mod:`bayesarm.model.seatings`): 1 isotropic, 2 across and
    #: along the hole's axis (:class:`AnisotropicSeating`).
    num_shapes: ClassVar[int] = 1

    def __post_init__(self):
        what = f"{self.name} error model: the per-length noise floor (floor_mm, mm)"
        object.__setattr__(self, "floor_mm", positive(self.floor_mm, what))

    def fits(self, kind):
        return kind.data_type is LengthData

    def _levels(self) -> tuple[str, ...]:
        """The noise block's levels, in order (keys of the prior settings' table)."""
        levels = ("own", "seating", "axial")[: 1 + self.num_shapes]
        return (*levels, "scale") if self.scale else levels

    def parameter_names(self, kind):
        return tuple(kind.noise if v == "own" else f"{kind.noise}_{v}" for v in self._levels())

    def units(self, kind):
        return tuple("log" if v == "scale" else "log m" for v in self._levels())

    def lower_bounds(self, kind):
        """Every level is inert 8 below the floor's log (a variance 1e-7 of the floor's, itself
        a lower bound of every length's variance): good instruments put the per-length noise
        there (quantised encoders), and an artifact held without play the seating error; the
        scale level (a fraction of a length) as far below the floor over a 10 m length."""
        inert = math.log(self.floor_mm * 1e-3) - 8.0
        return tuple(
            inert - math.log(_LONGEST_M) if v == "scale" else inert for v in self._levels()
        )

    def prior_defaults(self, kind):
        rows = [_LEVELS[v] for v in self._levels()]
        return MappingProxyType(
            {k: d for k1, d1, k2, d2, _ in rows for k, d in ((k1, d1), (k2, d2))}
        )

    def prior(self, kind, settings):
        levels = [
            lambda_prior(settings[k1], settings[k2], what, (k1, k2))
            for k1, _, k2, _, what in (_LEVELS[v] for v in self._levels())
        ]
        return np.array([m for m, _ in levels]), np.array([sd for _, sd in levels])

    def prepare(self, kind, data):
        if data.seatings is None or data.seatings.num_shapes != self.num_shapes:
            data = data._replace(seatings=seatings_of(data, axial=self.num_shapes == 2))
        return data

    def missing(self, dataset) -> str | None:
        if self.num_shapes == 2 and dataset.has_lengths and dataset.hole_axes is None:
            return NO_AXES
        return None

    def _variances(self, noise):
        """``(sigma_l^2, theta, sigma_s^2)`` at the noise block's values: per length (m^2), of
        every seating error shape (R,) (m^2, per coordinate), of the scale ((1,) or (0,): a
        fraction of the length, squared)."""
        floor = self.floor_mm * 1e-3
        own = floor**2 + jnp.exp(2.0 * noise[0])
        r = self.num_shapes
        return own, jnp.exp(2.0 * noise[1 : 1 + r]), jnp.exp(2.0 * noise[1 + r :])

    @staticmethod
    def _seating_covariance(s: Seatings, seat):
        """``sum_r theta_r G_r + sum_rs theta_r theta_s H_rs`` (g, K, K)."""
        linear = jnp.einsum("r,rgij->gij", seat, s.gram)
        return linear + jnp.einsum("r,s,rsgij->gij", seat, seat, s.quad)

    @staticmethod
    def _covariance_parts(s: Seatings, variances):
        """``d Cov / d theta_k`` of every level's variance ``theta_k`` (g, K, K), zero over
        the padding: ``I``, every shape's ``G_r + 2 sum_s theta_s H_rs``, ``L L^T``."""
        _, seat, scale = variances
        mask = s.mask.astype(s.gram.dtype)
        own = mask[:, :, None] * jnp.eye(s.mask.shape[1])
        shapes = [
            s.gram[r] + 2.0 * jnp.einsum("s,sgij->gij", seat, s.quad[r]) for r in range(seat.size)
        ]
        return (own, *shapes, *([s.outer] * scale.shape[0]))

    @staticmethod
    def _moments(s: Seatings, variances):
        """Every group's residual mean (g, K) and Cholesky factor of its covariance (g, K, K),
        the identity over the padding."""
        own, seat, scale = variances
        eye = jnp.eye(s.mask.shape[1])
        cov = Seating._seating_covariance(s, seat) + own * eye
        if scale.shape[0]:
            cov = cov + scale[0] * s.outer
        cov = jnp.where(s.mask[:, :, None] & s.mask[:, None, :], cov, eye)
        return -jnp.einsum("r,rgi->gi", seat, s.mean), cholesky(cov)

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

        ``alpha_j = P (e_j - S_j alpha)``, ``S_k = dCov/dtheta_k`` (``I``, ``G_r + 2 sum_s
        theta_s H_rs`` per seating shape, ``L L^T``), ``S_rs = 2 H_rs`` the only second
        derivatives, ``e_r = M_r`` the only mean's (:mod:`bayesarm.model.seatings`); then the
        chain rule to the log sds. Second-order automatic differentiation
        through the column-by-column Cholesky factorisation costs far more than these few
        matrix products (the profile's Newton steps run on them)."""
        variances = self._variances(v)
        mean, chol = self._moments(s, variances)
        inv = lower_inverse(chol)
        prec = jnp.einsum("gki,gkj->gij", inv, inv)
        e = jnp.where(s.mask, grouped(residual, s) - mean, 0.0)
        alpha = jnp.einsum("gij,gj->gi", prec, e)
        cov_d = self._covariance_parts(s, variances)
        levels, shapes = len(cov_d), s.num_shapes
        zero = jnp.zeros_like(e)
        e_d = (zero, *s.mean, *([zero] * (levels - 1 - shapes)))  # d e / d theta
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
            if 1 <= i <= shapes and 1 <= j <= shapes:  # S_rs = 2 H_rs
                quad = s.quad[i - 1, j - 1]
                out += jnp.einsum("gi,gij,gj->", alpha, quad, alpha)
                out -= jnp.einsum("gij,gji->", prec, quad)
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
        return (scattered(-jnp.einsum("r,rgi->gi", seat, s.mean), s, data.num_lengths),)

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
        start = rms + jnp.array([-1.0] + [-0.5] * self.num_shapes)
        if self.scale:  # a scale that makes an RMS length err by e^-1 of the residuals' RMS
            start = jnp.r_[start, rms - 1.0 - jnp.log(jnp.sqrt(jnp.mean(s.length**2)))]
        return maximise_levels(
            log_likelihood, start, self.lower_bounds(kind), derivatives=derivatives
        )

    def describe_levels(self, values):
        """Every level as an sd (mm; the scale mm per m), and ``sigma_mm``: the sd of a length
        across the holes' axes from its seatings and its own noise."""
        levels = dict(zip(self._levels(), (float(v) for v in values), strict=True))
        own = math.sqrt(self.floor_mm**2 + math.exp(2.0 * levels["own"]) * 1e6)
        seat = math.exp(levels["seating"]) * 1e3
        out = {
            "sigma_mm": math.sqrt(2.0 * seat**2 + own**2),
            "length_noise_mm": own,
            "seating_sd_mm": seat,
            "floor_mm": self.floor_mm,
        }
        if "axial" in levels:
            out["axial_sd_mm"] = math.exp(levels["axial"]) * 1e3
        if self.scale:
            out["scale_mm_per_m"] = math.exp(levels["scale"]) * 1e3
        return out

    def sd(self, kind, noise, data):
        """The marginal sd of every length: the diagonal of :meth:`covariance` (isotropic,
        ``sqrt(2 sigma_p^2 + 4 sigma_p^4 / L^2 + sigma_l^2 [+ sigma_s^2 L^2])``)."""
        s = _seatings(data)
        own, seat, scale = self._variances(noise)
        diagonal = jnp.diagonal(self._seating_covariance(s, seat), 0, 1, 2)
        var = scattered(diagonal, s, data.num_lengths) + own
        return (jnp.sqrt(var + scale[0] * s.length**2 if scale.shape[0] else var),)

    def covariance(self, kind, noise, data):
        """``Cov Y`` over the lengths (m^2), block-diagonal by configuration."""
        s = _seatings(data)
        own, seat, scale = self._variances(noise)
        both = s.mask[:, :, None] & s.mask[:, None, :]
        block = self._seating_covariance(s, seat)
        if scale.shape[0]:
            block = block + scale[0] * s.outer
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
        own, seat, scale = self._variances(noise)
        key_seat, key_own = jax.random.split(rng_key)
        z = jax.random.normal(key_seat, (s.seats.shape[0], 3))
        e = jnp.einsum("r,rskl,sl->sk", jnp.sqrt(seat), s.shapes, z)
        d = s.length[:, None] * data.direction
        moved = jnp.linalg.norm(d + e[s.seat_a] - e[s.seat_b], axis=-1)
        if scale.shape[0]:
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


@dataclasses.dataclass(frozen=True)
class AnisotropicSeating(Seating):
    """The seating model with an error along the hole's axis of its own: a seating's error has
    covariance ``sigma_p^2 (I - n n^T) + sigma_a^2 n n^T`` (``n`` the hole's axis in the
    artifact's frame, ``[artifact] hole_axis``), a ball held by a cone across its axis and
    free to sit higher or lower along it. Third noise level ``lambda_axial`` (log of
    ``sigma_a``) with its lognormal prior (``axial_sd_mm`` and its half-range). The lengths of a
    flat plate lie across the holes' axes: the axial error moves them only to second order
    (``sigma_a^2 / L``), so there its posterior is its prior; holes at different heights
    (lengths with a component along the axes) measure it."""

    name = "seating-anisotropic"
    num_shapes = 2


def _seatings(data) -> Seatings:
    s = data.seatings
    assert s is not None, "seating data not prepared (Model.check_data)"
    return s
