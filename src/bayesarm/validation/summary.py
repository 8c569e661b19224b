"""Summaries of validation records: coverage with Clopper-Pearson intervals, SBC rank ECDFs
against the simultaneous band of Säilynoja et al. (2022, computed by ArviZ), truth z-scores,
PSIS k-hat, sampler statistics and errors against NUTS, with a verdict in words."""

from __future__ import annotations

import numpy as np
import scipy.stats

from bayesarm._arviz import ecdf_band
from bayesarm.errors import DataError
from bayesarm.validation.gaussian import LEVELS

__all__ = ["ECDF_POINTS", "clopper_pearson", "rank_ecdf", "summarise"]

#: Evaluation points of the rank ECDF: ``num_rank_draws + 1`` must be a multiple of this.
ECDF_POINTS = 20


def clopper_pearson(successes, trials: int, level: float = 0.95) -> tuple[float, float]:
    """Exact binomial interval for a proportion (``successes`` may be fractional: pooled)."""
    a = 1.0 - level
    x, n = float(successes), int(trials)
    lo = 0.0 if x <= 0 else float(scipy.stats.beta.ppf(a / 2, x, n - x + 1))
    hi = 1.0 if x >= n else float(scipy.stats.beta.ppf(1 - a / 2, x + 1, n - x))
    return lo, hi


def _coverage_entry(fraction: float, trials: int) -> dict:
    lo, hi = clopper_pearson(fraction * trials, trials)
    return {"value": float(fraction), "lo": lo, "hi": hi}


def _ecdf_band(num_simulations: int, prob: float) -> tuple[np.ndarray, np.ndarray]:
    return ecdf_band(num_simulations, np.arange(1, ECDF_POINTS) / ECDF_POINTS, prob)


def rank_ecdf(ranks, num_rank_draws: int, *, prob: float = 0.95) -> dict:
    """ECDF of SBC ranks at ``k / ECDF_POINTS`` against the simultaneous band at ``prob``.

    ``ranks`` (N, p) in ``0 .. num_rank_draws``. Returns ``z``, ``ecdf`` (p, K), ``lower``,
    ``upper`` (K,) and ``ok`` (p,): the ECDF stays within the band at every point.
    """
    ranks = np.asarray(ranks)
    n_values = num_rank_draws + 1
    if n_values % ECDF_POINTS:
        raise DataError(f"num_rank_draws + 1 must be a multiple of {ECDF_POINTS}, got {n_values}")
    z = np.arange(1, ECDF_POINTS) / ECDF_POINTS
    u = (ranks + 0.5) / n_values
    ecdf = np.mean(u[:, :, None] <= z[None, None, :], axis=0)
    lower, upper = _ecdf_band(ranks.shape[0], prob)
    ok = np.all((ecdf >= lower - 1e-12) & (ecdf <= upper + 1e-12), axis=1)
    return {"z": z, "ecdf": ecdf, "lower": lower, "upper": upper, "ok": ok}


def summarise(rec: dict, names, kinds, num_rank_draws: int, reference=None) -> dict:
    """validation.json's entry of one engine from its per-simulation records (see README)."""
    ok = rec["ok"]
    n_total, n = int(ok.size), int(ok.sum())
    p1 = len(names)
    out: dict = {
        "num_simulations": n_total,
        "num_failed": n_total - n,
        "seconds": float(rec["seconds"]),
        "problems": [],
    }
    if "seconds_shared_fit" in rec:
        # The Gaussian engines are fitted by one program: its time is in each engine's seconds.
        out["seconds_shared_fit"] = float(rec["seconds_shared_fit"])
    if n_total - n:
        reasons = sorted({m for m in rec.get("messages", []) if m})
        why = f" ({'; '.join(reasons[:3])})" if reasons else ""
        out["problems"].append(
            f"{n_total - n} of {n_total} simulations failed (non-convergence or a non-positive-"
            f"definite curvature){why}; the metrics below exclude them, which can bias them"
        )
    if n < 2:
        out["problems"].append("fewer than two successful simulations: nothing to summarise")
        out["calibrated"] = False
        return out
    inside = rec["inside"][ok]
    coverage = {
        "parameters": {},
        **{kind: {} for kind in kinds},
        "per_parameter": {name: {} for name in names},
    }
    for j, level in enumerate(LEVELS):
        key = f"{level:g}"
        coverage["parameters"][key] = _coverage_entry(float(inside[:, j, :].mean()), n)
        for kind in kinds:
            covered = rec[f"coverage_{kind}"][ok]
            coverage[kind][key] = _coverage_entry(float(covered[:, j].mean()), n)
        for i, name in enumerate(names):
            coverage["per_parameter"][name][key] = _coverage_entry(float(inside[:, j, i].mean()), n)
    out["coverage"] = coverage
    # Where the truth sits, in posterior sds: 0 +- se for a calibrated engine; the sign and size
    # of a bias the rank test may not yet resolve.
    z = (rec["theta"][ok] - rec["mean"][ok]) / rec["sd"][ok]
    out["truth_z"] = {
        name: {"mean": float(np.mean(z[:, i])), "se": float(np.std(z[:, i], ddof=1) / np.sqrt(n))}
        for i, name in enumerate(names)
    }
    ecdf = rank_ecdf(rec["ranks"][ok], num_rank_draws, prob=1.0 - 0.05 / p1)
    out["rank_ecdf_ok"] = dict(zip(names, map(bool, ecdf["ok"]), strict=True))
    out["rank_ecdf_band_level"] = 1.0 - 0.05 / p1
    for name, good in out["rank_ecdf_ok"].items():
        if not good:
            out["problems"].append(f"{name}: SBC ranks are not uniform (ECDF leaves the band)")
    for kind in ("parameters", *kinds):
        bad = [k for k, v in coverage[kind].items() if not v["lo"] <= float(k) <= v["hi"]]
        if bad:
            vals = ", ".join(f"{100 * coverage[kind][k]['value']:.1f} % at {k}" for k in bad)
            out["problems"].append(f"{kind}: coverage differs from nominal ({vals})")
    if "at_lower_bound" in rec and np.any(rec["at_lower_bound"][ok]):
        # how often the MLE held a noise level at its floor (a boundary maximum)
        share = rec["at_lower_bound"][ok].mean(axis=0)
        out["mle_at_lower_bound"] = {
            name: float(v) for name, v in zip(names, share, strict=True) if v > 0
        }
    if "khat" in rec and np.any(np.isfinite(rec["khat"][ok])):
        k = rec["khat"][ok]
        k = k[~np.isnan(k)]
        out["psis_khat"] = {
            "num_simulations": int(k.size),
            "median": float(np.median(k)),
            "p90": float(np.quantile(k, 0.9)),
            "max": float(np.max(k)),
            "fraction_above_0.5": float(np.mean(k > 0.5)),
            "fraction_above_0.7": float(np.mean(k > 0.7)),
        }
    if "rhat_max" in rec:
        rhat, ess, div = rec["rhat_max"][ok], rec["ess_bulk_min"][ok], rec["divergences"][ok]
        out["sampler"] = {
            "rhat_max": float(np.max(rhat)),
            "simulations_rhat_above_1.01": int(np.sum(rhat > 1.01)),
            "ess_bulk_min": float(np.min(ess)),
            "simulations_ess_below_rank_draws": int(np.sum(ess < num_rank_draws)),
            "simulations_with_divergences": int(np.sum(div > 0)),
            "divergences": int(np.sum(div)),
        }
        if out["sampler"]["simulations_with_divergences"]:
            out["problems"].append(
                f"{out['sampler']['simulations_with_divergences']} simulations had divergences"
            )
    if reference is not None:
        both = ok & reference["ok"]
        if both.sum() >= 1:
            z = (rec["mean"][both] - reference["mean"][both]) / reference["sd"][both]
            r = rec["sd"][both] / reference["sd"][both]

            def stats(v):
                return {
                    "mean": float(np.mean(v)),
                    "mean_abs": float(np.mean(np.abs(v))),
                    "median": float(np.median(v)),
                    "p05": float(np.quantile(v, 0.05)),
                    "p95": float(np.quantile(v, 0.95)),
                }

            out["vs_nuts"] = {
                "num_simulations": int(both.sum()),
                "z_error": {nm: stats(z[:, i]) for i, nm in enumerate(names)},
                "sd_ratio": {nm: stats(r[:, i]) for i, nm in enumerate(names)},
            }
    out["calibrated"] = not out["problems"]
    return out
