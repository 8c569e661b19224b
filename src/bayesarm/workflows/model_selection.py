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
  unreliable (> ArviZ's threshold, about 0.7). Models are compared by the paired difference of
  their per-group elpd, with its standard error ``sqrt(n var(d_i))``.
- **Laplace evidence** ``log p(y) ~ l(x*) + log p0(x*) + p/2 log 2 pi + 1/2 log det Sigma*`` at
  the posterior mode ``x*`` with the inverse curvature ``Sigma*`` there (the Laplace result's
  covariance). Both models are densities of the same measured values, so the numbers compare.

The verdict prefers the model with the larger elpd when the difference exceeds twice its
standard error, and says so otherwise.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from bayesarm import _arviz
from bayesarm.errors import DataError, NumericalError, check_seed, expect
from bayesarm.inference.draws import pointwise_log_likelihood_fn
from bayesarm.inference.laplace import fit_laplace_map
from bayesarm.measurements.dataset import Dataset
from bayesarm.model.model import Model, compiled
from bayesarm.model.posterior import Posterior
from bayesarm.model.priors import Prior
from bayesarm.model.registry import model_variant, model_variants_for
from bayesarm.workflows.calibration import calibrate

__all__ = ["ModelComparison", "compare_models", "group_log_likelihood", "laplace_evidence"]

#: An elpd difference is called decisive above this many standard errors.
DECISIVE_SE = 2.0


def laplace_evidence(model: Model, data, prior: Prior, mode: Posterior) -> float:
    """``log p(y)`` by the Laplace approximation at the posterior mode (``mode``: the result of
    :func:`bayesarm.fit_laplace_map`), nats."""
    data = model.check_data(data)
    x = np.asarray(mode.mean)
    loglik = float(compiled(model).log_likelihood(jnp.asarray(x), data))
    logprior = float(scipy.stats.multivariate_normal(prior.mean, prior.cov).logpdf(x))
    sign, logdet = np.linalg.slogdet(mode.cov)
    if sign <= 0:
        raise NumericalError("the Laplace covariance is not positive definite: no evidence")
    return loglik + logprior + 0.5 * x.size * math.log(2 * math.pi) + 0.5 * logdet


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


@dataclasses.dataclass(frozen=True, eq=False)
class ModelComparison:
    """Every error model's fit and scores, the pairwise differences and a verdict.

    ``entries[name]``: ``calibration`` (:class:`~bayesarm.workflows.calibration.Calibration`),
    ``laplace``,
    ``nuts`` (Posteriors), ``diagnostics`` (of NUTS), ``loo`` (elpd, se, p, k-hat per group),
    ``log_evidence``, ``nuts_predictions`` (``{kind: {split: Prediction}}``) and ``nuts_given``
    (``{kind: Prediction}``: the verification values given the calibration ones, where errors
    are correlated). ``differences[(a, b)]``: elpd of ``a`` minus ``b`` with its se.
    """

    dataset: Dataset
    entries: dict
    groups: list[str]
    differences: dict
    best: str
    verdict: str
    warnings: tuple[str, ...]


def compare_models(
    dataset: Dataset,
    error_models=None,
    *,
    seed: int = 0,
    num_chains: int = 4,
    num_warmup: int = 1000,
    num_samples: int = 1000,
    **prior_overrides,
) -> ModelComparison:
    """Fit ``dataset`` under every model in ``error_models`` (names of noise models, each with
    ``+`` and the joint models it switches on, :func:`~bayesarm.model.registry.model_variant`;
    default: :func:`~bayesarm.model.registry.model_variants_for`) and compare them (see the
    module's description). Raises DataError, before any fit, for an unknown or inapplicable
    model name, or fewer than two models."""
    expect(dataset, Dataset, "compare_models: dataset", "bayesarm.load_dataset(path)")
    from bayesarm.inference.nuts import check_nuts_options

    check_nuts_options(num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples)
    if isinstance(error_models, str):
        raise DataError(
            f"compare_models: error_models must be a list of names, got {error_models!r}"
        )
    names = list(model_variants_for(dataset) if error_models is None else error_models)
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
        nuts, diagnostics = cal.exact_posterior(
            key, num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples
        )
        if not diagnostics["trustworthy"]:
            notes.append(f"{name}: NUTS is not trustworthy: {'; '.join(diagnostics['problems'])}")
        ll, labels = group_log_likelihood(cal.model, nuts.draws, cal.data)
        if groups is not None and labels != groups:
            raise DataError("the error models' LOO groups differ: they cannot be compared")
        groups = labels
        loo = _arviz.loo(ll, labels)
        bad = [g for g, k in zip(labels, loo["pareto_k"], strict=True) if k > loo["good_k"]]
        if bad:
            notes.append(
                f"{name}: PSIS-LOO is unreliable for {len(bad)} of {len(labels)} groups "
                f"(Pareto k > {loo['good_k']:.2f}: {', '.join(bad[:5])}"
                f"{', ...' if len(bad) > 5 else ''}); their elpd is optimistic"
            )
        entries[name] = {
            "calibration": cal,
            "laplace": laplace,
            "nuts": nuts,
            "diagnostics": diagnostics,
            "loo": loo,
            "log_evidence": laplace_evidence(cal.model, cal.data, cal.prior, laplace),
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
            f", log evidence {d['log_evidence_diff']:+.1f}"
        )
    return f"{best} predicts left-out groups best; " + "; ".join(parts)
