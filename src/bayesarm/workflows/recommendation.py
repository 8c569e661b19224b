"""Which belief a calibration hands the user: FSBM's Gaussian where the exact posterior agrees
with it, NUTS's draws of the exact posterior where a cheap check says it does not.

The check is PSIS's Pareto k-hat of the exact posterior against FSBM's Gaussian (Yao, Vehtari,
Simpson and Gelman 2018, "Yes, but did it work?"): draws from the Gaussian weighted by the exact
posterior density over the Gaussian's. Above 0.7 the weights are so heavy-tailed that no
practical number of draws estimates the posterior's expectations from the Gaussian, and the
Gaussian's own moments are then not the posterior's either. It costs one compiled, vectorised
log density over ``num_khat_draws`` draws: little next to the calibration. Reported with it, as
context rather than as separate tests: the values per parameter of each kind and the low bias of
the MLE noise level that so few values imply (``sqrt((n - p) / n)``), in sds of that level; both
act through the k-hat they cause, which measures their effect on this posterior.

``exact``:

- ``"auto"`` (the CLI's default): a Gaussian the check rejects is replaced by NUTS (shorter runs
  than `bayesarm compare`'s); ``recommended`` is ``"nuts"`` when that run passes its diagnostics
  (R-hat, ESS, divergences: :func:`~bayesarm.inference.diagnostics.mcmc_diagnostics`), None
  when neither belief passes (said in the warnings);
- ``"always"``: NUTS whatever the check says, recommended where it passes (the exact posterior
  is the one to believe);
- ``"never"``: the check only; a rejected Gaussian is still reported (recommended None, warned).
"""

from __future__ import annotations

import dataclasses
import math

from bayesarm.errors import DataError, check_seed, count
from bayesarm.inference.expansion import values_and_parameters
from bayesarm.workflows.calibration import Calibration

__all__ = ["EXACT", "KHAT_LIMIT", "recommend", "summary_line"]

#: Pareto k-hat above which a Gaussian is no approximation of the posterior (Yao et al. 2018).
KHAT_LIMIT = 0.7

#: What ``recommend`` may do about a rejected Gaussian (see the module docstring).
EXACT = ("auto", "always", "never")


def _values_per_parameter(cal: Calibration) -> dict:
    """Per kind: values, parameters that move them, and the MLE noise level's expected low bias
    ``1 - sqrt((n - p) / n)`` in sds of the level (``sd(log sigma) ~ 1 / sqrt(2 n)``)."""
    out = {}
    for key, (n, p) in values_and_parameters(cal.model, cal.data).items():
        bias = -0.5 * math.log(max(n - p, 1) / n)  # in log sigma
        out[key] = {
            "values": n,
            "parameters": p,
            "values_per_parameter": n / p,
            "noise_level_bias_sds": bias * math.sqrt(2.0 * n),
        }
    return out


def recommend(
    cal: Calibration,
    *,
    exact: str = "auto",
    seed: int = 0,
    num_chains: int = 4,
    num_warmup: int = 500,
    num_samples: int = 500,
    num_khat_draws: int = 2000,
) -> Calibration:
    """``cal`` with a recommendation (:attr:`Calibration.recommendation`) and, where it sampled,
    the exact posterior (:attr:`Calibration.nuts`); its warnings say why. See the module
    docstring for ``exact``; the NUTS options as in :func:`bayesarm.compare`.

    Raises
    ------
    DataError
        On bad options.
    """
    import jax

    from bayesarm.analysis.agreement import psis_khat
    from bayesarm.inference.nuts import check_nuts_options
    from bayesarm.inference.posterior_density import posterior_log_densities_fn

    if not isinstance(cal, Calibration):
        raise DataError(f"recommend: cal must be a Calibration (bayesarm.calibrate), got {cal!r}")
    if exact not in EXACT:
        raise DataError(f"recommend: exact must be one of {', '.join(EXACT)}, got {exact!r}")
    seed = check_seed(seed)
    count(num_khat_draws, "num_khat_draws", 100)
    check_nuts_options(num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples)
    khat_key, nuts_key = jax.random.split(jax.random.PRNGKey(seed))
    log_densities = posterior_log_densities_fn(cal.model, cal.prior)
    khat = psis_khat(
        khat_key,
        lambda xs: log_densities(xs, cal.data),
        cal.fsbm,
        num_draws=num_khat_draws,
        over_draws=True,
    )
    rejected = not khat <= KHAT_LIMIT  # inf or NaN: rejected
    checks = {
        "psis_khat": khat if math.isfinite(khat) else None,
        "khat_limit": KHAT_LIMIT,
        "num_khat_draws": int(num_khat_draws),
        "kinds": _values_per_parameter(cal),
    }
    engine = cal.fsbm.engine
    reasons = []
    if rejected:
        reasons.append(
            f"PSIS k-hat of {engine}'s Gaussian against the exact posterior is {khat:.2f} (above "
            f"{KHAT_LIMIT}: its mean and sds are not the posterior's)"
        )
    nuts = None
    if exact == "always" or (exact == "auto" and rejected):
        options = dict(num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples)
        nuts, diag = cal.exact_posterior(nuts_key, **options)
        checks["nuts"] = {
            key: diag.get(key)
            for key in ("trustworthy", "problems", "rhat_max", "ess_bulk_min", "divergences")
        }
        checks["nuts"].update(options)
        if not diag["trustworthy"]:
            reasons.append("the NUTS run fails its diagnostics: " + "; ".join(diag["problems"]))
    trusted_nuts = nuts is not None and checks["nuts"]["trustworthy"]
    belief = "nuts" if trusted_nuts else (None if rejected else "fsbm")
    notes = []
    if belief == "nuts" and rejected:
        notes.append(
            f"{reasons[0]}: the recommended belief is NUTS's draws of the exact posterior "
            "(report.json `nuts`; calibrated_arm.toml is its mean), not FSBM's"
        )
    elif belief is None:
        notes.append(
            "no belief passes its diagnostics ("
            + "; ".join(reasons)
            + "): "
            + (
                "run `bayesarm compare` with more warmup and draws"
                if nuts is not None
                else "rerun with --exact auto (NUTS)"
            )
            + "; until then the bounds reported are not to be trusted"
        )
    recommendation = {"recommended": belief, "reasons": reasons, "checks": checks}
    return dataclasses.replace(
        cal, nuts=nuts, recommendation=recommendation, warnings=(*cal.warnings, *notes)
    )


def summary_line(recommendation: dict) -> str:
    """One line for the CLI: the recommended belief and why."""
    checks = recommendation["checks"]
    khat = checks["psis_khat"]
    why = f"PSIS k-hat {khat:.2f}" if khat is not None else "PSIS k-hat not finite"
    few = ", ".join(
        f"{k} {v['values_per_parameter']:.1f} values per parameter"
        for k, v in checks["kinds"].items()
    )
    named = recommendation["recommended"] or "none (no belief passes its diagnostics)"
    return f"recommended: {named} ({why} against {KHAT_LIMIT}; {few})"
