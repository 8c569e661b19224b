"""The printed summary of a calibration: what ``bayesarm calibrate`` shows, from its report
(:func:`bayesarm.report.calibration.calibration_report`)."""

from __future__ import annotations

import numpy as np

from bayesarm.report.calibration import calibration_report, placements
from bayesarm.workflows.calibration import Calibration

__all__ = ["format_summary"]


def _by_label_lines(table: dict) -> list[str]:
    return [
        f"  {name:12s}{split:>13s}{row['num']:6d} points  RMS "
        f"{row['rms_mm']:8.3f}  cover {100 * row['coverage']:6.1f}"
        for split, rows in table.items()
        for name, row in rows.items()
    ]


def _outlier_lines(entry: dict | None, belief: str, kind: str, most: int = 8) -> list[str]:
    """The outliers of both splits (:mod:`bayesarm.analysis.outliers`), the largest first."""
    if entry is None:
        return []
    first = next(iter(entry.values()))
    lines = [
        f"outliers ({belief.upper()}; errors beyond {first['radius_mm']:.3g} mm, the 99.9 % "
        "radius of the scale's normal; down-weighed in the fit, worth a look):"
    ]
    for split, e in entry.items():
        found = e["outliers"]
        listed = ", ".join(
            f"{o['id']} {o['error_mm']:.3g} mm (w {o['weight']:.2g})" for o in found[:most]
        )
        more = f", and {len(found) - most} more (report.json)" if len(found) > most else ""
        lines.append(
            f"  {split}: {len(found)} of {e['num']} {kind}" + (f": {listed}{more}" if found else "")
        )
    return lines


def _hole_lines(cal: Calibration) -> list[str]:
    """The certified holes' errors under the recommended belief (um, +- sd), where the model
    has them (:mod:`bayesarm.model.holes`)."""
    if all(b.name != "holes" for b in cal.model.layout.blocks):
        return []
    belief = cal.recommended
    b = belief.block("holes")
    mean, sd = np.reshape(b.mean, (-1, 3)) * 1e6, np.reshape(b.sd, (-1, 3)) * 1e6
    holes = [n.split(".")[0] for n in b.names[::3]]
    lines = [f"holes (um off the certificate, x y z +- sd; {belief.engine.upper()}):"]
    for h, m, e in zip(holes, mean, sd, strict=True):
        values = "  ".join(f"{v:7.2f} +- {u:.2f}" for v, u in zip(m, e, strict=True))
        lines.append(f"  {h:8s}{values}")
    return lines


def format_summary(cal: Calibration) -> str:
    """A short human summary of a calibration (what the CLI prints)."""
    rep = calibration_report(cal)
    ds = rep["dataset"]
    counts = [
        f"{ds[f'num_{k}']['calibration']} calibration, {ds[f'num_{k}']['verification']} "
        f"verification {k}"
        for k in cal.model.keys
    ]
    if "num_postures" in ds:  # several markers: a row per marker seen at a posture
        post = ds["num_postures"]
        counts[cal.model.keys.index("points")] += (
            f" at {post['calibration']} + {post['verification']} postures, "
            f"{len(ds['markers'])} markers"
        )
    lines = [
        f"bayesarm calibrate: {ds['name']} ({'; '.join(counts)}), {rep['likelihood']} "
        f"likelihood, bounds +-{cal.k:g} sd ({100 * rep['level']:.1f} %)"
    ]
    expansion = rep["fsbm"].get("expansion")
    if expansion:
        where = {"mle": "the MLE", "marginal": "the marginal noise levels"}[expansion["used"]]
        lines.append(f"FSBM expanded at {where} ({expansion['asked']}: {expansion['why']})")
    header = (
        f"{'':14s}{'RMS cal':>9s}{'RMS ver':>9s}{'s1':>8s}{'sqrt s2':>9s}{'s3':>7s}"
        f"{'cover cal':>11s}{'cover ver':>11s}   (mm, %)"
    )
    for kind in cal.model.keys:
        term = cal.model.term(kind)
        per = " (RMS of 3-D errors; s1, s2, s3 and coverage per coordinate)"
        lines += [f"{kind}{per if len(term.kind.components) > 1 else ''}:", header]
        for belief in ("nominal", "regression", "prior", "fsbm", "nuts"):
            entry = rep.get(belief, {}).get(kind)
            if entry is None:
                continue
            r = entry["rms_mm"]
            text = f"{belief:14s}{r['calibration']:9.3f}{r['verification']:9.3f}"
            if "sigma_mm" in entry:
                sig, cov = entry["sigma_mm"]["verification"], entry["coverage"]
                text += (
                    f"{sig['s1']:8.3f}{sig['s2']:9.3f}{sig['s3']:7.3f}"
                    f"{100 * cov['calibration']:11.1f}{100 * cov['verification']:11.1f}"
                )
            lines.append(text)
            given = entry.get("verification_given_calibration")
            if given is not None:
                sig = given["sigma_mm"]
                lines.append(
                    f"{'  given cal.':14s}{'':9s}{given['rms_mm']:9.3f}{sig['s1']:8.3f}"
                    f"{sig['s2']:9.3f}{sig['s3']:7.3f}{'':11s}{100 * given['coverage']:11.1f}"
                )
        chosen = "nuts" if cal.recommended is cal.nuts else "fsbm"
        for field, note in (("session", "; a held-out session is a new day"), ("marker", "")):
            table = rep[chosen].get(kind, {}).get(f"by_{field}")
            if table:
                lines.append(f"by {field} ({chosen.upper()}{note}):")
                lines.extend(_by_label_lines(table))
        lines += _outlier_lines(rep[chosen].get(kind, {}).get("outliers"), chosen, kind)
        noise = rep["mle"]["noise"][kind]
        lines.append(f"MLE sigma of a {term.kind.quantity} {noise['sigma_mm']:.4g} mm")
    lines += _hole_lines(cal)
    for block, desc in placements(cal, cal.fsbm).items():
        if "offset_mm" in desc:  # markers (bayesarm.model.markers.Markers.describe)
            values = ", ".join(
                f"{m} " + " ".join(f"{v:.3f}" for v in at) for m, at in desc["offset_mm"].items()
            )
            lines.append(f"{block} (FSBM, mm from {desc['reference']} in the tip link): {values}")
            continue
        if "harmonics" in desc:  # bayesarm.model.encoders.EncoderErrors.describe
            values = ", ".join(
                f"{j} {h}: sin {row['sin_urad']:.3g} +- {row['sin_sd_urad']:.2g}, "
                f"cos {row['cos_urad']:.3g} +- {row['cos_sd_urad']:.2g}"
                for j, rows in desc["joints"].items()
                for h, row in rows.items()
            )
            lines.append(f"{block} (FSBM, urad): {values}")
            continue
        if "joints" in desc:  # compliance (bayesarm.model.compliance.Compliance.describe)
            values = ", ".join(
                f"{j} {row['compliance']:.3g} +- {row['sd']:.2g} {row['unit']}"
                for j, row in desc["joints"].items()
            )
            lines.append(f"{block} (FSBM): {values}")
            continue
        values = ", ".join(
            f"{k} " + " ".join(f"{v:.6f}" for v in desc[k])
            for k in desc
            if k not in ("description", "sd", "matrix")
        )
        lines.append(f"{block} (FSBM): {values}")
    chosen = "nuts" if cal.recommended is cal.nuts else "fsbm"
    lines.append(f"{chosen.upper()} posterior (m, rad; noise levels log m):")
    fs = rep[chosen]
    random = {n for n, h in zip(cal.model.names, cal.model.held_by_fits, strict=True) if h}
    for name in rep["param_names"]:
        if name not in random:
            lines.append(f"  {name:13s} {fs['mean'][name]: .8g} +- {fs['sd'][name]:.3g}")
    if random:
        counts = [
            f"{block.name} {len(block.names)}"
            for block in cal.model.layout.blocks
            if block.kind == "random"
        ]
        lines.append(f"  and {len(random)} random effects ({', '.join(counts)}: report.json)")
    if cal.recommendation is not None:
        from bayesarm.workflows.recommendation import summary_line

        lines.append(summary_line(cal.recommendation))
    return "\n".join(lines)
