"""Small dense linear algebra in plain JAX ops, batched over leading axes: Cholesky factors,
triangular solves and inverses, and a positive-definite solve.

Not ``jnp.linalg``: jaxlib's batched LAPACK kernels can deadlock XLA's CPU thread pool inside a
vmapped while loop (the validation suite's MLE, jaxlib 0.10). These are differentiable to any
order. Loops over a matrix's columns or rows are a ``lax.scan``: smaller programs than an
unrolled loop, which on CPU compile slower and run no faster. Meant for the small matrices of
noise models (a configuration's lengths, a noise block), ``K`` up to a few tens.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["cholesky", "forward_solve", "lower_inverse", "solve_pd"]


def cholesky(a):
    """Lower Cholesky factors of (..., K, K) symmetric positive definite matrices, column by
    column; NaN where a matrix is not positive definite."""
    k = a.shape[-1]
    rows = jnp.arange(k)

    def column(low, j):
        v = a[..., :, j] - jnp.einsum("...ik,...k->...i", low, low[..., j, :])
        pivot = jnp.sqrt(jnp.take(v, j, axis=-1))
        return low.at[..., :, j].set(jnp.where(rows >= j, v / pivot[..., None], 0.0)), None

    return jax.lax.scan(column, jnp.zeros_like(a), rows)[0]


def forward_solve(low, y):
    """``low^-1 y`` for lower-triangular (..., K, K) and (..., K), by forward substitution."""

    def row(z, i):
        dot = jnp.einsum("...k,...k->...", low[..., i, :], z)
        return z.at[..., i].set((jnp.take(y, i, axis=-1) - dot) / low[..., i, i]), None

    return jax.lax.scan(row, jnp.zeros_like(y), jnp.arange(y.shape[-1]))[0]


def lower_inverse(low):
    """``low^-1`` of lower-triangular (..., K, K) matrices (itself lower triangular): whitening
    by it is one matrix product, where :func:`forward_solve` is K dependent steps."""
    eye = jnp.eye(low.shape[-1], dtype=low.dtype)
    columns = forward_solve(low[..., None, :, :], jnp.broadcast_to(eye, low.shape))
    return jnp.swapaxes(columns, -1, -2)


def solve_pd(a, b):
    """``a^-1 b`` for symmetric positive definite (..., K, K) ``a`` and (..., K) ``b``; NaN
    where ``a`` is not positive definite."""
    inv = lower_inverse(cholesky(a))
    return jnp.einsum("...ji,...j->...i", inv, jnp.einsum("...ij,...j->...i", inv, b))
