"""``compare.json``, figures and the printed summary of the approximations against NUTS."""

from __future__ import annotations

import math

from bayesarm.measurements.dataset import SPLITS
from bayesarm.plots import plot_coverage, plot_marginals, plot_pairs, plot_trace_rank
from bayesarm.report.calibration import conditional_entry, prediction_entry
from bayesarm.report.render import finite, render_files
from bayesarm.workflows.comparison import Comparison

__all__ = ["comparison_figures", "comparison_report", "format_comparison", "render_comparison"]

#: How the printout names each belief.
_LABEL = {
    "fsbm": "FSBM",
    "laplace": "Laplace",
    "svi": "SVI",
    "pathfinder": "Pathfinder",
    "flow": "flow",
    "nuts": "NUTS",
}


def comparison_report(comp: Comparison) -> dict:
    """compare.json as a dict (keys documented in the README)."""
    cal, nuts = comp.calibration, comp.nuts
    names = list(nuts.names)
    diag = dict(comp.diagnostics)
    diag["seconds"] = nuts.diagnostics["seconds"]
    settings = {
        k: nuts.diagnostics[k]
        for k in ("num_chains", "num_warmup", "num_samples", "dense_mass", "max_tree_depth")
    }
    preds, given = comp.predictions, comp.conditional_predictions
    return finite(
        {
            "param_names": names,
            "likelihood": cal.model.normalisation,
            "k": cal.k,
            "dataset": cal.dataset.describe(),
            "model": cal.model.describe(),
            "fsbm": {"mean": cal.fsbm.as_dict(cal.fsbm.mean), "sd": cal.fsbm.as_dict(cal.fsbm.sd)},
            "nuts": {
                "mean": nuts.as_dict(nuts.mean),
                "sd": nuts.as_dict(nuts.sd),
                "corr": nuts.corr.tolist(),
                "settings": settings,
                "diagnostics": diag,
            },
            "metrics": comp.metrics,
            "engines": {name: _engine_entry(entry) for name, entry in comp.engines.items()},
            "noise_floor": comp.floor,
            "prior_vs_nuts": comp.prior_metrics,
            "agreement": comp.agreement,
            **{kind: _by_engine(preds, kind) for kind in cal.model.keys},
            "verification_given_calibration": {
                kind: {e: conditional_entry(p[kind]) for e, p in given.items()}
                for kind in cal.model.keys
                if all(kind in p for p in given.values())
            },
        }
    )


def _engine_entry(entry: dict) -> dict:
    """One approximation's moments, metrics against NUTS, agreement, cost and the scalar facts
    of its own diagnostics (SVI's and the flow's ELBO, Laplace's gradient, Pathfinder's paths)."""
    if "posterior" not in entry:
        return {"error": entry["error"], "seconds": entry["seconds"]}
    post = entry["posterior"]
    own = {k: v for k, v in post.diagnostics.items() if _scalar_or_short(v)}
    return {
        "mean": post.as_dict(post.mean),
        "sd": post.as_dict(post.sd),
        "metrics": entry["metrics"],
        "agrees": entry["agreement"]["agrees"],
        "seconds": entry["seconds"],
        "diagnostics": own,
    }


def _scalar_or_short(value) -> bool:
    """A number, flag or name, or a short list of numbers (Pathfinder's ELBO per path)."""
    if isinstance(value, list):
        return len(value) <= 16 and all(isinstance(v, int | float) for v in value)
    return isinstance(value, int | float | bool | str)


def _by_engine(preds: dict, kind: str) -> dict:
    """``{coverage|rms_mm|sigma_mm: {engine: {split: value}}}`` of one kind."""
    entries = {e: prediction_entry(p[kind]) for e, p in preds.items()}
    return {key: {e: entry[key] for e, entry in entries.items()} for key in entries["fsbm"]}


def comparison_figures(comp: Comparison) -> dict[str, object]:
    """Marginals, pairs with FSBM ellipses, trace/rank plots and coverage side by side."""
    cal = comp.calibration
    level = math.erf(cal.k / math.sqrt(2.0))
    figures = {
        "marginals.png": plot_marginals(
            cal.fsbm,
            comp.nuts,
            f"NUTS draws and FSBM Gaussians ({cal.model.normalisation} likelihood)",
        ),
        "pairs.png": plot_pairs(cal.fsbm, comp.nuts),
        "trace_rank.png": plot_trace_rank(comp.nuts),
    }
    for kind in cal.model.keys:
        term = cal.model.term(kind)
        cov = {e: {s: p[kind][s].coverage() for s in SPLITS} for e, p in comp.predictions.items()}
        figures[f"coverage_{kind}.png"] = plot_coverage(cov, level, f"{term.kind.quantity} values")
    return figures


def format_comparison(comp: Comparison) -> str:
    """A short human summary of a comparison (what ``bayesarm compare`` prints)."""
    d = comp.diagnostics
    nuts, fsbm = comp.nuts, comp.calibration.fsbm
    verdict = "passes its diagnostics" if d["trustworthy"] else "is NOT trustworthy"
    w = max(8, *(len(n) + 1 for n in nuts.names))
    lines = [
        f"NUTS ({nuts.diagnostics['num_chains']} x {nuts.diagnostics['num_warmup']} + "
        f"{nuts.diagnostics['num_samples']}, {nuts.diagnostics['seconds']:.1f} s) {verdict}: "
        f"R-hat max {d['rhat_max']:.4f}, ESS bulk min {d['ess_bulk_min']:.0f}, tail min "
        f"{d['ess_tail_min']:.0f}, {d['divergences']} divergences, "
        f"{d['mean_steps']:.1f} leapfrog steps per draw",
        *(f"  problem: {p}" for p in d["problems"]),
        *(f"  warning: {w}" for w in d["warnings"]),
        f"{'':{w}s}{'FSBM mean':>14s}{'NUTS mean':>14s}{'z':>7s}{'FSBM sd':>11s}{'NUTS sd':>11s}"
        f"{'ratio':>7s}{'floor z':>9s}",
    ]
    m, f = comp.metrics, comp.floor
    for i, n in enumerate(nuts.names):
        lines.append(
            f"{n:{w}s}{fsbm.mean[i]:14.6g}{nuts.mean[i]:14.6g}{m['z_error'][n]:7.2f}"
            f"{fsbm.sd[i]:11.3g}{nuts.sd[i]:11.3g}{m['sd_ratio'][n]:7.3f}"
            f"{f['z_error'][n]:9.3f}"
        )
    lines.append(
        f"joint: W2 {m['w2']:.3f} (floor {f['w2']:.3f}), KL {m['kl']:.3f} "
        f"(floor {f['kl']:.3f}), PSIS k-hat {m['psis_khat']:.2f} "
        f"(another seed {f['psis_khat']:.2f})"
    )
    for name, entry in comp.engines.items():
        if "error" in entry:
            lines.append(f"{_LABEL[name]} failed ({entry['seconds']:.1f} s): {entry['error']}")
        elif name != "fsbm":
            e = entry["metrics"]
            z, r = list(e["z_error"].values()), list(e["sd_ratio"].values())
            lines.append(
                f"{_LABEL[name]} ({entry['seconds']:.1f} s): max |z| {max(map(abs, z)):.2f}, sd "
                f"ratio {min(r):.3f}-{max(r):.3f}, W2 {e['w2']:.3f}, KL {e['kl']:.3f}, PSIS "
                f"k-hat {e['psis_khat']:.2f}"
            )
    labels = ", ".join(_LABEL.get(e, e) for e in comp.predictions)
    for kind in comp.calibration.model.keys:
        cov = [
            f"{100 * p[kind]['calibration'].coverage():.1f} / "
            f"{100 * p[kind]['verification'].coverage():.1f} %"
            for p in comp.predictions.values()
        ]
        lines.append(
            f"coverage of {kind} at +-{comp.calibration.k:g} sd (calibration / verification), "
            f"{labels}: {', '.join(cov)}"
        )
        given = comp.conditional_predictions
        if all(kind in p for p in given.values()):
            cov = [f"{100 * p[kind].coverage():.1f} %" for p in given.values()]
            lines.append(
                f"  verification given the calibration values (the same placements), {labels}: "
                f"{', '.join(cov)}"
            )
    lines.extend(f"- {s}" for s in comp.agreement["statements"])
    return "\n".join(lines)


def render_comparison(comp: Comparison) -> dict[str, bytes]:
    """compare.json, every comparison figure and the NUTS draws (``posterior.nc``: an ArviZ
    InferenceData file, :mod:`bayesarm.inference.draws`), rendered in memory."""
    from bayesarm.inference.draws import draws_file

    cal = comp.calibration
    files = render_files("compare.json", comparison_report(comp), comparison_figures(comp))
    files["posterior.nc"] = draws_file(comp.nuts, model=cal.model, data=cal.data, prior=cal.prior)
    return files
