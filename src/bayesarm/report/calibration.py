"""``report.json``, figures and the calibrated arm of a calibration (the printed summary:
:mod:`bayesarm.report.summary`).

The JSON keys are an interface scripts rely on (see README): every kind of measurement has its
entries under its key (``lengths``, ``points``). Means, sds and deviations are SI (m, rad, log m
for the noise levels); everything named ``*_mm`` is in mm.
"""

from __future__ import annotations

import json
import math

import numpy as np

from bayesarm.arms.urdf import UrdfArm
from bayesarm.measurements.dataset import SPLITS
from bayesarm.model.posterior import Posterior
from bayesarm.plots import plot_errors, plot_errors_with_bounds
from bayesarm.report.render import render_files, version
from bayesarm.report.urdf import URDF_FILE
from bayesarm.workflows.calibration import Calibration

__all__ = [
    "calibrated_arm_files",
    "calibrated_arm_toml",
    "calibration_figures",
    "calibration_report",
    "conditional_entry",
    "prediction_entry",
    "render_calibration",
]


def prediction_entry(preds: dict, labels: dict | None = None) -> dict:
    """RMS error, sd components and coverage of both splits (mm) of one kind's predictions (for
    points: RMS of 3-D errors; sd components and coverage per coordinate); with ``labels``
    (``{"session": the dataset's session names, "marker": its marker names}``, those it has),
    the same per session and per marker of each split (``by_session``, ``by_marker``)."""
    entry = {
        "rms_mm": {s: preds[s].rms_error() * 1e3 for s in SPLITS},
        "sigma_mm": {s: preds[s].summary_mm() for s in SPLITS},
        "coverage": {s: preds[s].coverage() for s in SPLITS},
    }
    for field, names in (labels or {}).items():
        if names:
            entry[f"by_{field}"] = {s: by_label(preds[s], field, names) for s in SPLITS}
    return entry


def by_label(pred, field: str, names: tuple[str, ...]) -> dict:
    """``{name: {num, rms_mm, coverage}}`` of one split's points per value of a label
    (``field``: "session" or "marker", the names its indices point into), for those the split
    has (a held-out session is a new day: its bounds carry the between-session variance)."""
    index = np.asarray(getattr(pred.data, field))
    out = {}
    for i, name in enumerate(names):
        keep = index == i
        if keep.any():
            err = pred.error[keep].reshape(int(keep.sum()), -1)
            out[name] = {
                "num": int(keep.sum()),
                "rms_mm": float(np.sqrt(np.mean(np.sum(err**2, axis=-1))) * 1e3),
                "coverage": float(np.mean(pred.covered[keep])),
            }
    return out


def conditional_entry(pred) -> dict:
    """RMS error, sd components and coverage (mm) of verification values predicted given the
    calibration values (:meth:`Calibration.predict_given`), and how many they are given."""
    return {
        "rms_mm": pred.rms_error() * 1e3,
        "sigma_mm": pred.summary_mm(),
        "coverage": pred.coverage(),
        "given": pred.given,
    }


def _belief_entry(cal: Calibration, name: str, belief: Posterior) -> dict:
    entry = {
        "mean": belief.as_dict(belief.mean),
        "sd": belief.as_dict(belief.sd),
        "corr": belief.corr.tolist(),
    }
    for kind, preds in cal.predictions.get(name, {}).items():
        labels = {"session": cal.dataset.sessions, "marker": cal.dataset.markers}
        entry[kind] = prediction_entry(preds, labels if kind == "points" else None)
    for kind, pred in cal.conditional_predictions.get(name, {}).items():
        entry[kind]["verification_given_calibration"] = conditional_entry(pred)
    if name in ("fsbm", "nuts"):
        for kind, splits in cal.outliers(belief).items():
            entry[kind]["outliers"] = {s: o.as_dict() for s, o in splits.items()}
    return entry


def placements(cal: Calibration, belief: Posterior) -> dict:
    """``{block: description}`` of every block a kind adds (the ``base`` placement, ``markers``,
    ``compliance``) under ``belief`` (session effects are parameters of their own, in the
    belief's mean and sd)."""
    out = {}
    for term in cal.model.terms:
        for block in term.kind.placement_blocks(cal.model.arm):
            if block.kind == "random":
                continue
            b = belief.block(block.name)
            deviation = belief.block("deviation").mean
            out[block.name] = term.kind.describe_placement(
                block.name, b.mean, b.sd, cal.model.arm.calibrated(deviation)
            )
    return out


def _noise(cal: Calibration, belief: Posterior) -> dict:
    return {
        t.key: {
            "parameter": t.noise,
            "value": belief.value(t.noise),
            "error_model": t.error_model,
            **t.describe_noise(np.asarray(belief.block(t.noise).mean)),
        }
        for t in cal.model.terms
    }


def calibration_report(
    cal: Calibration,
    *,
    sensitivity: list[dict] | None = None,
    sessions: list[dict] | None = None,
) -> dict:
    """The report as a JSON-ready dict (keys documented in the README)."""
    model, reg, mle = cal.model, cal.regression, cal.mle
    report = {
        "bayesarm_version": version(),
        "dataset": cal.dataset.describe(),
        "model": model.describe(),
        "likelihood": model.normalisation,
        "k": cal.k,
        "level": math.erf(cal.k / math.sqrt(2.0)),
        "param_names": list(model.names),
        "nominal": {
            kind: {"rms_mm": prediction_entry(p)["rms_mm"]}
            for kind, p in cal.predictions["nominal"].items()
        },
    }
    if reg is not None:
        report["regression"] = {
            "deviation": reg.block("deviation").as_dict(reg.deviation),
            **{
                kind: {"rms_mm": prediction_entry(p)["rms_mm"]}
                for kind, p in cal.predictions["regression"].items()
            },
            "converged": reg.converged,
            "num_steps": reg.diagnostics["num_steps"],
            "jacobian_rank": reg.diagnostics["jacobian_rank"],
        }
    report["mle"] = {
        "deviation": mle.block("deviation").as_dict(mle.deviation),
        "noise": _noise(cal, mle),
        "log_likelihood": mle.diagnostics["log_likelihood"],
        "information": mle.diagnostics["information"],
    }
    report.update(placements(cal, cal.fsbm))
    report["warnings"] = list(cal.warnings)
    report["prior"] = _belief_entry(cal, "prior", cal.prior.to_posterior())
    report["fsbm"] = _belief_entry(cal, "fsbm", cal.fsbm)
    report["fsbm"]["noise"] = _noise(cal, cal.fsbm)
    report["fsbm"]["engine"] = cal.fsbm.engine  # "fsbm", or "fsbm-marginal" (--expansion)
    if "expansion" in cal.fsbm.diagnostics:  # {asked, used, why}: calibrate's choice
        report["fsbm"]["expansion"] = dict(cal.fsbm.diagnostics["expansion"])
    if "between_session_sd" in cal.fsbm.diagnostics:
        report["fsbm"]["between_session_sd"] = cal.fsbm.diagnostics["between_session_sd"]
    if cal.nuts is not None:
        report["nuts"] = _belief_entry(cal, "nuts", cal.nuts)
        report["nuts"]["noise"] = _noise(cal, cal.nuts)
        report["nuts"]["engine"] = cal.nuts.engine
    if cal.recommendation is not None:
        report["recommended"] = cal.recommendation["recommended"]
        report["recommendation"] = cal.recommendation
    if sensitivity is not None:
        report["sensitivity"] = sensitivity
    if sessions is not None:  # bayesarm.workflows.sessions.leave_one_session_out
        report["leave_one_session_out"] = sessions
    return report


def calibration_figures(cal: Calibration) -> dict[str, object]:
    """``{file name: Figure}``, per kind: the regression's sorted errors (Fig. 5) and the prior's
    and FSBM's errors with bounds (Figs. 8 and 9), where they are predicted."""
    norm = cal.model.normalisation
    figures = {}
    titles = {
        "regression": "Regression errors",
        "prior": "Prior",
        "fsbm": f"FSBM posterior ({norm} likelihood"
        + (", marginal expansion)" if cal.fsbm.engine == "fsbm-marginal" else ")"),
    }
    for belief, title in titles.items():
        for kind, preds in cal.predictions.get(belief, {}).items():
            plot = plot_errors if belief == "regression" else plot_errors_with_bounds
            figures[f"{belief}_{kind}.png"] = plot(preds, f"{title}, {kind}")
    return figures


def calibrated_arm_toml(cal: Calibration) -> str:
    """The arm with the recommended posterior's mean applied (:attr:`Calibration.recommended`:
    FSBM's, or NUTS's where the check rejected FSBM), in the dataset arm format (reloadable with
    ``[arm] file = "calibrated_arm.toml"``), with every placement as a table of its own (the arm
    loader ignores them); sds and correlations are in report.json."""
    from bayesarm.datasets import arm_to_toml

    ds, fsbm = cal.dataset, cal.recommended
    calibrated = ds.arm.calibrated(fsbm.deviation)
    sd = ", ".join(f"{n} {v:.3g}" for n, v in zip(fsbm.names, fsbm.sd, strict=True))
    engine = "NUTS" if fsbm is cal.nuts else "FSBM"
    header = (
        f"Calibrated by bayesarm {version()}: {engine} posterior mean ({cal.model.normalisation} "
        f"likelihood) of dataset {ds.name!r}\n({ds.source}).\n"
        f"Posterior sds (m, rad; noise levels log m): {sd}"
    )
    for kind, noise in _noise(cal, fsbm).items():
        term = cal.model.term(kind)
        header += (
            f"\nThe sd of a {term.kind.quantity} ({kind}, {term.error_model} errors) is "
            f"{noise['sigma_mm']:.4f} mm."
        )
    text = arm_to_toml(calibrated, header=header, urdf=URDF_FILE)
    for block, desc in placements(cal, fsbm).items():
        text += f"\n# {desc['description']} ({engine} mean; sds in report.json).\n[{block}]\n"
        for key, value in desc.items():
            if key in ("description", "sd"):
                continue
            if isinstance(value, list) and value and isinstance(value[0], list):
                rows = ",\n".join(f"  {json.dumps(r)}" for r in value)
                text += f"{key} = [\n{rows},\n]\n"
            else:
                text += f"{key} = {_toml_value(value)}\n"
    return text


def _toml_value(value) -> str:
    """A number, string, list or table (dict: an inline table, its keys quoted) as TOML."""
    if isinstance(value, dict):
        cells = ", ".join(f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in value.items())
        return f"{{ {cells} }}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return json.dumps(value)


def render_calibration(
    cal: Calibration,
    *,
    sensitivity: list[dict] | None = None,
    sessions: list[dict] | None = None,
) -> dict:
    """report.json, calibrated_arm.toml and every figure, rendered in memory."""
    report = calibration_report(cal, sensitivity=sensitivity, sessions=sessions)
    files = render_files("report.json", report, calibration_figures(cal))
    files.update(calibrated_arm_files(cal))
    return files


def calibrated_arm_files(cal: Calibration) -> dict[str, bytes]:
    """``calibrated_arm.toml``; for a URDF arm also the calibrated URDF it names and the sidecar
    of the deviations' posterior (:mod:`bayesarm.report.urdf`)."""
    files = {"calibrated_arm.toml": calibrated_arm_toml(cal).encode()}
    if isinstance(cal.dataset.arm, UrdfArm):
        from bayesarm.datasets.urdf import calibrated_urdf
        from bayesarm.report.urdf import SIDECAR_FILE, urdf_sidecar

        calibrated = cal.dataset.arm.calibrated(cal.recommended.deviation)
        files[URDF_FILE] = calibrated_urdf(calibrated)
        files[SIDECAR_FILE] = (json.dumps(urdf_sidecar(cal), indent=2) + "\n").encode()
    return files
