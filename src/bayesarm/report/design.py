"""``design.json``, its figure and the printed summary of a designed experiment
(:mod:`bayesarm.workflows.next_experiment`). Sds are SI (m, rad) unless named ``*_mm``."""

from __future__ import annotations

import numpy as np

from bayesarm.plots.design import plot_design
from bayesarm.report.render import render_files, version
from bayesarm.workflows.next_experiment import Experiment

__all__ = ["design_report", "format_design", "render_design"]


def design_report(exp: Experiment, *, k: float = 2.0) -> dict:
    """The report as a JSON-ready dict."""
    design, pool, belief = exp.design, exp.pool, exp.belief
    kinematic = exp.model.layout.kind_indices("kinematic")
    random = exp.random
    final = random[:, -1] if random.size else np.array([])
    report = {
        "bayesarm": version(),
        "dataset": exp.dataset.name,
        "source": exp.dataset.source,
        "kinds": list(exp.model.keys),
        "criterion": design.criterion,
        "start": exp.start,
        "pool_size": len(pool.ids),
        "selected_configurations": list(design.selected),
        "criterion_after_each": design.values.tolist(),
        "region_sd_mm_after_each": (design.region_sd * 1e3).tolist(),
        "region": {
            "num_values": int(pool.region.shape[0]),
            "mean_sd_mm_before": design.prior_region_sd * 1e3,
            "mean_sd_mm_after": float(design.region_sd[-1] * 1e3),
        },
        "k": k,
        "parameter_sd_before": belief.as_dict(belief.sd),
        "parameter_sd_after": dict(
            zip(design.names, np.sqrt(np.diag(design.cov)).tolist(), strict=True)
        ),
        "observability": {
            "designed": pool.observability(design.selected, kinematic),
            "whole_pool": pool.observability(pool.ids, kinematic),
            "columns": [exp.model.names[i] for i in kinematic],
        },
        "random": {
            "num_designs": int(random.shape[0]),
            "region_sd_mm_percentiles_after_each": {
                str(q): (np.percentile(random, q, axis=0) * 1e3).tolist() for q in (5, 50, 95)
            }
            if random.size
            else {},
            "fraction_worse_than_designed": float(np.mean(final > design.region_sd[-1]))
            if final.size
            else None,
        },
    }
    if exp.check is not None:
        report["check"] = exp.check
    return report


def _unit(exp: Experiment) -> str:
    return " or ".join(f"{t.kind.group_name}s" for t in exp.model.terms)


def render_design(exp: Experiment, *, k: float = 2.0) -> dict[str, bytes]:
    """design.json and design.png, rendered in memory."""
    fig = plot_design(
        exp.design.region_sd,
        exp.random,
        k=k,
        unit=_unit(exp),
        title=f"{exp.dataset.name}: criterion {exp.design.criterion}, from the {exp.start}",
    )
    return render_files("design.json", design_report(exp, k=k), {"design.png": fig})


def format_design(exp: Experiment, *, k: float = 2.0) -> str:
    """A short human summary (what the CLI prints)."""
    rep = design_report(exp, k=k)
    region = rep["region"]
    lines = [
        f"bayesarm design: {rep['dataset']}, {len(rep['selected_configurations'])} of "
        f"{rep['pool_size']} {_unit(exp)} by criterion {rep['criterion']} from the "
        f"{rep['start']}",
        f"selected (in order): {', '.join(rep['selected_configurations'])}",
        f"region ({region['num_values']} values): mean parameter-driven sd "
        f"{region['mean_sd_mm_before']:.4g} -> {region['mean_sd_mm_after']:.4g} mm",
    ]
    rnd = rep["random"]
    if rnd["num_designs"]:
        median = rnd["region_sd_mm_percentiles_after_each"]["50"][-1]
        lines.append(
            f"random designs of the same size ({rnd['num_designs']}): median {median:.4g} mm; "
            f"{100 * rnd['fraction_worse_than_designed']:.1f} % worse than the design"
        )
    obs = rep["observability"]["designed"]
    lines.append("observability " + ", ".join(f"{key} {v:.3g}" for key, v in obs.items()))
    if "check" in rep:
        c = rep["check"]
        d = c["designed"]
        lines.append(
            f"check ({c['num_simulations']} simulations per design): realised sd "
            f"{d['region_sd'] * 1e3:.4g} mm, coverage {100 * d['coverage']:.1f} % at "
            f"+-{c['k']:g} sd; {c['rank']} of {len(c['random'])} random designs smaller"
        )
    return "\n".join(lines)
