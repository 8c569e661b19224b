"""How well a Gaussian (FSBM, the prior, ...) approximates a posterior known by draws (NUTS).

Metrics, per parameter and jointly:

- ``z_error``: (Gaussian mean - reference mean) / reference sd;
- ``sd_ratio``: Gaussian sd / reference sd;
- ``corr_diff_max``: max |correlation difference| over all pairs;
- ``w2``: 2-Wasserstein distance between the Gaussian and the moment-matched Gaussian of the
  draws, in coordinates standardised by the reference sds (0 = identical first two moments);
- ``kl``: KL(reference moments || Gaussian), nats;
- ``psis_khat``: Pareto k-hat of the importance weights exact/Gaussian with the Gaussian as the
  proposal (Yao et al. 2018: < 0.5 good, 0.5-0.7 acceptable, > 0.7 unreliable): this sees the
  exact posterior's shape, not only its moments.

:func:`gaussian_metrics` applied to two NUTS runs (the second as a "Gaussian" of its moments) gives
the Monte Carlo noise floor of the moment metrics.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from bayesarm.errors import DataError, count, expect
from bayesarm.inference.posterior_density import khat_from_log_weights
from bayesarm.model.posterior import Posterior

__all__ = [
    "THRESHOLDS",
    "agreement",
    "gaussian_metrics",
    "khat_from_log_weights",
    "moments",
    "psis_khat",
]

#: What "agrees" means in :func:`agreement`.
THRESHOLDS = {"z_error": 0.1, "sd_ratio": 0.1, "corr_diff_max": 0.1, "psis_khat": 0.5}


def moments(posterior: Posterior) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance: the Gaussian's own, or those of the draws."""
    if posterior.covariance is None:
        raise ValueError(f"{posterior.engine} result has neither draws nor a covariance")
    return posterior.mean, posterior.covariance


def gaussian_metrics(gaussian: Posterior, reference: Posterior) -> dict:
    """Moment metrics of ``gaussian`` against ``reference`` (see the module docstring)."""
    expect(gaussian, Posterior, "gaussian_metrics: gaussian")
    expect(reference, Posterior, "gaussian_metrics: reference")
    if gaussian.names != reference.names:
        raise DataError(f"parameters differ: {gaussian.names} vs {reference.names}")
    mu_g, cov_g = moments(gaussian)
    mu_r, cov_r = moments(reference)
    sd_g, sd_r = np.sqrt(np.diag(cov_g)), np.sqrt(np.diag(cov_r))
    corr_g, corr_r = cov_g / np.outer(sd_g, sd_g), cov_r / np.outer(sd_r, sd_r)
    scale = np.outer(sd_r, sd_r)
    a, b = cov_r / scale, cov_g / scale
    dm = (mu_g - mu_r) / sd_r
    root_a = scipy.linalg.sqrtm(a)
    cross = np.real(scipy.linalg.sqrtm(root_a @ b @ root_a))
    w2 = float(np.sqrt(max(dm @ dm + np.trace(a + b - 2 * cross), 0.0)))
    p = len(mu_r)
    b_inv_a = np.linalg.solve(b, a)
    kl = 0.5 * float(
        np.trace(b_inv_a) + dm @ np.linalg.solve(b, dm) - p - np.linalg.slogdet(b_inv_a)[1]
    )
    names = reference.names
    return {
        "z_error": dict(zip(names, dm.tolist(), strict=True)),
        "sd_ratio": dict(zip(names, (sd_g / sd_r).tolist(), strict=True)),
        "corr_diff_max": float(np.max(np.abs(corr_g - corr_r))),
        "w2": w2,
        "kl": kl,
    }


def psis_khat(
    rng_key,
    log_density_fn: Callable,
    gaussian: Posterior,
    *,
    num_draws: int = 4000,
    over_draws: bool = False,
) -> float:
    """Pareto k-hat of ``exp(log_density) / N(gaussian)`` for draws from the Gaussian.

    ``log_density_fn(x)`` is the unnormalised log posterior (normalisation does not affect
    k-hat); with ``over_draws``, ``log_density_fn(xs)`` takes every draw at once (a compiled
    program: :func:`bayesarm.inference.posterior_density.posterior_log_densities_fn`), else it
    is vectorised and compiled here.
    """
    from bayesarm.inference.nuts import check_key

    check_key(rng_key, "psis_khat")
    if not callable(log_density_fn):
        raise DataError(f"psis_khat: log_density_fn must be a function, got {log_density_fn!r}")
    count(num_draws, "psis_khat: num_draws", 2)
    expect(gaussian, Posterior, "psis_khat: gaussian", "a Gaussian belief, e.g. Calibration.fsbm")
    if not isinstance(over_draws, bool):
        raise DataError(f"psis_khat: over_draws must be true or false, got {over_draws!r}")
    mean, cov = moments(gaussian)
    chol = np.linalg.cholesky(cov)
    z = np.asarray(jax.random.normal(rng_key, (num_draws, len(mean))))
    x = jnp.asarray(mean + z @ chol.T)
    log_p = np.asarray(log_density_fn(x) if over_draws else jax.jit(jax.vmap(log_density_fn))(x))
    # log N(x; mean, cov) = -|z|^2 / 2 + const for x = mean + L z: exact however ill-conditioned
    # the covariance is (its eigenvalues span 1e-14 .. 1e-2 with um noise and rad angles).
    return khat_from_log_weights(log_p + 0.5 * np.sum(z * z, axis=1))


def agreement(metrics: dict, floor: dict | None = None, thresholds: dict | None = None) -> dict:
    """Per metric: does the Gaussian agree (within threshold, or within 3x the noise floor)?

    Returns ``{"agrees": {metric: bool or {name: bool}}, "statements": [sentences]}``.
    """
    t = dict(THRESHOLDS, **(thresholds or {}))
    agrees, statements = {}, []
    for kind, limit in (("z_error", t["z_error"]), ("sd_ratio", t["sd_ratio"])):
        per = {}
        for name, value in metrics[kind].items():
            dev = abs(value) if kind == "z_error" else abs(value - 1.0)
            noise = 0.0
            if floor is not None:
                f = floor[kind][name]
                noise = 3 * (abs(f) if kind == "z_error" else abs(f - 1.0))
            per[name] = dev <= max(limit, noise)
        agrees[kind] = per
        bad = [n for n, ok in per.items() if not ok]
        what = "means" if kind == "z_error" else "sds"
        if bad:
            statements.append(
                f"{what} differ for {', '.join(bad)}: "
                + ", ".join(
                    f"{n} {metrics[kind][n]:+.3f}"
                    if kind == "z_error"
                    else f"{n} x{metrics[kind][n]:.3f}"
                    for n in bad
                )
            )
        else:
            within = f"{limit:.2f} sd" if kind == "z_error" else f"{100 * limit:.0f} %"
            statements.append(f"{what} agree for every parameter (within {within})")
    agrees["corr_diff_max"] = metrics["corr_diff_max"] <= t["corr_diff_max"]
    statements.append(
        f"largest correlation difference {metrics['corr_diff_max']:.3f} "
        f"({'agrees' if agrees['corr_diff_max'] else 'differs'})"
    )
    if "psis_khat" in metrics:
        k = metrics["psis_khat"]
        agrees["psis_khat"] = k <= t["psis_khat"]
        label = "good" if k < 0.5 else ("acceptable" if k <= 0.7 else "unreliable")
        statements.append(
            f"PSIS k-hat {k:.2f}: the Gaussian is {label} as a proposal for the exact posterior"
        )
    return {"agrees": agrees, "statements": statements}
