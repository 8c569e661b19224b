"""Where FSBM expands the log-likelihood, beyond the MLE itself.

- Noise levels with a floor (:func:`floored_levels`): their likelihood is flat below the floor,
  so they are expanded at their conditional posterior mode (:func:`boundary_mode`), where the
  likelihood has the curvature the flat boundary lacks.
- Random effects (measurement sessions, :mod:`bayesarm.model.sessions`): a fit from data alone
  holds them at zero; FSBM expands at the maximum of the likelihood times their prior
  (:func:`random_mode`), where the expansion is a good one in their directions too.
- Which expansion (:func:`choose_expansion`, ``expansion="auto"``): the MLE (the paper's) where
  its noise levels are nearly unbiased, the marginal one (``fsbm-marginal``) where they are not:
  values that are not independent (a seating's sd, fitted like a variance component, is biased
  low at the MLE: docs/models.md's regime table; a point's coordinates under Student-t errors)
  or few values per parameter (``E sigma_mle^2 = (n - p) / n
  sigma^2``; docs/validation.md).
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from bayesarm.errors import NumericalError
from bayesarm.inference.mle import newton_polish
from bayesarm.inference.regression import random_mode_program
from bayesarm.model.model import Model
from bayesarm.model.priors import Prior

__all__ = [
    "FEW_RESIDUALS_FACTOR",
    "boundary_mode",
    "choose_expansion",
    "expansion_point",
    "few_values",
    "floored_levels",
    "random_effects_prior",
    "random_mode",
    "values_and_parameters",
    "with_random_prior",
]

#: Below this ``sqrt((n - p) / n)`` (the MLE noise level's expected shortfall: 5 %) a kind has
#: few values per parameter: the MLE's sds are too narrow by as much.
FEW_RESIDUALS_FACTOR = 0.95


def values_and_parameters(model: Model, data) -> dict[str, tuple[int, int]]:
    """Per kind: how many values the data hold, and how many parameters fitted to them move
    them (random effects, which their prior ties, not counted)."""
    held = {n for n, h in zip(model.names, model.held_by_fits, strict=True) if h}
    return {
        t.key: (int(t.kind.num_values(data[t.key])), len(set(model.reads(t)) - held))
        for t in model.terms
    }


def few_values(model: Model, data) -> dict[str, tuple[int, int, float]]:
    """The kinds with few values per parameter: ``{key: (n, p, factor)}`` where the MLE noise
    level's expected shortfall ``factor = sqrt((n - p) / n)`` is below
    :data:`FEW_RESIDUALS_FACTOR` (every FSBM sd at the MLE is too narrow by as much)."""
    out = {}
    for key, (n, p) in values_and_parameters(model, data).items():
        factor = math.sqrt(max(n - p, 0) / n)
        if factor < FEW_RESIDUALS_FACTOR:
            out[key] = (n, p, factor)
    return out


def choose_expansion(model: Model, data) -> tuple[str, str]:
    """``("mle" | "marginal", why)``: the expansion ``expansion="auto"`` takes (the module's
    description). The paper's normalisation has the MLE's only."""
    if model.normalisation != "gaussian":
        return "mle", "the paper's likelihood normalisation"
    correlated = [t.key for t in model.terms if not t.noise_model.independent]
    if correlated:
        names = ", ".join(f"{model.error_models[k]} errors of {k}" for k in correlated)
        return "marginal", f"{names} (values not independent): their levels are biased at the MLE"
    for key, (n, p, factor) in few_values(model, data).items():
        return "marginal", (
            f"{n} {key} values for {p} parameters: the MLE's noise level is low by "
            f"~{100 * (1 - factor):.0f} %"
        )
    return "mle", "independent errors and many values per parameter"


def boundary_mode(
    grad_hessian, x, data, active, prior: Prior, lower, *, gtol: float = 1e-6, max_steps: int = 60
):
    """The expansion point for parameters whose likelihood is flat below a floor (``active``,
    (p,) or (n, p) bool: :func:`floored_levels`): those move to the mode of the log posterior
    along them, the others held at ``x``; ``(x*, ok)``, NumPy, one estimate or a batch. There
    the likelihood has the curvature the flat boundary lacks, so eqs. (19)-(20) see how fast it
    falls above the floor; at the bound FSBM would return the prior for such a level, whatever
    the data say against it.

    Newton steps on the active block, capped at one prior sd, projected onto the bounds,
    falling back to the prior's scaled gradient where the block's curvature is not negative,
    halved where the directional derivative changes sign and grows (a step past a steep edge).
    Converged where every active gradient of the log posterior is below ``gtol`` times its
    curvature (or points out at the bound)."""
    x = np.array(x, dtype=np.float64)
    active = np.asarray(active, bool)
    lower = np.broadcast_to(np.asarray(lower, dtype=np.float64), x.shape)
    mean, precision = np.asarray(prior.mean), np.asarray(prior.precision)
    prior_sd = 1.0 / np.sqrt(np.diag(precision))
    eye = np.eye(x.shape[-1])

    def gradients(point):
        g, h = (np.asarray(v) for v in grad_hessian(jnp.asarray(point), data))
        gp = g - (point - mean) @ precision
        return np.where(active, gp, 0.0), h - precision

    def converged(point, gp, hp):
        curv = np.maximum(-np.diagonal(hp, axis1=-2, axis2=-1), 1e-300)
        scaled = np.abs(gp) / np.sqrt(curv)
        out = (point <= lower + 1e-9) & (gp <= 0.0)
        return np.all(np.where(active & ~out, scaled <= gtol, True), axis=-1)

    gp, hp = gradients(x)
    ok = converged(x, gp, hp)
    for _ in range(max_steps):
        if np.all(ok):
            break
        held = ~(active[..., :, None] & active[..., None, :])
        block = np.where(held, 0.0, hp) - eye * ~active[..., None, :]
        with np.errstate(all="ignore"):
            step = -np.linalg.solve(block, gp[..., None])[..., 0]
        ascent = np.sum(step * gp, axis=-1) > 0
        fallback = gp / np.diag(precision)
        step = np.where((ascent & np.all(np.isfinite(step), axis=-1))[..., None], step, fallback)
        size = np.max(np.abs(step) / prior_sd, axis=-1, keepdims=True)
        step = np.where(ok[..., None], 0.0, step / np.maximum(size, 1.0))
        for _halving in range(30):
            trial = np.maximum(x + step, lower)
            gp2, hp2 = gradients(trial)
            past = (np.sum(step * gp2, axis=-1) < 0) & (
                np.linalg.norm(gp2 * prior_sd, axis=-1) > np.linalg.norm(gp * prior_sd, axis=-1)
            )
            if not np.any(past):
                break
            step = np.where(past[..., None], 0.5 * step, step)
        x, gp, hp = trial, gp2, hp2
        ok = converged(x, gp, hp)
    return x, ok


def floored_levels(model: Model) -> np.ndarray:
    """(p,) bool: the noise levels with a floor (a finite :attr:`Model.lower_bounds`), whose
    likelihood is not locally quadratic: it falls above the floor and is flat below. Expanded
    at the MLE, FSBM extrapolates that fall into the plateau (a level at the edge comes out too
    high, one at the bound comes back as its prior, wherever the likelihood falls), so FSBM
    expands them at their conditional posterior mode (:func:`boundary_mode`)."""
    noise = np.zeros(model.num_params, bool)
    noise[model.layout.kind_indices("noise")] = True
    return noise & np.isfinite(model.lower_bounds)


def with_random_prior(model: Model, grad_hessian, prior: Prior):
    """``grad_hessian`` plus the prior's log density in the random effects (their prior ties
    them; the other parameters keep the likelihood alone): what a fit of random effects
    maximises (Lee and Nelder's h-likelihood). The same function where there are none. One
    point (p,) or a batch (n, p)."""
    idx = model.layout.kind_indices("random")
    if not idx.size:
        return grad_hessian
    mean = np.asarray(prior.mean)[idx]
    precision = np.linalg.inv(np.asarray(prior.cov)[np.ix_(idx, idx)])

    def with_prior(x, data):
        g, h = (np.array(v) for v in grad_hessian(x, data))
        g[..., idx] -= (np.asarray(x)[..., idx] - mean) @ precision.T
        h[..., idx[:, None], idx[None, :]] -= precision
        return g, h

    return with_prior


def random_effects_prior(model: Model, prior: Prior) -> tuple[np.ndarray, np.ndarray]:
    """``(mean, sd)`` of the random effects' prior (independent), in layout order."""
    idx = model.layout.kind_indices("random")
    return np.asarray(prior.mean)[idx], np.sqrt(np.diag(np.asarray(prior.cov))[idx])


def random_mode(model: Model, grad_hessian, x, data, prior: Prior, gtol: float):
    """``(x*, steps)``: from the MLE (random effects at zero), the maximum of the
    log-likelihood plus the random effects' log prior (:func:`with_random_prior`): there the
    likelihood's expansion is a good one in the effects' directions too (at the MLE, with
    effects the data call for held at zero, it need not even be concave). Levenberg-Marquardt
    rounds first (robust from afar), then exact Newton steps."""
    mean, sd = random_effects_prior(model, prior)
    x, _, _ = random_mode_program(model)(data, jnp.asarray(x), jnp.asarray(mean), jnp.asarray(sd))
    polished = newton_polish(
        with_random_prior(model, grad_hessian, prior),
        x,
        data,
        gtol=gtol,
        max_steps=20,
        lower=model.lower_bounds,
    )
    if not bool(polished.ok):
        raise NumericalError(
            f"FSBM: the random effects' mode was not found (scaled gradient "
            f"{float(polished.gmax):.2e} after {polished.steps} Newton steps from the MLE)"
        )
    return polished.x, polished.steps


def expansion_point(model: Model, grad_hessian, x, data, prior: Prior):
    """``x`` with the floored noise levels (:func:`floored_levels`) at their conditional
    posterior mode (:func:`boundary_mode`), and the diagnostics that say so. ``grad_hessian``
    need be right in the noise block only (:meth:`Model.noise_grad_hessian`)."""
    active = floored_levels(model)
    if not active.any():
        return np.asarray(x, dtype=np.float64), {}
    x_star, ok = boundary_mode(grad_hessian, x, data, active, prior, model.lower_bounds)
    names = [n for n, a in zip(model.names, active, strict=True) if a]
    if not bool(ok):
        raise NumericalError(
            f"FSBM: the posterior mode of {', '.join(names)} (noise levels with a floor) given "
            "the other parameters was not found"
        )
    return x_star, {"expanded_at_conditional_mode": names}
