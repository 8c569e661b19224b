"""What a calibration warns about (:func:`calibration_warnings`): implausible data, results far
from the prior (units), few values per parameter at the MLE's expansion, noise levels at their
floor or flat, settings of another error model, parameters the data do not identify, and the
between-session sds estimated from few sessions (:func:`between_note`)."""

from __future__ import annotations

import math

import numpy as np

from bayesarm.inference.expansion import few_values
from bayesarm.measurements.dataset import Dataset
from bayesarm.model.model import Model
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior, unused_settings
from bayesarm.model.registry import joint_model_notes

__all__ = ["FAR_DEVIATION_SD", "FAR_NOISE_SD", "between_note", "calibration_warnings"]


def between_note(between: dict) -> str:
    parts = ", ".join(  # a setting's name says what and in which unit: session_offset_sd_mrad
        f"{key.removeprefix('session_').rsplit('_sd_', 1)[0].replace('_', ' ')} "
        f"{v['estimated']:.3g} {key.rsplit('_', 1)[1]} (stated {v['stated']:.3g})"
        for key, v in between.items()
        if isinstance(v, dict)
    )
    return (
        f"between-session sds estimated from the {between['sessions']} calibration sessions "
        f"(empirical Bayes, the stated sds counting as one session): {parts}; with few "
        "sessions these are rough: a new session's bounds rest on them"
    )


def _few_residuals(model: Model, data) -> list[str]:
    """A warning per kind whose ``n`` values fit ``p`` parameters that move them with ``p / n``
    large enough that the MLE's noise level, which FSBM expands at, is low by more than ~5 %
    (``E sigma_mle^2 = (n - p) / n sigma^2``): every FSBM sd is then too narrow by at least as
    much (measured by `bayesarm validate`: benchmarks/bench_validation.py)."""
    return [
        f"{n} {model.term(key).kind.quantity} values ({key}) for {p} parameters that move them: "
        f"the MLE noise level FSBM expands at is expected low by "
        f"~{100 * (1 - factor):.0f} % (sqrt((n - p) / n)), and FSBM's sds with it "
        "(`bayesarm validate` on the design measures how far); use --expansion marginal "
        "(noise levels that account for the fitted parameters), check with `bayesarm "
        "compare` (NUTS), or measure more"
        for key, (n, p, factor) in few_values(model, data).items()
    ]


#: Beyond these many prior sds from the prior mean a result is flagged: a deviation's FSBM mean
#: (the paper's own gamma2 lies 9.7 prior sds out: eq. (31)'s 3.14 mrad is tight), a noise
#: level's MLE (the paper's lambda: 5.0 sds below the prior's 4 mm; mm declared as m: ~35).
FAR_DEVIATION_SD, FAR_NOISE_SD = 20.0, 8.0


def _far_from_prior(model: Model, prior: Prior, mle: Posterior, fsbm: Posterior) -> list[str]:
    """Warnings for results that land implausibly far from the prior: wrong units, a wrong free
    set or a prior that does not describe the arm."""
    notes = []
    sd = np.sqrt(np.diag(prior.cov))
    kin = model.layout.kind_indices("kinematic")
    z = (np.asarray(fsbm.mean)[kin] - prior.mean[kin]) / sd[kin]
    far = [(model.names[i], v) for i, v in zip(kin, z, strict=True) if abs(v) > FAR_DEVIATION_SD]
    if far:
        listed = ", ".join(f"{n} {v:+.0f}" for n, v in far)
        notes.append(
            f"FSBM puts {listed} prior sds from their prior means (beyond "
            f"{FAR_DEVIATION_SD:g}): check the units of the arm table and the readings, the "
            "prior sds, and whether the free set can be identified (`bayesarm identify`)"
        )
    # with random effects the MLE holds them at zero and its noise levels take their share:
    # FSBM's (at the effects' mode) are the estimates to judge
    est, label = (fsbm, "FSBM") if model.held_by_fits.any() else (mle, "MLE")
    for term in model.terms:
        for i in np.arange(model.num_params)[model.layout.slice(term.noise)]:
            if model.names[i] in mle.diagnostics.get("at_lower_bound", []):
                continue  # not an estimate but an upper limit: calibrate says so
            zi = (float(est.mean[i]) - prior.mean[i]) / sd[i]
            if abs(zi) > FAR_NOISE_SD:
                notes.append(
                    f"the {label} noise level {model.names[i]} is "
                    f"{math.exp(est.mean[i]) * 1e3:.4g} "
                    f"mm, {zi:+.0f} prior sds from the prior's {math.exp(prior.mean[i]) * 1e3:.4g}"
                    f" mm ({term.key}): check the units of the measurements (mm declared as m?), "
                    "outliers, and the [prior] noise settings"
                )
    return notes


def calibration_warnings(
    dataset: Dataset,
    model: Model,
    data,
    prior: Prior,
    regression: Posterior | None,
    mle: Posterior,
    fsbm: Posterior,
    notes: list[str],
) -> list[str]:
    """Every warning of a calibration, ``notes`` (the fit's own: a fallback, the between-session
    sds) among them, in the order the printout gives them."""
    used = fsbm.diagnostics.get("expansion", {}).get("used", "mle")
    notes = (
        dataset.plausibility()
        + joint_model_notes(dataset)
        + _far_from_prior(model, prior, mle, fsbm)
        + notes
    )
    notes += _few_residuals(model, data) if used == "mle" else []
    bounded = mle.diagnostics.get("at_lower_bound", [])
    moved = fsbm.diagnostics.get("expanded_at_conditional_mode", [])
    if bounded:
        at = {n: model.names.index(n) for n in bounded}
        levels = ", ".join(  # an sd (log m) in mm, a fraction of a length (log) in mm/m
            f"{n} = {fsbm.mean[i]:.3g} ({math.exp(fsbm.mean[i]) * 1e3:.3g} "
            f"{'mm' if model.layout.units[i] == 'log m' else 'mm/m'})"
            for n, i in at.items()
        )
        notes.append(
            f"the likelihood is largest, and flat, with {', '.join(bounded)} at its lower bound "
            "(at or below its floor: the data cannot tell it from zero); FSBM expands it at its "
            f"posterior mode given the other parameters ({levels}), where the likelihood starts "
            "to fall, not at the bound (that would return its prior)"
        )
    for i in model.layout.kind_indices("noise"):
        if model.names[i] in moved:
            continue
        if fsbm.sd[i] > 0.95 * prior.sd[i]:
            notes.append(
                f"the likelihood is flat in {model.names[i]} at FSBM's expansion point (a noise "
                f"level at its floor or unidentified there): FSBM's {model.names[i]} is about its "
                "prior, not the posterior's; `bayesarm compare` (NUTS) or fit_laplace_map (the "
                "posterior mode) give the posterior's"
            )
    unused = unused_settings(model, dataset.prior_settings)
    if unused:
        notes.append(
            f"{dataset.source}: [prior] {', '.join(unused)} belong to another error model and "
            f"are not used under {'/'.join(sorted(set(model.error_models.values())))} errors "
            "(its own settings, or their defaults, are)"
        )
    moving = len(model.layout.kind_indices("kinematic", "placement"))
    if regression is not None and regression.diagnostics["jacobian_rank"] < moving:
        rank = regression.diagnostics["jacobian_rank"]
        notes.append(
            f"the calibration {model.keys[0]} identify only {rank} of the {moving} free "
            "parameters (rank of the residual Jacobian): regression and MLE are not unique, and "
            "FSBM's mean along the unidentified directions rests on the prior and the expansion "
            "point; `bayesarm identify` shows which parameters to fix"
        )
    elif regression is None and mle.cov is None and not bounded:
        notes.append(
            f"the information matrix at the MLE is {mle.diagnostics['information']}: FSBM's "
            "mean along the unidentified directions rests on the prior; `bayesarm identify` "
            "shows which parameters to fix"
        )
    return notes
