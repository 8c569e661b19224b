"""Exact first and second derivatives of a model's log-likelihood (JAX, traceable).

:func:`grad_hessian` is what every engine's Newton steps, FSBM and Laplace use. For noise
models with correlated errors it goes by the chain rule through the residuals ``r(theta)``
(``theta``: every parameter but the noise levels ``v``) and the noise model's log-likelihood
``l(r, v)`` (:meth:`Model.noise_log_likelihood`)::

    g_theta = J^T dl/dr,     H_theta_theta = J^T (d2l/dr2) J + d2/dtheta2 [c . r(theta)]

with ``J = dr/dtheta`` (one forward-mode Jacobian) and ``c = dl/dr`` held: the kinematics are
differentiated twice in one scalar only, and the noise model (a Cholesky factor per seating
configuration) with as many tangents as there are parameters, never through the kinematics
(:func:`chain_rule_grad_hessian`). Where every kind's errors are independent the noise model is
cheap and ``jax.hessian`` of the whole log-likelihood compiles faster, so it is used there.
:func:`noise_grad_hessian` is the noise block's part alone (what boundary modes iterate on).
``benchmarks/bench_validation_stages.py`` times both under each error model. Functions take a
:class:`~bayesarm.model.model.Model` (which calls them: not imported here).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["chain_rule_grad_hessian", "grad_hessian", "noise_grad_hessian"]


def grad_hessian(model, x, data):
    """``(g, H)`` of ``model.log_likelihood`` at ``x``: ``jax.hessian`` where every kind's
    errors are independent, else :func:`chain_rule_grad_hessian` (equal to rounding; tested)."""
    if all(t.independent for t in model.terms):
        f = model.log_likelihood
        return jax.grad(f)(x, data), jax.hessian(f)(x, data)
    return chain_rule_grad_hessian(model, x, data)


def _leaf_products(a, b):
    """``sum over leaves of a_leaf^T b_leaf`` (a leaf (n, p), b's (n,) or (n, q))."""
    leaves = jax.tree_util.tree_leaves
    return sum(ai.T @ bi for ai, bi in zip(leaves(a), leaves(b), strict=True))


def chain_rule_grad_hessian(model, x, data):
    """``(g, H)`` of the log-likelihood by the chain rule through the residuals (see the
    module's description); for any model."""
    noise = np.asarray(model.layout.kind_indices("noise"))
    other = np.setdiff1d(np.arange(model.num_params), noise)

    def residuals(theta):
        return model.residuals(x.at[other].set(theta), data)

    def lik(res, v):
        return model.noise_log_likelihood(res, x.at[noise].set(v), data)

    theta, v = x[other], x[noise]
    r, jac = residuals(theta), jax.jacfwd(residuals)(theta)
    grad_r = jax.grad(lik, 0)
    c = grad_r(r, v)
    hvp = jax.vmap(lambda t: jax.jvp(lambda rr: grad_r(rr, v), (r,), (t,))[1], -1, -1)
    c_held = jax.lax.stop_gradient(c)
    curvature = jax.hessian(lambda th: _leaf_products(c_held, residuals(th)))(theta)
    h_tt = _leaf_products(jac, hvp(jac)) + curvature
    h_tv = _leaf_products(jac, jax.jacfwd(lambda vv: grad_r(r, vv))(v))
    g = jnp.zeros_like(x).at[other].set(_leaf_products(jac, c))
    g = g.at[noise].set(jax.grad(lik, 1)(r, v))
    h = (
        jnp.zeros((x.shape[0],) * 2, x.dtype)
        .at[np.ix_(other, other)]
        .set(0.5 * (h_tt + h_tt.T))
        .at[np.ix_(other, noise)]
        .set(h_tv)
        .at[np.ix_(noise, other)]
        .set(h_tv.T)
        .at[np.ix_(noise, noise)]
        .set(jax.hessian(lik, 1)(r, v))
    )
    return g, h


def noise_grad_hessian(model, x, data):
    """The gradient and Hessian of the log-likelihood in the noise levels only, the other
    parameters held at ``x`` (zero elsewhere; (p,), (p, p)): each kind's
    :meth:`NoiseModel.level_derivatives` (a few noise-level tangents, or a closed form), no
    derivative of the kinematics."""
    params = model.split(x)
    g, h = jnp.zeros_like(x), jnp.zeros((x.shape[0],) * 2, x.dtype)
    for t in model.terms:
        residuals = t.residuals(model.arm, params, data[t.key])
        _, gt, ht = t.noise_model.level_derivatives(
            t.kind, residuals, params[t.noise], data[t.key], model.normalisation
        )
        idx = np.arange(model.num_params)[model.layout.slice(t.noise)]
        g, h = g.at[idx].set(gt), h.at[np.ix_(idx, idx)].set(ht)
    return g, h
