"""Which error model do the data support? PSIS-LOO by configuration and the Laplace evidence.

A model compared is a noise model with the joint models it switches on
(:func:`bayesarm.model.registry.model_variant`: ``"iid"``, ``"student-t"``,
``"iid+compliance"``, ``"iid+encoder"``); by default every noise model of
:data:`~bayesarm.model.registry.NOISE_MODELS` that fits the dataset's kinds, with the joint
models it declares, and its own model with each joint model that applies toggled
(:func:`~bayesarm.model.registry.model_variants_for`). For each the dataset is calibrated (MLE,
FSBM), its posterior mode found (Laplace) and its exact posterior sampled with NUTS. Then:

- **PSIS-LOO** (ArviZ's ``loo``): the expected log predictive density of each left-out group,
  estimated from the NUTS draws by Pareto-smoothed importance sampling. A group is one
  configuration (all its lengths: they share its seatings, so leaving out one length would let
  the others predict it) or one point. Pareto k-hat per group says where the estimate is
  unreliable (> ArviZ's threshold, about 0.7). Such a group's elpd is computed exactly instead
  (up to ``loo_refits`` groups per model): NUTS samples the posterior of the data without the
  group (:func:`~bayesarm.inference.nuts.fit_nuts` with ``leave_out``; one compiled program for
  every group, the left-out values weights of its argument), and ``elpd_g = log mean_s
  p(y_g | x_s)`` over those draws, what PSIS estimates by reweighting (Vehtari, Gelman and Gabry
  2017, section 2.1: refit where k-hat is above 0.7). A group still unresolved (beyond the
  limit, or its refit untrustworthy by R-hat, ESS or divergences) is named in the warnings.
  Models are compared by the paired difference of their per-group elpd, with its standard
  error ``sqrt(n var(d_i))``.
- **Evidence** ``log p(y)`` (:mod:`bayesarm.inference.evidence`): Laplace's at the posterior
  mode, and bridge sampling's from the NUTS draws with its Monte Carlo error (exact where the
  posterior is not Gaussian, up to that error). Both models are densities of the same measured
  values, so the numbers compare; a bridge difference has the se of the two estimates' errors
  together.

The verdict prefers the model with the larger elpd when the difference exceeds twice its
standard error, and says so otherwise.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import scipy.special
import scipy.stats

from bayesarm import _arviz
from bayesarm.errors import (
    DataError,
    NumericalError,
    check_seed,
    count,
    expect,
    label_list,
    typed_fields,
)
from bayesarm.inference.draws import pointwise_log_likelihood_fn
from bayesarm.inference.evidence import bridge_evidence, laplace_evidence
from bayesarm.inference.laplace import fit_laplace_map
from bayesarm.inference.posterior_density import pointwise_shapes
from bayesarm.measurements.dataset import Dataset
from bayesarm.model.model import Model
from bayesarm.model.registry import model_variant, model_variants_for
from bayesarm.workflows.calibration import calibrate

__all__ = [
    "ModelComparison",
    "compare_models",
    "group_log_likelihood",
    "group_weights",
]

#: An elpd difference is called decisive above this many standard errors.
DECISIVE_SE = 2.0


def group_log_likelihood(model: Model, draws: np.ndarray, data) -> tuple[np.ndarray, list[str]]:
    """The log-likelihood of every LOO group (:meth:`Term.loo_groups`) at every draw:
    ``(array (chains, draws, num_groups), group names)``, groups of all kinds side by side."""
    data = model.check_data(data)
    chains, num, p = draws.shape
    pointwise = pointwise_log_likelihood_fn(model)(jnp.asarray(draws.reshape(-1, p)), data)
    columns, names = [], []
    for term in model.terms:
        values = term.kind.flat(pointwise[term.key])
        values = values.reshape(values.shape[0], values.shape[1], -1).sum(axis=-1)
        labels = np.asarray(term.loo_groups(data[term.key]))
        groups, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
        order = np.argsort(first)  # groups in the order of the data
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        summed = np.zeros((values.shape[0], groups.size))
        np.add.at(summed.T, rank[inverse], values.T)
        columns.append(summed)
        names += [f"{term.key}:{g}" for g in groups[order].tolist()]
    return np.concatenate(columns, axis=1).reshape(chains, num, -1), names


def group_weights(model: Model, data, point, group: str) -> dict:
    """``{kind: weights}`` that pick one LOO group (a name of :func:`group_log_likelihood`)
    out of the model's pointwise log-likelihood: 1 for its values, 0 elsewhere (the
    ``leave_out`` of :func:`~bayesarm.inference.nuts.fit_nuts`)."""
    data = model.check_data(data)
    shapes = pointwise_shapes(model, data, point)
    weights = {}
    for term in model.terms:
        shape = shapes[term.key]
        labels = [f"{term.key}:{g}" for g in term.loo_groups(data[term.key])]
        chosen = np.asarray(labels) == group
        weights[term.key] = np.broadcast_to(
            chosen.reshape(chosen.shape + (1,) * (len(shape) - 1)), shape
        ).astype(np.float64)
    return weights


def _refit_groups(key, cal, loo: dict, groups: list[str], limit: int, options) -> dict:
    """The exact elpd of each group whose Pareto k is above ArviZ's threshold (the ``limit``
    with the highest k), by a NUTS refit without it: ``{group: {elpd, pareto_k, trustworthy,
    problems, seconds}}`` (the module's description)."""
    high = np.flatnonzero(loo["pareto_k"] > loo["good_k"])
    high = high[np.argsort(-loo["pareto_k"][high])][:limit]
    refits = {}
    for index, group_key in zip(high, jax.random.split(key, max(len(high), 1)), strict=False):
        group = groups[index]
        weights = group_weights(cal.model, cal.data, cal.fsbm.mean, group)
        refit, diag = cal.exact_posterior(group_key, leave_out=weights, **options)
        values = group_log_likelihood(cal.model, refit.draws, cal.data)[0][..., index].ravel()
        refits[group] = {
            "elpd": float(scipy.special.logsumexp(values) - math.log(values.size)),
            "psis_elpd": float(loo["elpd_i"][index]),
            "pareto_k": float(loo["pareto_k"][index]),
            "trustworthy": bool(diag["trustworthy"]),
            "problems": list(diag["problems"]),
            "seconds": float(refit.diagnostics.get("seconds", float("nan"))),
        }
    return refits


def _with_refits(loo: dict, groups: list[str], refits: dict) -> dict:
    """``loo`` with the trustworthy refits' exact elpd in place of PSIS's (elpd, se and p
    recomputed: ``p = lppd - elpd``), and ``refits`` and ``unresolved`` (groups above the k
    threshold still on PSIS's estimate) added."""
    elpd_i = loo["elpd_i"].copy()
    for group, refit in refits.items():
        if refit["trustworthy"]:
            elpd_i[groups.index(group)] = refit["elpd"]
    high = loo["pareto_k"] > loo["good_k"]
    unresolved = [
        g
        for g, h in zip(groups, high, strict=True)
        if h and not (g in refits and refits[g]["trustworthy"])
    ]
    elpd = float(elpd_i.sum())
    return {
        **loo,
        "elpd": elpd,
        "se": float(math.sqrt(elpd_i.size * np.var(elpd_i))),
        "p": loo["p"] - (elpd - loo["elpd"]),
        "elpd_i": elpd_i,
        "refits": refits,
        "unresolved": unresolved,
    }


@dataclasses.dataclass(frozen=True, eq=False)
class ModelComparison:
    """Every error model's fit and scores, the pairwise differences and a verdict.

    ``entries[name]``: ``calibration`` (:class:`~bayesarm.workflows.calibration.Calibration`),
    ``laplace``, ``nuts`` (Posteriors), ``diagnostics`` (of NUTS), ``loo`` (elpd, se, p, k-hat
    per group, with ``refits`` and ``unresolved``), ``log_evidence`` (Laplace's), ``bridge``
    (bridge sampling's: :func:`~bayesarm.inference.evidence.bridge_sampling`'s dict, or None),
    ``nuts_predictions`` (``{kind: {split: Prediction}}``) and ``nuts_given``
    (``{kind: Prediction}``: the verification values given the calibration ones, where errors
    are correlated). ``differences[(a, b)]``: elpd of ``a`` minus ``b`` with its se, and the
    log-evidence differences (Laplace's; bridge sampling's with its se).
    """

    dataset: Dataset
    entries: dict
    groups: list[str]
    differences: dict
    best: str
    verdict: str
    warnings: tuple[str, ...]

    def __post_init__(self):
        typed_fields(self)


def compare_models(
    dataset: Dataset,
    error_models=None,
    *,
    seed: int = 0,
    num_chains: int = 4,
    num_warmup: int = 1000,
    num_samples: int = 1000,
    loo_refits: int = 20,
    **prior_overrides,
) -> ModelComparison:
    """Fit ``dataset`` under every model in ``error_models`` (names of noise models, each with
    ``+`` and the joint models it switches on, :func:`~bayesarm.model.registry.model_variant`;
    default: :func:`~bayesarm.model.registry.model_variants_for`) and compare them (see the
    module's description). Raises DataError, before any fit, for an unknown or inapplicable
    model name, or fewer than two models. ``loo_refits``: at most this many groups per model
    whose PSIS-LOO k-hat is above ArviZ's threshold get their elpd by an exact refit (0: none).
    """
    expect(dataset, Dataset, "compare_models: dataset", "bayesarm.load_dataset(path)")
    from bayesarm.inference.nuts import check_nuts_options

    options = dict(num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples)
    check_nuts_options(**options)
    count(loo_refits, "compare_models: loo_refits", 0)
    names = list(
        model_variants_for(dataset)
        if error_models is None
        else label_list(error_models, "compare_models: error_models")
    )
    if len(names) < 2 or len(set(names)) != len(names):
        raise DataError(f"compare_models needs two or more distinct models, got {names}")
    seed = check_seed(seed)
    variants = {name: model_variant(dataset, name) for name in names}
    keys = jax.random.split(jax.random.PRNGKey(seed), len(names))
    entries, notes = {}, []
    groups = None
    for key, name in zip(keys, names, strict=True):
        cal = calibrate(variants[name], **prior_overrides)
        laplace = fit_laplace_map(cal.model, cal.data, cal.prior, init=cal.fsbm)
        nuts, diagnostics = cal.exact_posterior(key, **options)
        if not diagnostics["trustworthy"]:
            notes.append(f"{name}: NUTS is not trustworthy: {'; '.join(diagnostics['problems'])}")
        ll, labels = group_log_likelihood(cal.model, nuts.draws, cal.data)
        if groups is not None and labels != groups:
            raise DataError("the error models' LOO groups differ: they cannot be compared")
        groups = labels
        loo = _arviz.loo(ll, labels)
        refits = _refit_groups(jax.random.fold_in(key, 1), cal, loo, labels, loo_refits, options)
        loo = _with_refits(loo, labels, refits)
        notes += _loo_notes(name, loo, len(labels))
        entries[name] = {
            "calibration": cal,
            "laplace": laplace,
            "nuts": nuts,
            "diagnostics": diagnostics,
            "loo": loo,
            "log_evidence": laplace_evidence(cal.model, cal.data, cal.prior, laplace),
            "bridge": _bridge(jax.random.fold_in(key, 2), cal, nuts, name, notes),
            # the exact posterior's bounds, marginal and given the calibration values
            "nuts_predictions": cal.predict(nuts),
            "nuts_given": cal.predict_given(nuts),
        }
    differences = {}
    for a in names:
        for b in names:
            if a != b:
                d = entries[a]["loo"]["elpd_i"] - entries[b]["loo"]["elpd_i"]
                differences[(a, b)] = {
                    "elpd_diff": float(d.sum()),
                    "se": float(math.sqrt(d.size * np.var(d))),
                    "log_evidence_diff": entries[a]["log_evidence"] - entries[b]["log_evidence"],
                    **_bridge_difference(entries[a]["bridge"], entries[b]["bridge"]),
                }
    best = max(names, key=lambda n: entries[n]["loo"]["elpd"])
    verdict = _verdict(best, names, differences)
    return ModelComparison(
        dataset=dataset,
        entries=entries,
        groups=groups,
        differences=differences,
        best=best,
        verdict=verdict,
        warnings=tuple(notes),
    )


def _bridge(key, cal, nuts, name: str, notes: list) -> dict | None:
    """Bridge sampling's evidence from the NUTS draws, or None (with a note) where it fails."""
    try:
        return bridge_evidence(key, cal.model, cal.data, cal.prior, nuts)
    except NumericalError as err:
        notes.append(f"{name}: no bridge-sampling evidence: {err}")
        return None


def _bridge_difference(a: dict | None, b: dict | None) -> dict:
    if a is None or b is None:
        return {"log_evidence_bridge_diff": None, "log_evidence_bridge_diff_se": None}
    return {
        "log_evidence_bridge_diff": a["log_evidence"] - b["log_evidence"],
        "log_evidence_bridge_diff_se": math.hypot(a["se"], b["se"]),
    }


def _loo_notes(name: str, loo: dict, num_groups: int) -> list[str]:
    """Sentences on the groups PSIS could not estimate: refitted, or still unresolved."""
    notes = []
    done = {g: r for g, r in loo["refits"].items() if r["trustworthy"]}
    if done:
        shift = sum(r["psis_elpd"] - r["elpd"] for r in done.values())
        notes.append(
            f"{name}: {len(done)} group(s) with Pareto k > {loo['good_k']:.2f} have their elpd "
            f"from exact refits without them (NUTS; PSIS had their sum {shift:+.1f} nats off)"
        )
    for group, refit in loo["refits"].items():
        if not refit["trustworthy"]:
            notes.append(
                f"{name}: the refit without {group} fails its diagnostics ("
                + "; ".join(refit["problems"])
                + "): PSIS's elpd kept"
            )
    bad = loo["unresolved"]
    if bad:
        notes.append(
            f"{name}: PSIS-LOO is unreliable for {len(bad)} of {num_groups} groups "
            f"(Pareto k > {loo['good_k']:.2f}, no trustworthy refit: {', '.join(bad[:5])}"
            f"{', ...' if len(bad) > 5 else ''}); their elpd is optimistic (raise loo_refits)"
        )
    return notes


def _verdict(best: str, names: list[str], differences: dict) -> str:
    parts = []
    for other in names:
        if other == best:
            continue
        d = differences[(best, other)]
        decisive = d["elpd_diff"] > DECISIVE_SE * d["se"]
        parts.append(
            f"{best} over {other}: elpd +{d['elpd_diff']:.1f} +- {d['se']:.1f} "
            f"({'decisive' if decisive else 'within ' + str(DECISIVE_SE) + ' se: not decisive'})"
            f", log evidence {d['log_evidence_diff']:+.1f} (Laplace)"
            + (
                ""
                if d["log_evidence_bridge_diff"] is None
                else f" {d['log_evidence_bridge_diff']:+.1f} +- "
                f"{d['log_evidence_bridge_diff_se']:.1f} (bridge sampling)"
            )
        )
    return f"{best} predicts left-out groups best; " + "; ".join(parts)
