"""``report.json`` and figures of a calibration, written atomically.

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

from bayesarm.data import SPLITS
from bayesarm.pipeline import Calibration
from bayesarm.plots import plot_errors_with_bounds, plot_length_errors
from bayesarm.posterior import Posterior

__all__ = ["calibration_figures", "calibration_report", "format_summary", "write_outputs"]


def _rms_mm(cal: Calibration, belief: str) -> dict[str, float]:
    return {s: cal.predictions[belief][s].rms_error() * 1e3 for s in SPLITS}


def _belief_entry(cal: Calibration, name: str, belief: Posterior) -> dict:
    preds = cal.predictions[name]
    return {
        "mean": belief.as_dict(belief.mean),
        "sd": belief.as_dict(belief.sd),
        "corr": belief.corr.tolist(),
        "rms_mm": _rms_mm(cal, name),
        "sigma_mm": {s: preds[s].summary_mm() for s in SPLITS},
        "coverage": {s: preds[s].coverage() for s in SPLITS},
    }


def calibration_report(cal: Calibration, *, sensitivity: list[dict] | None = None) -> dict:
    """The report as a JSON-ready dict (keys documented in the README)."""
    from bayesarm import __version__

    ds = cal.dataset
    names = list(cal.model.names)
    reg, mle = cal.regression, cal.mle
    report = {
        "bayesarm_version": __version__,
        "dataset": {
            "name": ds.name,
            "source": ds.source,
            "num_lengths": {s: ds.lengths(s).num_lengths for s in SPLITS},
            "num_configurations": ds.num_configurations,
            "verification_holes": list(ds.verification_holes),
        },
        "likelihood": cal.model.normalisation,
        "k": cal.k,
        "level": math.erf(cal.k / math.sqrt(2.0)),
        "param_names": names,
        "nominal": {"rms_mm": _rms_mm(cal, "nominal")},
        "regression": {
            "deviation": dict(zip(names[:-1], reg.deviation.tolist(), strict=True)),
            "rms_mm": _rms_mm(cal, "regression"),
            "converged": reg.converged,
            "nfev": reg.diagnostics["nfev"],
            "jacobian_rank": reg.diagnostics["jacobian_rank"],
        },
        "mle": {
            "deviation": dict(zip(names[:-1], mle.deviation.tolist(), strict=True)),
            "lambda": mle.lam,
            "sigma_mm": math.exp(mle.lam) * 1e3,
            "log_likelihood": mle.diagnostics["log_likelihood"],
            "information": mle.diagnostics["information"],
        },
        "prior": _belief_entry(cal, "prior", cal.prior.to_posterior()),
        "fsbm": _belief_entry(cal, "fsbm", cal.fsbm),
    }
    if sensitivity is not None:
        report["sensitivity"] = sensitivity
    return report


def calibration_figures(cal: Calibration) -> dict[str, object]:
    """``{file name: matplotlib Figure}``: Fig. 5 (regression errors), Figs. 8 and 9 (prior and
    FSBM errors with bounds)."""
    preds = cal.predictions
    norm = cal.model.normalisation
    return {
        "regression_errors.png": plot_length_errors(
            preds["regression"], "Regression length errors"
        ),
        "prior_bounds.png": plot_errors_with_bounds(preds["prior"], "Prior"),
        "fsbm_bounds.png": plot_errors_with_bounds(
            preds["fsbm"], f"FSBM posterior ({norm} likelihood)"
        ),
    }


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


def render(cal: Calibration, *, sensitivity: list[dict] | None = None) -> dict[str, bytes]:
    """report.json and every figure, rendered in memory."""
    files = {
        "report.json": (
            json.dumps(calibration_report(cal, sensitivity=sensitivity), indent=2, allow_nan=False)
            + "\n"
        ).encode()
    }
    for name, fig in calibration_figures(cal).items():
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        files[name] = buf.getvalue()
    return files


def format_summary(cal: Calibration) -> str:
    """A short human summary of a calibration (what the CLI prints)."""
    rep = calibration_report(cal)
    lines = [
        f"bayesarm calibrate: {rep['dataset']['name']} "
        f"({rep['dataset']['num_lengths']['calibration']} calibration, "
        f"{rep['dataset']['num_lengths']['verification']} verification lengths), "
        f"{rep['likelihood']} likelihood, bounds +-{cal.k:g} sd ({100 * rep['level']:.1f} %)",
        f"{'':14s}{'RMS cal':>9s}{'RMS ver':>9s}{'s1':>8s}{'sqrt s2':>9s}{'s3':>7s}"
        f"{'cover cal':>11s}{'cover ver':>11s}   (mm, %)",
    ]
    for key in ("nominal", "regression", "prior", "fsbm"):
        r = rep[key]["rms_mm"]
        row = f"{key:14s}{r['calibration']:9.3f}{r['verification']:9.3f}"
        if key in ("prior", "fsbm"):
            sig = rep[key]["sigma_mm"]["verification"]
            cov = rep[key]["coverage"]
            row += (
                f"{sig['s1']:8.3f}{sig['s2']:9.3f}{sig['s3']:7.3f}"
                f"{100 * cov['calibration']:11.1f}{100 * cov['verification']:11.1f}"
            )
        lines.append(row)
    lines.append(f"MLE sigma {rep['mle']['sigma_mm']:.3f} mm; FSBM posterior:")
    fs = rep["fsbm"]
    for name in rep["param_names"]:
        lines.append(f"  {name:8s} {fs['mean'][name]: .6f} +- {fs['sd'][name]:.6f}")
    return "\n".join(lines)
