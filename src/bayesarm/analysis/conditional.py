"""Predictions conditional on measurements already made: the law of new values' errors given
the residuals of given values they share errors with.

Where the error model
correlates errors (a seating shared by several lengths, a configuration's scale error), a new
value measured in a calibrated configuration shares errors with calibration values whose
residuals are known. Its prediction is then the conditional law given them, at every parameter
value ``x``: with ``r_g(x)`` the given values' residuals, ``m`` the errors' mean and ``N`` their
covariance over the given (``g``) and new (``n``) values together,

    y_n | x, y_g ~ N(y_n(x) + m_n + A (r_g(x) - m_g),  N_nn - A N_gn),   A = N_ng N_gg^-1,

and the moments above are taken of that conditional mean and sd (``s1`` the conditional noise
sd, ``s3`` the spread of the conditional mean). The marginal prediction is the right one for a
new placement of the artifact, the conditional one for the same placement. Independent errors
make both the same. ``N``'s pattern at the belief's mean splits the values into independent
groups (configurations, for seatings): each new value is conditioned on its own group's given
values, one small factorisation per group.

:func:`bayesarm.analysis.prediction.predict` (``given=``) is the entry point; this module
finds the groups (:func:`joint_blocks`) and holds the programs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.csgraph

from bayesarm.compilation import model_program
from bayesarm.model.linalg import cholesky, lower_inverse
from bayesarm.model.model import Model

__all__ = ["Blocks", "conditional_draws", "conditional_gaussian", "joint_blocks"]


class Blocks(NamedTuple):
    """Independent groups of a joint (given, then new) set of values, each padded: positions in
    the stacked joint vector of its given values ``(c, G)`` and new values ``(c, M)``, their
    masks, and where every new value (in order) lies in the flattened ``(c * M)`` groups."""

    given: np.ndarray
    given_mask: np.ndarray
    new: np.ndarray
    new_mask: np.ndarray
    placed: np.ndarray


def _blocks(cov: np.ndarray, num_given: int, n: int, c: int) -> Blocks:
    """The connected components of the joint covariance's pattern (``n`` measurements of ``c``
    components, the first ``num_given`` given) that hold a new value, as :class:`Blocks`:
    values in different components are independent, so each new value's conditional law is
    its own component's."""
    labels = scipy.sparse.csgraph.connected_components(
        scipy.sparse.csr_matrix(cov != 0.0), directed=False
    )[1]
    position = np.arange(n * c)
    is_new = (position % n) >= num_given
    new_positions = position[is_new]
    slot_of = np.full(n * c, -1)  # a new value's place among the new values
    slot_of[new_positions] = np.arange(new_positions.size)
    comps = np.unique(labels[is_new])
    members = [position[labels == k] for k in comps]
    given = [m[~is_new[m]] for m in members]
    new = [m[is_new[m]] for m in members]

    def pad(rows):
        width = max(1, max(len(r) for r in rows))
        out = np.zeros((len(rows), width), dtype=int)
        mask = np.zeros((len(rows), width), dtype=bool)
        for i, r in enumerate(rows):
            out[i, : len(r)], mask[i, : len(r)] = r, True
        return out, mask

    (g, gm), (m, mm) = pad(given), pad(new)
    placed = np.empty(new_positions.size, dtype=int)
    placed[slot_of[m[mm]]] = np.flatnonzero(mm.reshape(-1))
    return Blocks(g, gm, m, mm, placed)


def _conditional_values(model: Model):
    """``f(x, joint, blocks) -> {kind: (mean, sd)}``: the new values' conditional mean and noise
    sd given the given ones (:class:`Blocks` of ``joint``, one kind), each a tuple per
    component (see the module docstring); one small factorisation per independent group."""
    (term,) = model.terms
    key = term.key
    c = len(term.kind.components)

    def conditional(x, joint, blocks: Blocks):
        data = joint[key]
        pred = jnp.concatenate(model.predict(x, joint)[key])
        resid = jnp.concatenate(model.residuals(x, joint)[key])
        mean = term.noise_mean(model.split(x), data)
        mean = jnp.zeros_like(resid) if mean is None else jnp.concatenate(mean)
        cov = model.noise_covariance(x, joint)[key]
        g, gm, m, mm = blocks.given, blocks.given_mask, blocks.new, blocks.new_mask
        eye = jnp.eye(g.shape[1])
        both = gm[:, :, None] & gm[:, None, :]
        cov_gg = jnp.where(both, cov[g[:, :, None], g[:, None, :]], eye)
        cross = jnp.where(mm[:, :, None] & gm[:, None, :], cov[m[:, :, None], g[:, None, :]], 0.0)
        # plain-JAX factors: LAPACK inside the batched loop over draws can deadlock on CPU
        inv = lower_inverse(cholesky(cov_gg))
        gain = jnp.einsum("bmg,bkg,bkh->bmh", cross, inv, inv)  # cross (L L^T)^-1
        innovation = jnp.where(gm, resid[g] - mean[g], 0.0)
        value = pred[m] + mean[m] + jnp.einsum("bij,bj->bi", gain, innovation)
        var = jnp.diagonal(cov)[m] - jnp.sum(gain * cross, axis=2)
        size = blocks.placed.shape[0]
        value, var = value.reshape(-1)[blocks.placed], var.reshape(-1)[blocks.placed]
        split = np.cumsum([size // c] * (c - 1))
        return {key: (tuple(jnp.split(value, split)), tuple(jnp.split(jnp.sqrt(var), split)))}

    return conditional


def conditional_gaussian(model: Model):
    """``(mean, cov, joint, blocks) -> (E y, s1, s2, s3)`` of the new values, each a tuple per
    component: first-order moments of the conditional mean and sd over a Gaussian belief."""
    values = _conditional_values(model)

    def moments(mean, cov, joint, blocks):
        (out,) = values(mean, joint, blocks).values()
        (jac,) = jax.jacfwd(values)(mean, joint, blocks).values()

        def var(j):
            return jnp.einsum("ni,ij,nj->n", j, cov, j)

        return out[0], out[1], tuple(var(j) for j in jac[1]), tuple(var(j) for j in jac[0])

    return moments


def conditional_draws(model: Model):
    """``(draws, joint, blocks) -> (means, sds)``: the conditional mean and sd of the new values
    at every draw (per component, (draws, n)), in batches of 64."""
    values = _conditional_values(model)

    def over_draws(draws, joint, blocks):
        (out,) = jax.lax.map(lambda x: values(x, joint, blocks), draws, batch_size=64).values()
        return out

    return over_draws


def _noise_covariance(model: Model):
    return model.noise_covariance


def joint_blocks(model: Model, at, given, new):
    """``(joint data, Blocks, number of given measurements used)`` for predicting ``new`` given
    ``given`` (one kind's data, ``model`` a one-term model), the groups found from the noise
    covariance's pattern at the parameters ``at``; None where no given value shares an error
    with a new one."""
    (term,) = model.terms
    kind = term.kind
    joint = model.check_data({term.key: kind.concatenate([given, new])}, "predict")
    cov = model_program(_noise_covariance, model)(jnp.asarray(at), joint)[term.key]
    n, c = kind.num_measurements(joint[term.key]), len(kind.components)
    blocks = _blocks(np.asarray(cov), kind.num_measurements(given), n, c)
    num = int(np.sum(blocks.given_mask)) // c
    if num == 0:
        return None
    return joint, Blocks(*(jnp.asarray(b) for b in blocks)), num
