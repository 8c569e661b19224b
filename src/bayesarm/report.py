"""``report.json`` / ``compare.json`` and figures of a calibration / comparison, written atomically.

The JSON keys are an interface scripts rely on (see README). Means, sds and deviations are SI
(m, rad, log m for lambda); everything named ``*_mm`` is in mm.
"""

from __future__ import annotations

import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from bayesarm.data import SPLITS
from bayesarm.pipeline import Calibration, Comparison
from bayesarm.plots import (
    plot_coverage,
    plot_errors_with_bounds,
    plot_length_errors,
    plot_marginals,
    plot_pairs,
    plot_point_errors,
    plot_trace_rank,
)
from bayesarm.points import BASE_NAMES, rotation_matrix
from bayesarm.posterior import Posterior

__all__ = [
    "calibration_figures",
    "calibration_report",
    "comparison_figures",
    "comparison_report",
    "format_comparison",
    "format_summary",
    "format_validation",
    "render",
    "render_comparison",
    "render_validation",
    "write_outputs",
]


def _prediction_entry(preds: dict) -> dict:
    """RMS error, sd components and coverage of both splits (mm): of lengths, or of points
    (RMS of 3-D errors; sd components and coverage per coordinate)."""
    return {
        "rms_mm": {s: preds[s].rms_error() * 1e3 for s in SPLITS},
        "sigma_mm": {s: preds[s].summary_mm() for s in SPLITS},
        "coverage": {s: preds[s].coverage() for s in SPLITS},
    }


def _belief_entry(cal: Calibration, name: str, belief: Posterior) -> dict:
    entry = {
        "mean": belief.as_dict(belief.mean),
        "sd": belief.as_dict(belief.sd),
        "corr": belief.corr.tolist(),
    }
    if name in cal.predictions:
        entry.update(_prediction_entry(cal.predictions[name]))
    if name in cal.point_predictions:
        entry["points"] = _prediction_entry(cal.point_predictions[name])
    return entry


def _base_entry(belief: Posterior) -> dict:
    """The instrument frame from the arm's base: ``y = R x + t``, with sds (rad, m)."""
    base = belief.marginal(BASE_NAMES)
    return {
        "rotation_vector_rad": base.mean[:3].tolist(),
        "matrix": np.asarray(rotation_matrix(base.mean[:3])).tolist(),
        "translation_m": base.mean[3:].tolist(),
        "sd": base.as_dict(base.sd),
    }


def _version() -> str:
    from bayesarm import __version__

    return __version__


def calibration_report(cal: Calibration, *, sensitivity: list[dict] | None = None) -> dict:
    """The report as a JSON-ready dict (keys documented in the README)."""
    ds = cal.dataset
    names = list(cal.model.names)
    free = ds.arm.free
    reg, mle = cal.regression, cal.mle
    dataset = {"name": ds.name, "source": ds.source}
    if ds.has_lengths:
        dataset["num_lengths"] = {s: ds.lengths(s).num_lengths for s in SPLITS}
        dataset["num_configurations"] = ds.num_configurations
        dataset["verification_holes"] = list(ds.verification_holes)
    if ds.has_points:
        dataset["num_points"] = {s: ds.point_data(s).num_points for s in SPLITS}
        dataset["verification_points"] = list(ds.verification_points)
    nominal = {}
    if ds.has_lengths:
        nominal["rms_mm"] = _prediction_entry(cal.predictions["nominal"])["rms_mm"]
    if ds.has_points:
        nominal["points"] = {
            "rms_mm": _prediction_entry(cal.point_predictions["nominal"])["rms_mm"]
        }
    report = {
        "bayesarm_version": _version(),
        "dataset": dataset,
        "likelihood": cal.model.normalisation,
        "k": cal.k,
        "level": math.erf(cal.k / math.sqrt(2.0)),
        "param_names": names,
        "nominal": nominal,
    }
    if reg is not None:
        report["regression"] = {
            "deviation": dict(zip(free, reg.deviation.tolist(), strict=True)),
            "rms_mm": _prediction_entry(cal.predictions["regression"])["rms_mm"],
            "converged": reg.converged,
            "nfev": reg.diagnostics["nfev"],
            "jacobian_rank": reg.diagnostics["jacobian_rank"],
        }
    report["mle"] = {
        "deviation": mle.marginal(free).as_dict(mle.marginal(free).mean),
        "log_likelihood": mle.diagnostics["log_likelihood"],
        "information": mle.diagnostics["information"],
    }
    if ds.has_lengths:
        lam = float(mle.marginal(["lambda"]).mean[0])
        report["mle"].update({"lambda": lam, "sigma_mm": math.exp(lam) * 1e3})
    if ds.has_points:
        lam = float(mle.marginal(["lambda_points"]).mean[0])
        report["mle"].update({"lambda_points": lam, "sigma_points_mm": math.exp(lam) * 1e3})
        report["base"] = _base_entry(cal.fsbm)
    report["warnings"] = list(cal.warnings)
    report["prior"] = _belief_entry(cal, "prior", cal.prior.to_posterior())
    report["fsbm"] = _belief_entry(cal, "fsbm", cal.fsbm)
    if sensitivity is not None:
        report["sensitivity"] = sensitivity
    return report


def calibration_figures(cal: Calibration) -> dict[str, object]:
    """``{file name: matplotlib Figure}``: Fig. 5 (regression errors), Figs. 8 and 9 (prior and
    FSBM errors with bounds) for lengths; FSBM point errors with bounds for points."""
    preds = cal.predictions
    norm = cal.model.normalisation
    figures = {}
    if "regression" in preds:
        figures["regression_errors.png"] = plot_length_errors(
            preds["regression"], "Regression length errors"
        )
    if preds:
        figures["prior_bounds.png"] = plot_errors_with_bounds(preds["prior"], "Prior")
        figures["fsbm_bounds.png"] = plot_errors_with_bounds(
            preds["fsbm"], f"FSBM posterior ({norm} likelihood)"
        )
    if cal.point_predictions:
        figures["fsbm_point_errors.png"] = plot_point_errors(
            cal.point_predictions["fsbm"], "FSBM posterior, points"
        )
    return figures


def write_outputs(out_dir: str | Path, files: dict[str, bytes]) -> list[Path]:
    """Write ``files`` into ``out_dir``, each atomically (temporary file, then rename).

    All contents are rendered before this is called, so a failure leaves no partial output.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    umask = os.umask(0)
    os.umask(umask)
    written = []
    for name, content in files.items():
        fd, tmp = tempfile.mkstemp(prefix=f".{name}.", dir=out)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(content)
            os.chmod(tmp, 0o666 & ~umask)
            os.replace(tmp, out / name)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        written.append(out / name)
    return written


def _render(name: str, report: dict, figures: dict) -> dict[str, bytes]:
    files = {name: (json.dumps(report, indent=2, allow_nan=False) + "\n").encode()}
    for fname, fig in figures.items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        files[fname] = buf.getvalue()
    return files


def calibrated_arm_toml(cal: Calibration) -> str:
    """The arm with the FSBM posterior mean applied, in the dataset arm format (reloadable with
    ``[arm] file = "calibrated_arm.toml"``); sds and correlations are in report.json."""
    from bayesarm.datasets import arm_to_toml

    ds, fsbm = cal.dataset, cal.fsbm
    deviation = fsbm.marginal(ds.arm.free).mean
    calibrated = ds.arm.with_nominal(np.asarray(ds.arm.table(deviation)))
    sd = ", ".join(f"{n} {v:.3g}" for n, v in zip(fsbm.names, fsbm.sd, strict=True))
    header = (
        f"Calibrated by bayesarm {_version()}: FSBM posterior mean ({cal.model.normalisation} "
        f"likelihood) of dataset {ds.name!r}\n({ds.source}).\n"
        f"Posterior sds (m, rad; lambda log m): {sd}"
    )
    for name, label in (("lambda", "a length"), ("lambda_points", "a point coordinate")):
        if name in fsbm.names:
            sigma = math.exp(fsbm.marginal([name]).mean[0]) * 1e3
            header += f"\nThe sd of {label}, exp({name}), is {sigma:.4f} mm."
    text = arm_to_toml(calibrated, header=header)
    if ds.has_points:
        base = _base_entry(fsbm)
        rows = ",\n".join(f"  {json.dumps(r)}" for r in base["matrix"])
        text += (
            "\n# The instrument's frame from the arm's base, y = R x + t (FSBM mean; sds in\n"
            "# report.json). The arm loader ignores it: new points re-estimate the base.\n"
            "[base]\n"
            f"rotation_vector_rad = {json.dumps(base['rotation_vector_rad'])}\n"
            f"translation_m = {json.dumps(base['translation_m'])}\n"
            f"matrix = [\n{rows},\n]\n"
        )
    return text


def render(cal: Calibration, *, sensitivity: list[dict] | None = None) -> dict[str, bytes]:
    """report.json, calibrated_arm.toml and every figure, rendered in memory."""
    report = calibration_report(cal, sensitivity=sensitivity)
    files = _render("report.json", report, calibration_figures(cal))
    files["calibrated_arm.toml"] = calibrated_arm_toml(cal).encode()
    return files


def render_comparison(comp: Comparison) -> dict[str, bytes]:
    """compare.json and every comparison figure, rendered in memory."""
    return _render("compare.json", comparison_report(comp), comparison_figures(comp))


def format_summary(cal: Calibration) -> str:
    """A short human summary of a calibration (what the CLI prints)."""
    rep = calibration_report(cal)
    ds = rep["dataset"]
    what = []
    if "num_lengths" in ds:
        n = ds["num_lengths"]
        what.append(f"{n['calibration']} calibration, {n['verification']} verification lengths")
    if "num_points" in ds:
        n = ds["num_points"]
        what.append(f"{n['calibration']} calibration, {n['verification']} verification points")
    lines = [
        f"bayesarm calibrate: {ds['name']} ({'; '.join(what)}), {rep['likelihood']} likelihood, "
        f"bounds +-{cal.k:g} sd ({100 * rep['level']:.1f} %)"
    ]
    header = (
        f"{'':14s}{'RMS cal':>9s}{'RMS ver':>9s}{'s1':>8s}{'sqrt s2':>9s}{'s3':>7s}"
        f"{'cover cal':>11s}{'cover ver':>11s}   (mm, %)"
    )

    def row(key, entry, bounds):
        r = entry["rms_mm"]
        text = f"{key:14s}{r['calibration']:9.3f}{r['verification']:9.3f}"
        if bounds:
            sig, cov = entry["sigma_mm"]["verification"], entry["coverage"]
            text += (
                f"{sig['s1']:8.3f}{sig['s2']:9.3f}{sig['s3']:7.3f}"
                f"{100 * cov['calibration']:11.1f}{100 * cov['verification']:11.1f}"
            )
        return text

    if "num_lengths" in ds:
        lines += ["lengths:", header]
        for key in ("nominal", "regression", "prior", "fsbm"):
            if key in rep:
                lines.append(row(key, rep[key], key in ("prior", "fsbm")))
        lines.append(f"MLE sigma {rep['mle']['sigma_mm']:.4g} mm")
    if "num_points" in ds:
        lines += ["points (RMS of 3-D errors; s1, s2, s3 and coverage per coordinate):", header]
        lines.append(row("nominal", rep["nominal"]["points"], False))
        lines.append(row("fsbm", rep["fsbm"]["points"], True))
        base = rep["base"]
        lines.append(
            f"MLE sigma of a coordinate {rep['mle']['sigma_points_mm']:.4f} mm; instrument frame "
            "(FSBM): rotation vector "
            + " ".join(f"{v:.6f}" for v in base["rotation_vector_rad"])
            + " rad, translation "
            + " ".join(f"{v:.6f}" for v in base["translation_m"])
            + " m"
        )
    lines.append("FSBM posterior (m, rad; lambdas log m):")
    fs = rep["fsbm"]
    for name in rep["param_names"]:
        lines.append(f"  {name:13s} {fs['mean'][name]: .8g} +- {fs['sd'][name]:.3g}")
    return "\n".join(lines)


def _finite(value):
    """JSON has no inf/nan: map them to None (documented as "not available")."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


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
    preds = comp.predictions
    return _finite(
        {
            "param_names": names,
            "likelihood": cal.model.normalisation,
            "k": cal.k,
            "dataset": {"name": cal.dataset.name, "source": cal.dataset.source},
            "fsbm": {"mean": cal.fsbm.as_dict(cal.fsbm.mean), "sd": cal.fsbm.as_dict(cal.fsbm.sd)},
            "nuts": {
                "mean": nuts.as_dict(nuts.mean),
                "sd": nuts.as_dict(nuts.sd),
                "corr": nuts.corr.tolist(),
                "settings": settings,
                "diagnostics": diag,
            },
            "metrics": comp.metrics,
            "noise_floor": comp.floor,
            "prior_vs_nuts": comp.prior_metrics,
            "agreement": comp.agreement,
            **_by_engine(preds),
            **({"points": _by_engine(comp.point_predictions)} if comp.point_predictions else {}),
        }
    )


def _by_engine(preds: dict) -> dict:
    """``{coverage|rms_mm|sigma_mm: {engine: {split: value}}}`` (empty without data)."""
    entry_keys = ("coverage", "rms_mm", "sigma_mm")
    entries = {e: _prediction_entry(p) for e, p in preds.items()}
    return {key: {e: entry[key] for e, entry in entries.items()} for key in entry_keys}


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
    for name, preds, what in (
        ("coverage.png", comp.predictions, "lengths"),
        ("point_coverage.png", comp.point_predictions, "point coordinates"),
    ):
        if preds:
            cov = {e: {s: p[s].coverage() for s in SPLITS} for e, p in preds.items()}
            figures[name] = plot_coverage(cov, level, what)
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
        f"{'':{w}s}{'FSBM mean':>12s}{'NUTS mean':>12s}{'z':>7s}{'FSBM sd':>11s}{'NUTS sd':>11s}"
        f"{'ratio':>7s}{'floor z':>9s}",
    ]
    m, f = comp.metrics, comp.floor
    for i, n in enumerate(nuts.names):
        lines.append(
            f"{n:{w}s}{fsbm.mean[i]:12.6g}{nuts.mean[i]:12.6g}{m['z_error'][n]:7.2f}"
            f"{fsbm.sd[i]:11.3g}{nuts.sd[i]:11.3g}{m['sd_ratio'][n]:7.3f}"
            f"{f['z_error'][n]:9.3f}"
        )
    lines.append(
        f"joint: W2 {m['w2']:.3f} (floor {f['w2']:.3f}), KL {m['kl']:.3f} "
        f"(floor {f['kl']:.3f}), PSIS k-hat {m['psis_khat']:.2f} "
        f"(another seed {f['psis_khat']:.2f})"
    )
    for preds, what in ((comp.predictions, "lengths"), (comp.point_predictions, "coordinates")):
        if not preds:
            continue
        cov = {e: {s: 100 * p[s].coverage() for s in SPLITS} for e, p in preds.items()}
        lines.append(
            f"coverage of {what} at +-{comp.calibration.k:g} sd: FSBM "
            f"{cov['fsbm']['calibration']:.1f} / {cov['fsbm']['verification']:.1f} %, NUTS "
            f"{cov['nuts']['calibration']:.1f} / {cov['nuts']['verification']:.1f} % "
            "(calibration / verification)"
        )
    lines.extend(f"- {s}" for s in comp.agreement["statements"])
    return "\n".join(lines)


def validation_figures(validation) -> dict[str, object]:
    """Rank ECDF-difference plots per engine, coverage against nominal, k-hat histogram."""
    from bayesarm.plots import plot_khat, plot_rank_ecdf, plot_validation_coverage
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
    report = _finite(json.loads(json.dumps(validation.summary)))
    report["bayesarm_version"] = _version()
    return _render("validation.json", report, validation_figures(validation))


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
            for kind in ("parameters", "lengths"):
                c = e["coverage"][kind]["0.95"]
                lines.append(
                    f"  95 % coverage, {kind}: {100 * c['value']:.1f} % "
                    f"[{100 * c['lo']:.1f}, {100 * c['hi']:.1f}]"
                )
        lines.extend(f"  - {p}" for p in e["problems"])
    return "\n".join(lines)
