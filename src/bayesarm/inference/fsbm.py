"""First-order second-moment Bayesian update (FSBM, Gilbert), paper eqs. (15)-(20).

The log-likelihood (not the posterior) is expanded to second order at an expansion point
``x*``, normally its maximum (the MLE), and combined with the Gaussian prior::

    Sigma_pos = (Sigma_pri^-1 - H)^-1                                        (20)
    mu_pos    = Sigma_pos (Sigma_pri^-1 mu_pri - H x* + g)                   (19)

with ``g``, ``H`` the exact gradient and Hessian of the log-likelihood at ``x*`` (JAX autodiff).
Eq. (19) prints ``- g``; the stationary point of the quadratic expansion has ``+ g``. At the MLE
``g = 0`` and the two agree; away from it only ``+ g`` gives the exact posterior of a quadratic
log-likelihood, which is what the tests check.

**The noise levels' expansion** (``expansion="marginal"``, engine ``fsbm-marginal``). At the MLE
a noise level ignores the ``p`` parameters fitted to the same residuals (``E sigma_mle^2 =
(n - p) / n sigma^2``), so FSBM's noise levels come out low by about ``p / 2n`` in log sd, a
large fraction of their sd when there are few residuals per parameter (tracker points). The
marginal expansion adds to the log-likelihood the Laplace correction for integrating the
kinematic, placement and random parameters ``theta`` out at fixed noise levels ``eta``::

    l_m(x) = l(x) - 1/2 log det(J_w^T J_w + P_theta)

(``J_w``: the Jacobian in ``theta`` of the residuals whitened by the error model, at ``x``'s
``theta`` held fixed; ``P_theta`` the prior precision of ``theta``: the Laplace approximation of
the noise levels' marginal posterior, Cox-Reid's adjustment; for one kind of iid errors and a
flat prior exactly REML's ``-(m - p) lambda``). FSBM then expands ``l_m`` at its maximum
(``theta`` at the least-squares solution given ``eta``, ``eta`` at its marginal mode), found
from the MLE by a climb in the noise levels judged by ``l_m``'s value
(:func:`~bayesarm.inference.mle.climb`: ``l_m`` need not be concave there, e.g. two levels at
their floor trading against each other, where Newton's steps stall), then Newton's steps in
every parameter.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import jax.scipy.linalg
import numpy as np

from bayesarm.compilation import model_program
from bayesarm.errors import DataError, NumericalError, as_float64, expect, one_of, positive
from bayesarm.inference.expansion import (
    boundary_mode,
    expansion_point,
    floored_levels,
    random_mode,
    with_random_prior,
)
from bayesarm.inference.mle import climb, fit_mle, newton_polish
from bayesarm.model.model import Model, check_model, compiled
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = [
    "EXPANSIONS",
    "boundary_mode",
    "fit_fsbm",
    "floored_levels",
    "fsbm_expansion",
    "fsbm_moments",
    "fsbm_update",
    "kinematic_prior_precision",
    "marginal_grad_hessian",
    "marginal_grad_hessian_fn",
    "marginal_log_likelihood",
    "marginal_value",
    "marginal_value_fn",
]

#: Where FSBM expands the log-likelihood: at the MLE (the paper's), or at the maximum of the
#: marginally adjusted log-likelihood (noise levels that account for the fitted parameters).
EXPANSIONS = {"mle": "fsbm", "marginal": "fsbm-marginal"}


def fsbm_moments(g, h, expansion_point, prior_mean, prior_precision):
    """Eqs. (19)-(20) in JAX (traceable, vmappable): ``(mean, cov, positive_definite)``.

    ``positive_definite`` is False (and ``mean``, ``cov`` NaN) when ``Sigma_pri^-1 - H`` is not
    positive definite. :func:`fsbm_update` and the vectorised validation both use this.
    """
    h = 0.5 * (h + h.T)
    precision = prior_precision - h
    chol = jnp.linalg.cholesky(precision)
    ok = jnp.all(jnp.isfinite(chol))
    cov = jax.scipy.linalg.cho_solve((chol, True), jnp.eye(h.shape[0]))
    cov = 0.5 * (cov + cov.T)
    mean = cov @ (prior_precision @ prior_mean - h @ expansion_point + g)
    return mean, cov, ok


_fsbm_moments_jit = jax.jit(fsbm_moments)


def fsbm_update(
    grad_hessian_fn: Callable,
    prior: Prior,
    expansion_point,
    *,
    engine: str = "fsbm",
    normalisation: str | None = None,
) -> Posterior:
    """The FSBM posterior from the log-likelihood's gradient and Hessian at ``expansion_point``.

    Parameters
    ----------
    grad_hessian_fn : callable
        ``x -> (g, H)``, gradient (p,) and Hessian (p, p) of the log-likelihood at ``x``.
    prior : Prior
        Gaussian prior over the same p parameters.
    expansion_point : (p,) array
        ``x*``; the MLE in the paper's method.

    Raises
    ------
    NumericalError
        If ``g`` or ``H`` is not finite, or ``Sigma_pri^-1 - H`` is not positive definite (the
        expansion point is not near a maximum in some direction the prior does not pin down).
    """
    if not callable(grad_hessian_fn):
        raise DataError(f"fsbm_update: grad_hessian_fn must be a function, got {grad_hessian_fn!r}")
    expect(prior, Prior, "fsbm_update: prior", "bayesarm.make_prior(model, ...)")
    start = time.perf_counter()
    x_star = as_float64(expansion_point, "fsbm_update: expansion_point")
    if x_star.shape != prior.mean.shape:
        raise DataError(
            f"fsbm_update: expansion_point has shape {x_star.shape}, the prior {prior.mean.shape}"
        )
    g, h = (np.asarray(v, dtype=np.float64) for v in grad_hessian_fn(x_star))
    p = x_star.shape[0]
    if g.shape != (p,) or h.shape != (p, p):
        raise DataError(f"gradient/Hessian shapes {g.shape}, {h.shape} do not match ({p},)")
    if not (np.all(np.isfinite(g)) and np.all(np.isfinite(h))):
        raise NumericalError("FSBM: the log-likelihood's gradient or Hessian is not finite")
    h = 0.5 * (h + h.T)
    mean, cov, ok = (
        np.asarray(v) for v in _fsbm_moments_jit(g, h, x_star, prior.mean, prior.precision)
    )
    if not ok:
        eig = np.linalg.eigvalsh(prior.precision - h)
        raise NumericalError(
            f"FSBM: posterior precision Sigma_pri^-1 - H is not positive definite (smallest "
            f"eigenvalue {eig[0]:.3g}); the expansion point is not a maximum of the likelihood"
        )
    sd = np.sqrt(np.diag(cov))
    info_eig = np.linalg.eigvalsh(-h * np.outer(sd, sd))
    return Posterior(
        names=prior.names,
        mean=mean,
        cov=cov,
        engine=engine,
        normalisation=normalisation,
        layout=prior.layout,
        diagnostics={
            "expansion_point": x_star.tolist(),
            "gradient_at_expansion": g.tolist(),
            "likelihood_information_eigenvalues": info_eig.tolist(),
            "seconds": time.perf_counter() - start,
        },
    )


def check_prior(model: Model, prior: Prior) -> None:
    """Raise DataError unless ``prior`` is over ``model``'s parameters, in its order."""
    if not isinstance(prior, Prior):
        raise DataError(f"expected a bayesarm Prior, got {type(prior).__name__}")
    if prior.names != model.names:
        raise DataError(
            f"the prior is over {prior.names}, the model's parameters are {model.names}"
        )


def check_gaussian(model: Model, belief: Posterior, role: str) -> None:
    """Raise DataError unless ``belief`` is a Gaussian (mean and covariance) over ``model``'s
    parameters: what Laplace starts from and NUTS whitens by (``role``, for the message)."""
    if not isinstance(belief, Posterior):
        raise DataError(f"{role}: expected a Posterior, got {type(belief).__name__}")
    if belief.names != model.names:
        raise DataError(f"{role} is over {belief.names}, the model's parameters are {model.names}")
    if belief.cov is None:
        raise DataError(f"{role} must be a Gaussian (mean and covariance), e.g. FSBM's result")


def _correction_fn(model: Model):
    """``(x, data, theta_precision) -> (c, d c / d eta, d^2 c / d eta^2)`` of the correction
    ``c(eta) = -1/2 log det(J_w^T J_w + P_theta)``, with ``J_w = W(eta) J``: the residuals'
    Jacobian ``J`` in ``theta`` at ``x`` (computed once, no derivative in ``eta``), whitened by
    the error model's linear map (:meth:`Model.whiten`) at the noise levels ``eta``. The
    kinematics are differentiated once, not three times."""
    idx = jnp.asarray(model.layout.kind_indices("kinematic", "placement", "random"))
    noise = jnp.asarray(model.layout.kind_indices("noise"))

    def run(x, data, theta_precision):
        jac = jax.jacfwd(lambda th: model.residuals(x.at[idx].set(th), data))(x[idx])

        def correction(eta):
            xe = x.at[noise].set(eta)
            columns = jax.vmap(lambda col: model.whiten(col, xe, data), in_axes=-1, out_axes=-1)
            leaves = jax.tree_util.tree_leaves(columns(jac))
            jw = jnp.concatenate([leaf.reshape(-1, idx.shape[0]) for leaf in leaves])
            return -0.5 * jnp.linalg.slogdet(jw.T @ jw + theta_precision)[1]

        eta = x[noise]
        return correction(eta), jax.grad(correction)(eta), jax.hessian(correction)(eta)

    return run


def marginal_log_likelihood(model: Model, x, data, theta_precision):
    """``l(x) - 1/2 log det(J_w^T J_w + P_theta)`` (see the module's description), JAX, the
    correction's ``theta`` held at ``x``'s: ``theta_precision`` is the prior precision of the
    kinematic, placement and random parameters, in layout order."""
    data = model.check_data(data)
    c, _, _ = _correction_fn(model)(jnp.asarray(x), data, jnp.asarray(theta_precision))
    return model.log_likelihood(jnp.asarray(x), data) + c


def marginal_value(model: Model, x, data, theta_precision):
    """:func:`marginal_log_likelihood` of checked ``data``, JAX (traceable, vmappable)."""
    return model.log_likelihood(x, data) + _correction_fn(model)(x, data, theta_precision)[0]


def _marginal_value(model: Model):
    return functools.partial(marginal_value, model)


def marginal_value_fn(model: Model):
    """``(x, data, theta_precision) -> value`` of :func:`marginal_log_likelihood`, compiled:
    what the climb to its maximum judges steps by (:func:`bayesarm.inference.mle.climb`)."""
    return model_program(_marginal_value, model)


def kinematic_prior_precision(model: Model, prior: Prior) -> np.ndarray:
    """The prior precision of the kinematic, placement and random parameters (given the noise
    levels)."""
    idx = model.layout.kind_indices("kinematic", "placement", "random")
    return np.asarray(prior.precision)[np.ix_(idx, idx)]


def marginal_grad_hessian(model: Model, x, data, theta_precision):
    """Gradient and Hessian of :func:`marginal_log_likelihood` in JAX (traceable, vmappable):
    the log-likelihood's plus the correction's in the noise block."""
    g, h = model.grad_hessian(x, data)
    _, gc, hc = _correction_fn(model)(x, data, theta_precision)
    noise = jnp.asarray(model.layout.kind_indices("noise"))
    return g.at[noise].add(gc), h.at[noise[:, None], noise[None, :]].add(hc)


def _marginal_grad_hessian(model: Model):
    return functools.partial(marginal_grad_hessian, model)


def marginal_grad_hessian_fn(model: Model):
    """``(x, data, theta_precision) -> (g, H)`` of :func:`marginal_log_likelihood`, compiled
    for a few calls per fit."""
    return model_program(_marginal_grad_hessian, model)


def fit_fsbm(
    model: Model,
    data,
    prior: Prior,
    *,
    mle: Posterior | None = None,
    expansion: str = "mle",
    gtol: float = 1e-6,
) -> Posterior:
    """FSBM on a model's data: eqs. (15)-(20) with the exact gradient and Hessian of the model's
    log-likelihood, expanded at the MLE (computed if not given; the paper's method), or, with
    ``expansion="marginal"``, of the marginally adjusted log-likelihood at its maximum, found
    by a climb in the noise levels from the MLE and Newton steps (engine ``fsbm-marginal``; see
    the module's description).

    Raises
    ------
    DataError
        For an unknown expansion, or the marginal one with the "paper" normalisation.
    NumericalError
        If a fit does not converge or the posterior precision is not positive definite.
    """
    check_model(model, "fit_fsbm")
    check_prior(model, prior)
    one_of(expansion, EXPANSIONS, "fit_fsbm: expansion")
    positive(gtol, "fit_fsbm: gtol")
    if expansion == "marginal" and model.normalisation != "gaussian":
        raise DataError(
            "the marginal expansion is defined for the gaussian likelihood normalisation only"
        )
    data = model.check_data(data)
    if mle is None:
        mle = fit_mle(model, data)
    elif not isinstance(mle, Posterior):
        raise DataError(
            f"fit_fsbm: mle: expected a Posterior (fit_mle's), got {type(mle).__name__}"
        )
    elif mle.names != model.names:
        raise DataError(f"the MLE given is over {mle.names}, the model's are {model.names}")
    grad_hessian, x, note = fsbm_expansion(model, data, prior, mle, expansion, gtol)
    post = fsbm_update(
        grad_hessian,
        prior,
        x,
        engine=EXPANSIONS[expansion],
        normalisation=model.normalisation,
    )
    return dataclasses.replace(post, diagnostics={**post.diagnostics, **note})


def fsbm_expansion(model: Model, data, prior: Prior, mle: Posterior, expansion: str, gtol: float):
    """``(grad_hessian, x*, notes)``: what :func:`fit_fsbm` expands (the log-likelihood, or the
    marginally adjusted one), where (the MLE, the random effects at their mode, floored noise
    levels at theirs), and the diagnostics that say so; ``data`` checked, ``mle`` given. FSBM's
    posterior is :func:`fsbm_update` of them: what depends on the prior beyond the update (the
    expansion point) is all here."""
    if expansion == "mle":
        compiled_gh = compiled(model).grad_hessian

        def grad_hessian(x, d=data):
            return compiled_gh(jnp.asarray(x), d)

        noise_gh = compiled(model).noise_grad_hessian

        def mode_grad_hessian(x, d=data):  # the boundary mode moves noise levels only
            return noise_gh(jnp.asarray(x), d)

        x, steps = mle.mean, None
        if model.held_by_fits.any():
            x, steps = random_mode(model, grad_hessian, x, data, prior, gtol)
    else:
        fn = marginal_grad_hessian_fn(model)
        p = jnp.asarray(kinematic_prior_precision(model, prior))

        def grad_hessian(x, d=data):
            return fn(jnp.asarray(x), d, p)

        mode_grad_hessian = grad_hessian
        value = marginal_value_fn(model)
        start = mle.mean
        if model.held_by_fits.any():  # the effects at their mode first, as at the MLE: Newton
            compiled_gh = compiled(model).grad_hessian  # from zero did not reach it (pr2-mocap)
            start, _ = random_mode(
                model, lambda x, d: compiled_gh(jnp.asarray(x), d), start, data, prior, gtol
            )
        start = climb(
            lambda x, d: value(x, d, p),
            grad_hessian,
            start,
            data,
            free=model.layout.kind_indices("noise"),
            lower=model.lower_bounds,
        )
        x, _, _, ok, gmax, steps, _ = newton_polish(
            with_random_prior(model, grad_hessian, prior),
            start,
            data,
            gtol=gtol,
            max_steps=20,
            lower=model.lower_bounds,
        )
        if not bool(ok):
            raise NumericalError(
                f"FSBM (marginal expansion): the adjusted log-likelihood's maximum was not "
                f"found (scaled gradient {float(gmax):.2e} after {steps} Newton steps from the "
                "MLE)"
            )
    x, note = expansion_point(model, mode_grad_hessian, x, data, prior)
    if steps is not None:
        note["newton_steps_from_mle"] = int(steps)
    return grad_hessian, x, note
