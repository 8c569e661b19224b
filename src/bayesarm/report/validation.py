"""``validation.json``, figures and the printed summary of a validation run."""

from __future__ import annotations

import json

import numpy as np

from bayesarm.plots import plot_khat, plot_rank_ecdf, plot_validation_coverage
from bayesarm.report.render import finite, render_files, version

__all__ = ["format_validation", "render_validation", "validation_figures"]


def validation_figures(validation) -> dict[str, object]:
    """Rank ECDF-difference plots per engine, coverage against nominal, k-hat histogram."""
    from bayesarm.validation import rank_ecdf

    summary = validation.summary
    names = list(validation.problem.prior.names)
    figures = {}
    for engine, rec in validation.records.items():
        s = summary["engines"][engine]
        if "rank_ecdf_ok" not in s:
            continue
        ecdf = rank_ecdf(
            rec["ranks"][rec["ok"]], validation.num_rank_draws, prob=s["rank_ecdf_band_level"]
        )
        band = 100 * s["rank_ecdf_band_level"]
        title = (
            f"SBC ranks, {engine} ({s['num_simulations'] - s['num_failed']} simulations, "
            f"{summary['likelihood_fitted']} likelihood; band {band:.1f} %)"
        )
        figures[f"rank_ecdf_{engine}.png"] = plot_rank_ecdf(ecdf, names, title)
    figures["coverage.png"] = plot_validation_coverage(summary)
    khats = {e: r["khat"][r["ok"]] for e, r in validation.records.items() if "khat" in r}
    if any(np.isfinite(k).any() for k in khats.values()):
        figures["khat.png"] = plot_khat(khats)
    return figures


def render_validation(validation) -> dict[str, bytes]:
    """validation.json (see README) and the figures, rendered in memory."""
    report = finite(json.loads(json.dumps(validation.summary)))
    report["bayesarm_version"] = version()
    files = render_files("validation.json", report, validation_figures(validation))
    nuts = validation.records.get("nuts")
    if nuts is not None and any("draws" in run for run in nuts["runs"]):
        from bayesarm.inference.draws import simulations_file

        files["posterior.nc"] = simulations_file(
            validation.problem.prior.names,
            validation.problem.model.layout,
            nuts["index"],
            nuts["theta"],
            nuts["runs"],
        )
    return files


def format_validation(validation) -> str:
    """A few lines per engine: verdict, 95 % coverage of parameters and lengths, problems."""
    s = validation.summary
    lines = [
        f"{s['problem']['name']}: {s['num_simulations']} simulations, data from the gaussian "
        f"likelihood, fitted with {s['likelihood_fitted']}"
        + (" (misspecified)" if s["misspecified"] else "")
    ]
    for engine, e in s["engines"].items():
        verdict = "calibrated" if e["calibrated"] else "MISCALIBRATED"
        lines.append(f"{engine}: {verdict} ({e['seconds']:.1f} s)")
        if "coverage" in e:
            for kind in ("parameters", *s["problem"]["kinds"]):
                c = e["coverage"][kind]["0.95"]
                lines.append(
                    f"  95 % coverage, {kind}: {100 * c['value']:.1f} % "
                    f"[{100 * c['lo']:.1f}, {100 * c['hi']:.1f}]"
                )
        lines.extend(f"  - {p}" for p in e["problems"])
    return "\n".join(lines)
