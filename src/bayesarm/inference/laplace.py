"""The Laplace approximation at the posterior mode ("laplace-map"), next to FSBM.

FSBM (:mod:`bayesarm.inference.fsbm`) expands the log-likelihood at its maximum, the MLE, and adds
the
prior. The usual Laplace approximation expands the log posterior at ITS maximum, the mode (MAP).
Both are eqs. (19)-(20) with a different expansion point: at the mode, the gradient of the
log-likelihood equals ``Sigma_pri^-1 (x - mu_pri)``, eq. (19) returns the mode itself and eq. (20)
the inverse curvature of the log posterior there. So this module only finds the mode and hands it
to :func:`bayesarm.inference.fsbm.fsbm_update`.

The mode is found by Newton's method (optimistix) on the gradient of the log posterior, in
coordinates whitened by a nearby Gaussian (FSBM's), starting at its mean; the result is accepted
only if that gradient is below ``gtol`` and the curvature is negative definite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from bayesarm.compilation import model_program
from bayesarm.errors import NumericalError
from bayesarm.inference.fsbm import check_gaussian, check_prior, fsbm_update
from bayesarm.model.model import Model, check_model, compiled
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior

__all__ = ["fit_laplace_map", "map_fn"]


def map_fn(model: Model, *, gtol: float = 1e-6, max_steps: int = 50, globalise: bool = False):
    """The posterior mode as a JAX function, ``(data, prior_mean, prior_precision, x0, chol0)
    -> (x, ok)``.

    ``x0``, ``chol0``: start and whitening (a Gaussian near the posterior, e.g. FSBM's mean and
    Cholesky factor). ``ok``: finite values and the whitened gradient of the log posterior
    below ``gtol``. Eqs. (19)-(20) then take the log-likelihood's gradient and Hessian at ``x``.
    ``globalise``: first descend the negative log posterior by BFGS with a line search (for a
    start far from the mode, where Newton's steps on the gradient can run away: a noise level
    whose likelihood is flat at the MLE, whose FSBM belief is then its prior). Traceable and
    vmappable; not jitted here.
    """
    solver = optx.Newton(rtol=1e-10, atol=1e-9)
    loglik = model.log_likelihood

    def fit(data, prior_mean, prior_precision, x0, chol0):
        def log_post(u, d):
            x = x0 + chol0 @ u
            r = x - prior_mean
            return loglik(x, d) - 0.5 * r @ prior_precision @ r

        def grad_log_post(u, d):
            return jax.grad(log_post)(u, d)

        u0 = jnp.zeros_like(x0)
        if globalise:
            u0 = optx.minimise(
                lambda u, d: -log_post(u, d),
                optx.BFGS(rtol=1e-10, atol=1e-10),
                u0,
                args=data,
                max_steps=500,
                throw=False,
            ).value
        sol = optx.root_find(
            grad_log_post,
            solver,
            u0,
            args=data,
            max_steps=max_steps,
            throw=False,
        )
        x = x0 + chol0 @ sol.value
        gmax = jnp.max(jnp.abs(grad_log_post(sol.value, data)))
        finite = jnp.all(jnp.isfinite(x)) & jnp.isfinite(gmax)
        # The solver's own success needs |gradient| < atol, which float64 rounding of the
        # gradient (precise data) can deny at 1e-9; what matters is this test.
        ok = finite & (gmax < gtol)
        return x, ok

    return fit


def _map_program(model: Model, globalise: bool = False):
    return model_program(map_fn, model, globalise=globalise)


def fit_laplace_map(model: Model, data, prior: Prior, *, init: Posterior) -> Posterior:
    """The Laplace approximation at the posterior mode of a model's data.

    ``init`` is a Gaussian near the posterior (FSBM's result) to start from and whiten by.

    Raises
    ------
    NumericalError
        If the mode is not found or the curvature there is not negative definite.
    """
    check_model(model, "fit_laplace_map")
    check_prior(model, prior)
    check_gaussian(model, init, "the start of the Laplace approximation (init)")
    data = model.check_data(data)
    args = (
        data,
        jnp.asarray(prior.mean),
        jnp.asarray(prior.precision),
        jnp.asarray(init.mean),
        jnp.asarray(np.linalg.cholesky(init.cov)),
    )
    x, ok = _map_program(model)(*args)
    if not bool(ok):  # Newton from the start ran away: descend first, then Newton
        x, ok = _map_program(model, globalise=True)(*args)
    if not bool(ok):
        raise NumericalError(
            "Laplace: the posterior mode was not found (Newton did not converge, from the start "
            "nor after a BFGS descent)"
        )
    grad_hessian = compiled(model).grad_hessian
    return fsbm_update(
        lambda v: grad_hessian(jnp.asarray(v), data),
        prior,
        np.asarray(x),
        engine="laplace-map",
        normalisation=model.normalisation,
    )
