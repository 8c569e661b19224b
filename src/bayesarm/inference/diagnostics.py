"""MCMC diagnostics with ArviZ: R-hat, ESS, MCSE, divergences, E-BFMI, tree depth.

Computed by ArviZ (through :mod:`bayesarm._arviz`, which hides its version) from the draws.
A run is *not trustworthy* when R-hat > 1.01, bulk or tail ESS < 400, or any transition
diverged (Vehtari et al. 2021; Stan's defaults); low E-BFMI (< 0.3) and saturated tree depth are
reported as warnings. The verdict is given in words in ``problems``.
"""

from __future__ import annotations

import numpy as np

from bayesarm import _arviz
from bayesarm.errors import DataError, expect
from bayesarm.model.posterior import Posterior

__all__ = ["EBFMI_MIN", "ESS_MIN", "RHAT_MAX", "mcmc_diagnostics"]

RHAT_MAX, ESS_MIN, EBFMI_MIN = 1.01, 400.0, 0.3


def _per_parameter(posterior: Posterior, fn) -> dict[str, float]:
    return {n: fn(posterior.draws[..., i]) for i, n in enumerate(posterior.names)}


def mcmc_diagnostics(posterior: Posterior) -> dict:
    """Convergence and sampler diagnostics of a run with draws, and a verdict in words.

    Returns
    -------
    dict
        ``rhat``, ``ess_bulk``, ``ess_tail``, ``mcse_mean``, ``mcse_sd`` (dicts by name);
        ``rhat_max``, ``ess_bulk_min``, ``ess_tail_min``, ``divergences``, ``ebfmi`` (per chain),
        ``tree_depth_max``, ``max_tree_depth_hits``, ``mean_steps``, ``seconds``;
        ``trustworthy`` (bool) and ``problems`` (list of sentences; empty when all is well).
    """
    expect(posterior, Posterior, "mcmc_diagnostics: posterior", "fit_nuts's result")
    if posterior.draws is None:
        raise DataError(f"{posterior.engine} result has no draws")
    out = {
        "rhat": _per_parameter(posterior, _arviz.rhat),
        "ess_bulk": _per_parameter(posterior, lambda d: _arviz.ess(d, "bulk")),
        "ess_tail": _per_parameter(posterior, lambda d: _arviz.ess(d, "tail")),
        "mcse_mean": _per_parameter(posterior, lambda d: _arviz.mcse(d, "mean")),
        "mcse_sd": _per_parameter(posterior, lambda d: _arviz.mcse(d, "sd")),
    }
    out["rhat_max"] = max(out["rhat"].values())
    out["ess_bulk_min"] = min(out["ess_bulk"].values())
    out["ess_tail_min"] = min(out["ess_tail"].values())
    stats = posterior.diagnostics.get("sample_stats", {})
    problems, warnings_ = [], []
    if stats:
        out["divergences"] = int(np.sum(stats["diverging"]))
        out["ebfmi"] = [float(v) for v in _arviz.bfmi(stats["energy"])]
        max_depth = int(posterior.diagnostics.get("max_tree_depth", 10))
        out["tree_depth_max"] = int(np.max(stats["tree_depth"]))
        out["max_tree_depth_hits"] = int(np.sum(stats["tree_depth"] >= max_depth))
        out["mean_steps"] = float(np.mean(stats["num_steps"]))
        if out["divergences"]:
            problems.append(
                f"{out['divergences']} divergent transitions: the sampler did not "
                "explore the posterior faithfully"
            )
        if min(out["ebfmi"]) < EBFMI_MIN:
            warnings_.append(
                f"E-BFMI {min(out['ebfmi']):.2f} < {EBFMI_MIN} in some chain: "
                "momentum resampling explores the energy poorly"
            )
        if out["max_tree_depth_hits"]:
            warnings_.append(
                f"{out['max_tree_depth_hits']} transitions hit the maximum tree "
                f"depth {max_depth}: trajectories were cut short"
            )
    else:
        out["divergences"] = None
    out["seconds"] = posterior.diagnostics.get("seconds")
    if posterior.draws.shape[0] < 2:
        problems.append("one chain: R-hat cannot check convergence (run at least 2 chains)")
    elif not np.isfinite(out["rhat_max"]) or out["rhat_max"] > RHAT_MAX:
        worst = max(
            out["rhat"], key=lambda n: out["rhat"][n] if np.isfinite(out["rhat"][n]) else np.inf
        )
        problems.append(f"R-hat {out['rhat_max']:.3f} > {RHAT_MAX} ({worst}): the chains disagree")
    for kind in ("bulk", "tail"):
        ess = out[f"ess_{kind}_min"]
        if not np.isfinite(ess) or ess < ESS_MIN:
            worst = min(out[f"ess_{kind}"], key=out[f"ess_{kind}"].get)
            problems.append(
                f"{kind} ESS {ess:.0f} < {ESS_MIN:.0f} ({worst}): too few "
                "effective draws for reliable estimates"
            )
    out["trustworthy"] = not problems
    out["problems"] = problems
    out["warnings"] = warnings_
    return out
