"""Per-seating length errors: the error model that matches how artifact lengths are taken.

In one configuration the probe is seated once in each hole, and that seating's 3-D position
error ``e ~ N(0, sigma_p^2 I3)`` (ball in cone, encoder noise at that pose) enters every length
that uses the hole. To first order a length ``l_ab = |P_a - P_b|`` moves by ``u_ab . (e_a -
e_b)``, ``u_ab`` the unit vector from hole b to hole a, so the residuals ``Y_c`` of one
configuration are (linearised)::

    Y_c ~ N(0, Sigma_c),   Sigma_c = sigma_p^2 G_c + sigma_l^2 I,
    G_c[i, j] = u_i . u_j (d(a_i, a_j) - d(a_i, b_j) - d(b_i, a_j) + d(b_i, b_j))

with ``d`` "the same seating", independently across configurations. ``G_c = B B^T`` depends only
on the artifact's certified geometry (dot products of hole directions are invariant to where the
plate stands), so it is computed once per dataset and diagonalised: ``Q^T Y_c`` has independent
components of variance ``sigma_p^2 w_k + sigma_l^2``. ``G_c`` is rank-deficient (the 10 lengths
between 5 coplanar holes respond to first order to only 7 combinations of in-plane seating
errors; ``w_k = 0`` for the rest), so the per-length noise ``sigma_l`` carries those: it is
``sqrt(floor^2 + exp(2 lambda))`` with a floor the user states (the artifact certificate, the
encoder resolution), and the likelihood stays defined as ``lambda`` falls.

Parameters: ``lambda`` (log of the per-length part of ``sigma_l`` above the floor) and
``lambda_seating`` (log ``sigma_p``, per coordinate); both with lognormal priors from a central
value and a +-2 sd range (``length_noise_mm``, ``seating_sd_mm`` and their half-ranges).

The linearisation is the model every engine sees (FSBM, Laplace, NUTS, validation); its
accuracy against the exact model (latent seating errors in the lengths, non-linear) is measured
in ``benchmarks/bench_seating.py``. Only the "gaussian" normalisation applies.
"""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from bayesarm.data import LengthData
from bayesarm.errors import DataError
from bayesarm.lengths import LengthTerm
from bayesarm.likelihood import lambda_prior
from bayesarm.parameters import Block

__all__ = ["DEFAULT_FLOOR_MM", "SeatingLengthTerm", "Seatings", "seatings_of"]

#: The per-length noise floor by default (mm): a length known to 1 um at best.
DEFAULT_FLOOR_MM = 0.001
_LOG_2PI = math.log(2 * math.pi)


class Seatings(NamedTuple):
    """The seating structure of a set of lengths, grouped by configuration (``g``), each group's
    lengths padded to ``K`` (a pytree of arrays).

    Attributes
    ----------
    index : (g, K) int
        Positions of a group's lengths in the data (valid ones first; padding repeats 0).
    mask : (g, K) bool
        Which entries are lengths; in the rotated frame, which components are.
    basis : (g, K, K) float64
        Eigenvectors (columns) of every ``G_c``, the identity over the padding.
    weight : (g, K) float64
        Eigenvalues of ``G_c`` (>= 0; 0 over the padding).
    config : (g,) int
        Configuration number of every group.
    seat_a, seat_b : (num_lengths,) int
        Every length's seatings numbered 0 .. s-1.
    seats : (s,) int
        The seatings' own numbers (``LengthData.seat_a``/``seat_b``); its size is static.
    """

    index: np.ndarray
    mask: np.ndarray
    basis: jnp.ndarray
    weight: jnp.ndarray
    config: np.ndarray
    seat_a: np.ndarray
    seat_b: np.ndarray
    seats: np.ndarray


def seatings_of(data: LengthData) -> Seatings:
    """The :class:`Seatings` of ``data`` (NumPy, once per dataset and split)."""
    config = np.asarray(data.config)
    seat_a, seat_b = np.asarray(data.seat_a), np.asarray(data.seat_b)
    u = np.asarray(data.direction)
    groups, inverse, counts = np.unique(config, return_inverse=True, return_counts=True)
    size = int(counts.max())
    num = groups.size
    index = np.zeros((num, size), dtype=int)
    mask = np.zeros((num, size), dtype=bool)
    order = np.argsort(inverse, kind="stable")
    slot = np.arange(config.size) - np.repeat(np.cumsum(counts) - counts, counts)
    index[inverse[order], slot] = order
    mask[inverse[order], slot] = True
    a, b = seat_a[index], seat_b[index]
    same = (
        (a[:, :, None] == a[:, None, :]).astype(float)
        - (a[:, :, None] == b[:, None, :])
        - (b[:, :, None] == a[:, None, :])
        + (b[:, :, None] == b[:, None, :])
    )
    gram = np.einsum("gik,gjk->gij", u[index], u[index]) * same
    # Diagonalised per group size, so that the valid components come first and the padding
    # is the identity.
    basis_out = np.tile(np.eye(size), (num, 1, 1))
    weight_out = np.zeros((num, size))
    for n in np.unique(counts):
        rows = np.flatnonzero(counts == n)
        w, q = np.linalg.eigh(gram[rows][:, :n, :n])
        weight_out[rows, :n] = np.clip(w, 0.0, None)
        basis_out[np.ix_(rows, np.arange(n), np.arange(n))] = q
    seats, compact = np.unique(np.r_[seat_a, seat_b], return_inverse=True)
    m = config.size
    return Seatings(
        index,
        mask,
        jnp.asarray(basis_out),
        jnp.asarray(weight_out),
        groups,
        compact[:m],
        compact[m:],
        seats,
    )


def _rotate(residual, s: Seatings):
    """``Q^T Y_c`` of every group: (g, K), zero over the padding."""
    r = jnp.where(s.mask, residual[s.index], 0.0)
    return jnp.einsum("gkj,gk->gj", s.basis, r)


@dataclasses.dataclass(frozen=True)
class SeatingLengthTerm(LengthTerm):
    """Artifact lengths with a shared 3-D error per seating and a per-length noise above a
    floor (see the module docstring); noise levels ``lambda`` (per length) and
    ``lambda_seating``.

    Parameters
    ----------
    floor_mm : float
        Smallest per-length sd (mm), > 0: what the artifact certificate or the encoder
        resolution allows.
    """

    floor_mm: float = DEFAULT_FLOOR_MM

    error_model = "seating"
    seating = "lambda_seating"
    normalisations = ("gaussian",)
    closed_form_profile = False
    pointwise_dim = "configuration"
    prior_defaults = MappingProxyType(
        {
            "length_noise_mm": 0.1,
            "length_noise_halfrange_mm": 0.09,
            "seating_sd_mm": 1.0,
            "seating_sd_halfrange_mm": 0.9,
        }
    )

    def __post_init__(self):
        f = self.floor_mm
        if (
            isinstance(f, bool)
            or not isinstance(f, int | float)
            or not (math.isfinite(f) and f > 0)
        ):
            raise DataError(
                f"seating error model: the per-length noise floor (floor_mm) must be a positive "
                f"number of mm, got {f!r}"
            )
        object.__setattr__(self, "floor_mm", float(f))

    # --- the error model ---------------------------------------------------------------------

    def noise_block(self) -> Block:
        return Block(self.noise, (self.noise, self.seating), "noise", ("log m", "log m"))

    def noise_prior(self, settings):
        lam = lambda_prior(
            settings["length_noise_mm"],
            settings["length_noise_halfrange_mm"],
            "a length's own noise (length_noise_mm)",
        )
        seat = lambda_prior(
            settings["seating_sd_mm"],
            settings["seating_sd_halfrange_mm"],
            "a seating error per coordinate (seating_sd_mm)",
        )
        return np.array([lam[0], seat[0]]), np.array([lam[1], seat[1]])

    def prepare(self, data):
        if data.seatings is None:
            data = data._replace(seatings=seatings_of(data))
        return data

    def _variances(self, params, data):
        """(per-length sd^2, seating sd^2) at ``params``."""
        lam, lam_s = params[self.noise][0], params[self.noise][1]
        floor = self.floor_mm * 1e-3
        return floor**2 + jnp.exp(2.0 * lam), jnp.exp(2.0 * lam_s)

    def _rotated(self, arm, params, data):
        """Rotated residuals ``z`` and their variances (g, K)."""
        s = data.seatings
        assert s is not None, "seating data not prepared (Model.check_data)"
        z = _rotate(self.residuals(arm, params, data)[0], s)
        own, seat = self._variances(params, data)
        return z, seat * s.weight + own, s.mask

    def pointwise_log_likelihood(self, arm, params, data, normalisation):
        """The log-likelihood of every configuration (its lengths are not independent)."""
        z, var, mask = self._rotated(arm, params, data)
        each = -0.5 * (z * z / var + jnp.log(var) + _LOG_2PI)
        return (jnp.sum(jnp.where(mask, each, 0.0), axis=-1),)

    def log_likelihood(self, arm, params, data, normalisation):
        return jnp.sum(self.pointwise_log_likelihood(arm, params, data, normalisation)[0])

    def whitened_residuals(self, arm, params, data):
        z, var, mask = self._rotated(arm, params, data)
        return (jnp.where(mask, z / jnp.sqrt(var), 0.0).reshape(-1),)

    def profile_noise(self, arm, params, data, normalisation):
        """Both noise levels at their joint maximum given the other parameters (BFGS on two
        variables; ``lambda`` stops 8 below the floor's log, where it no longer matters)."""
        s = data.seatings
        z = _rotate(self.residuals(arm, params, data)[0], s)
        floor = self.floor_mm * 1e-3
        n = jnp.sum(s.mask)
        ms = jnp.sum(jnp.where(s.mask, z * z, 0.0)) / n

        def negative(v, _):
            var = jnp.exp(2.0 * v[1]) * s.weight + floor**2 + jnp.exp(2.0 * v[0])
            each = z * z / var + jnp.log(var)
            return 0.5 * jnp.sum(jnp.where(s.mask, each, 0.0)) / n

        start = 0.5 * jnp.log(ms) + jnp.array([-1.0, -0.5])
        sol = optx.minimise(
            negative, optx.BFGS(rtol=1e-10, atol=1e-10), start, max_steps=200, throw=False
        )
        lowest = math.log(floor) - 8.0
        return jnp.stack([jnp.maximum(sol.value[0], lowest), sol.value[1]])

    def describe_noise(self, values):
        own = math.sqrt(self.floor_mm**2 + math.exp(2.0 * float(values[0])) * 1e6)
        seat = math.exp(float(values[1])) * 1e3
        return {
            "sigma_mm": math.sqrt(2.0 * seat**2 + own**2),
            "length_noise_mm": own,
            "seating_sd_mm": seat,
            "floor_mm": self.floor_mm,
        }

    def noise_sd(self, params, data):
        own, seat = self._variances(params, data)
        return (jnp.full((data.num_lengths,), jnp.sqrt(2.0 * seat + own)),)

    def noise_covariance(self, params, data):
        """``sigma_p^2 G + sigma_l^2 I`` over the lengths (m^2), block-diagonal by
        configuration."""
        s = data.seatings
        own, seat = self._variances(params, data)
        gram = jnp.einsum("gik,gk,gjk->gij", s.basis, s.weight, s.basis)
        both = s.mask[:, :, None] & s.mask[:, None, :]
        rows = jnp.broadcast_to(s.index[:, :, None], gram.shape)
        cols = jnp.broadcast_to(s.index[:, None, :], gram.shape)
        m = data.num_lengths
        full = jnp.zeros((m, m)).at[rows, cols].add(jnp.where(both, gram, 0.0))
        return seat * full + own * jnp.eye(m)

    def simulate(self, rng_key, arm, params, data):
        """New lengths from the EXACT (non-linear) seating model, not its linearisation: every
        seating's error ``e ~ N(0, sigma_p^2 I3)`` moves the probe, so a residual is ``|d| -
        |d + e_a - e_b|`` (``d`` the hole-to-hole vector, in the artifact's frame, where the
        isotropic errors have the same law), plus the per-length noise. Validation on such data
        measures the error of the linearisation the engines fit."""
        s = data.seatings
        assert s is not None, "seating data not prepared (Model.check_data)"
        pred = self.predict(arm, params, data)[0]
        own, seat = self._variances(params, data)
        key_seat, key_own = jax.random.split(rng_key)
        e = jnp.sqrt(seat) * jax.random.normal(key_seat, (s.seats.shape[0], 3))
        d = data.length[:, None] * data.direction
        moved = jnp.linalg.norm(d + e[s.seat_a] - e[s.seat_b], axis=-1)
        noise = jnp.sqrt(own) * jax.random.normal(key_own, pred.shape)
        return self.with_observed(data, (pred + data.length - moved + noise,))

    def pointwise_ids(self, data):
        return [f"c{c}" for c in np.asarray(data.seatings.config).tolist()]

    def loo_groups(self, data):
        return self.pointwise_ids(data)

    def describe(self):
        return {**super().describe(), "error_model": self.error_model, "floor_mm": self.floor_mm}
