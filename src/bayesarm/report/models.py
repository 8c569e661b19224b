"""``models.json``, a figure and the printed table of the error-model comparison."""

from __future__ import annotations

import numpy as np

from bayesarm.report.calibration import conditional_entry, prediction_entry
from bayesarm.report.render import finite, render_files
from bayesarm.workflows.model_selection import ModelComparison

__all__ = ["format_model_comparison", "model_comparison_report", "render_model_comparison"]


def _entry(entry: dict) -> dict:
    cal, nuts, loo = entry["calibration"], entry["nuts"], entry["loo"]
    diag = entry["diagnostics"]
    return {
        "model": cal.model.describe(),
        "elpd_loo": loo["elpd"],
        "elpd_loo_se": loo["se"],
        "p_loo": loo["p"],
        "pareto_k_max": float(np.max(loo["pareto_k"])),
        "pareto_k_threshold": loo["good_k"],
        "num_groups_high_k": int(np.sum(loo["pareto_k"] > loo["good_k"])),
        "num_groups_refit": sum(r["trustworthy"] for r in loo["refits"].values()),
        "groups_unresolved": loo["unresolved"],
        "loo_refits": loo["refits"],
        "log_evidence_laplace": entry["log_evidence"],
        "log_evidence_bridge": None if entry["bridge"] is None else entry["bridge"]["log_evidence"],
        "log_evidence_bridge_se": None if entry["bridge"] is None else entry["bridge"]["se"],
        "bridge_sampling": entry["bridge"],
        "mle_log_likelihood": cal.mle.diagnostics["log_likelihood"],
        "fsbm": {"mean": cal.fsbm.as_dict(cal.fsbm.mean), "sd": cal.fsbm.as_dict(cal.fsbm.sd)},
        "nuts": {
            "mean": nuts.as_dict(nuts.mean),
            "sd": nuts.as_dict(nuts.sd),
            "trustworthy": diag["trustworthy"],
            "problems": diag["problems"],
            "rhat_max": diag["rhat_max"],
            "ess_bulk_min": diag["ess_bulk_min"],
            "divergences": diag["divergences"],
        },
        "fsbm_bounds": {
            kind: prediction_entry(pred) for kind, pred in cal.predictions["fsbm"].items()
        },
        "fsbm_bounds_given_calibration": {
            kind: conditional_entry(pred)
            for kind, pred in cal.conditional_predictions["fsbm"].items()
        },
        "nuts_bounds": {kind: prediction_entry(p) for kind, p in entry["nuts_predictions"].items()},
        "nuts_bounds_given_calibration": {
            kind: conditional_entry(pred) for kind, pred in entry["nuts_given"].items()
        },
        "pointwise": {
            "elpd_loo": loo["elpd_i"].tolist(),
            "pareto_k": loo["pareto_k"].tolist(),
        },
    }


def model_comparison_report(result: ModelComparison) -> dict:
    """models.json as a dict (keys documented in the README)."""
    return finite(
        {
            "dataset": result.dataset.describe(),
            "groups": result.groups,
            "models": {name: _entry(e) for name, e in result.entries.items()},
            "differences": [
                {"model": a, "against": b, **d} for (a, b), d in result.differences.items()
            ],
            "best": result.best,
            "verdict": result.verdict,
            "warnings": list(result.warnings),
        }
    )


def _figure(result: ModelComparison):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 3.5), layout="constrained")
    names = list(result.entries)
    ref = names[0]
    for name in names[1:]:
        d = result.entries[name]["loo"]["elpd_i"] - result.entries[ref]["loo"]["elpd_i"]
        ax.plot(d, "o", ms=4, label=f"{name} - {ref}")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("left-out group (configuration or point)")
    ax.set_ylabel("elpd difference per group (nats)")
    ax.set_title("PSIS-LOO: which error model predicts each left-out group better")
    ax.legend()
    return fig


def render_model_comparison(result: ModelComparison) -> dict[str, bytes]:
    """``{file name: bytes}``: models.json and elpd_by_group.png."""
    return render_files(
        "models.json", model_comparison_report(result), {"elpd_by_group.png": _figure(result)}
    )


def _bridge(bridge: dict | None) -> str:
    return "failed" if bridge is None else f"{bridge['log_evidence']:.1f} +- {bridge['se']:.2f}"


def _verification_coverage(predictions: dict, given: dict) -> str:
    """Verification coverage per kind (%), marginal / given the calibration values where they
    differ, e.g. ``lengths 92.3/96.4``."""
    parts = []
    for kind, preds in predictions.items():
        text = f"{kind} {100 * preds['verification'].coverage():.1f}"
        if kind in given:
            text += f"/{100 * given[kind].coverage():.1f}"
        parts.append(text)
    return ", ".join(parts)


def format_model_comparison(result: ModelComparison) -> str:
    """The printed table: elpd (LOO) +- se, p_loo, max k-hat, log evidence (Laplace, bridge
    sampling +- its error), FSBM's and NUTS's
    verification coverage, per model."""
    k = next(iter(result.entries.values()))["calibration"].k
    w = max(14, *(len(name) + 2 for name in result.entries))  # iid+compliance+encoder
    lines = [
        f"{'model':{w}s}{'elpd_loo':>12s}{'se':>8s}{'p_loo':>8s}{'max k':>8s}"
        f"{'log evidence':>15s}{'bridge +- se':>19s}   "
        f"verification coverage at +-{k:g} sd, % (/given cal.): FSBM; NUTS"
    ]
    for name, e in result.entries.items():
        loo, cal = e["loo"], e["calibration"]
        fsbm = _verification_coverage(cal.predictions["fsbm"], cal.conditional_predictions["fsbm"])
        lines.append(
            f"{name:{w}s}{loo['elpd']:12.1f}{loo['se']:8.1f}{loo['p']:8.1f}"
            f"{np.max(loo['pareto_k']):8.2f}{e['log_evidence']:15.1f}{_bridge(e['bridge']):>19s}   "
            f"{fsbm}; {_verification_coverage(e['nuts_predictions'], e['nuts_given'])}"
        )
    lines.append(result.verdict)
    return "\n".join(lines)
