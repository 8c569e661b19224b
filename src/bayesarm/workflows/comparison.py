"""The approximations against the exact posterior on the same likelihood: NUTS twice (two seeds,
for the Monte Carlo noise floor of every metric), and FSBM's Gaussian (with, as asked, Laplace's
at the posterior mode, SVI's, :mod:`bayesarm.inference.svi`, Pathfinder's,
:mod:`bayesarm.inference.pathfinder`, and a normalising flow's, :mod:`bayesarm.inference.flow`)
beside it: moments, PSIS k-hat, coverage and cost side by side. What ``bayesarm compare`` runs;
the metrics are :mod:`bayesarm.analysis.agreement`'s.
"""

from __future__ import annotations

import dataclasses
import functools
import time

from bayesarm.analysis.prediction import Prediction
from bayesarm.errors import DataError, NumericalError, check_seed, count, label_list, typed_fields
from bayesarm.measurements.dataset import Dataset
from bayesarm.model.posterior import Posterior
from bayesarm.workflows.calibration import Calibration, calibrate

__all__ = ["APPROXIMATIONS", "Comparison", "compare"]

#: The approximations ``compare`` sets beside NUTS (FSBM's always): FSBM's expansion, Laplace's
#: at the posterior mode, SVI's full-rank Gaussian, Pathfinder's, and SVI's normalising flow
#: (draws, not a Gaussian).
APPROXIMATIONS = ("fsbm", "laplace", "svi", "pathfinder", "flow")


@dataclasses.dataclass(frozen=True, eq=False)
class Comparison:
    """FSBM (and the prior) against NUTS on the same likelihood, with a NUTS-vs-NUTS noise floor.

    ``metrics`` compares FSBM with ``nuts``; ``floor`` compares ``nuts_repeat`` (another seed)
    with ``nuts`` in the same way, so every metric has its Monte Carlo noise level beside it;
    ``prior_metrics`` compares the prior with ``nuts`` (how far the data moved the belief).
    ``engines[name]`` for every approximation compared (FSBM's first): ``posterior``,
    ``metrics`` against ``nuts`` (with ``psis_khat``), ``agreement`` and ``seconds`` (its wall
    time, compilation included; FSBM's is the calibration's whole); one that failed
    numerically (SVI not converged) has ``error`` (the message) and ``seconds`` only.
    """

    calibration: Calibration
    nuts: Posterior
    nuts_repeat: Posterior
    diagnostics: dict
    metrics: dict
    floor: dict
    prior_metrics: dict
    agreement: dict
    engines: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        typed_fields(self)

    def _others(self):
        """The approximations other than FSBM that gave a belief."""
        return [(e, v) for e, v in self.engines.items() if e != "fsbm" and "posterior" in v]

    @functools.cached_property
    def predictions(self) -> dict[str, dict[str, dict[str, Prediction]]]:
        """``{engine: {kind: {split: Prediction}}}`` for every approximation and ``"nuts"``
        (from its posterior predictive)."""
        cal = self.calibration
        out = {"fsbm": cal.predictions["fsbm"]}
        out |= {e: cal.predict(v["posterior"]) for e, v in self._others()}
        return out | {"nuts": cal.predict(self.nuts)}

    @functools.cached_property
    def conditional_predictions(self) -> dict[str, dict[str, Prediction]]:
        """``{engine: {kind: Prediction}}`` of the verification values given the calibration
        ones (:meth:`Calibration.predict_given`)."""
        cal = self.calibration
        out = {"fsbm": cal.conditional_predictions["fsbm"]}
        out |= {e: cal.predict_given(v["posterior"]) for e, v in self._others()}
        return out | {"nuts": cal.predict_given(self.nuts)}


def compare(
    dataset: Dataset | None = None,
    *,
    normalisation: str = "gaussian",
    k: float = 2.0,
    seed: int = 0,
    num_chains: int = 4,
    num_warmup: int = 1000,
    num_samples: int = 1000,
    dense_mass: bool | str = "auto",
    num_khat_draws: int = 4000,
    expansion: str = "auto",
    engines=("fsbm",),
    **prior_overrides,
) -> Comparison:
    """Calibrate (FSBM), then sample the exact posterior twice with NUTS (seeds ``seed`` and
    ``seed + 1``) and compare it with every approximation of ``engines`` (of
    :data:`APPROXIMATIONS`; FSBM's always). See :mod:`bayesarm.analysis.agreement` for the
    metrics."""
    import jax

    from bayesarm.analysis.agreement import agreement, gaussian_metrics, psis_khat
    from bayesarm.inference.diagnostics import mcmc_diagnostics
    from bayesarm.inference.nuts import check_nuts_options, fit_nuts
    from bayesarm.inference.posterior_density import posterior_log_densities_fn

    engines = _check_engines(engines)
    seed = check_seed(seed)
    check_nuts_options(
        num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples, dense_mass=dense_mass
    )
    count(num_khat_draws, "num_khat_draws", 100)
    start = time.perf_counter()
    cal = calibrate(
        dataset, normalisation=normalisation, k=k, expansion=expansion, **prior_overrides
    )
    seconds = {"fsbm": time.perf_counter() - start}
    keys = jax.random.split(jax.random.PRNGKey(int(seed)), 4)
    beliefs, failed = {"fsbm": cal.fsbm}, {}
    for name in engines[1:]:
        start = time.perf_counter()
        try:
            beliefs[name] = _approximation(name, cal, jax.random.fold_in(keys[0], 7))
        except NumericalError as err:  # reported beside the others, never passed off
            failed[name] = {"error": str(err)}
        seconds[name] = time.perf_counter() - start
    options = dict(
        num_chains=num_chains,
        num_warmup=num_warmup,
        num_samples=num_samples,
        dense_mass=dense_mass,
    )
    runs = [
        fit_nuts(key, cal.model, cal.data, cal.prior, fsbm=cal.fsbm, **options) for key in keys[:2]
    ]
    log_densities = posterior_log_densities_fn(cal.model, cal.prior)

    def densities(xs):
        return log_densities(xs, cal.data)

    metrics = gaussian_metrics(cal.fsbm, runs[0])
    floor = gaussian_metrics(runs[1], runs[0])
    for out, key in ((metrics, keys[2]), (floor, keys[3])):
        out["psis_khat"] = psis_khat(
            key, densities, cal.fsbm, num_draws=num_khat_draws, over_draws=True
        )
    prior_metrics = gaussian_metrics(cal.prior.to_posterior(), runs[0])
    compared = {"fsbm": {"posterior": cal.fsbm, "metrics": metrics}}
    for name in (e for e in engines[1:] if e in beliefs):
        m = gaussian_metrics(beliefs[name], runs[0])
        m["psis_khat"] = (
            beliefs[name].diagnostics["psis_khat"]  # over its own draws and density (a flow)
            if beliefs[name].draws is not None
            else psis_khat(
                keys[2], densities, beliefs[name], num_draws=num_khat_draws, over_draws=True
            )
        )
        compared[name] = {"posterior": beliefs[name], "metrics": m}
    for entry in compared.values():
        entry["agreement"] = agreement(entry["metrics"], floor)
    compared = {e: compared.get(e, failed.get(e)) | {"seconds": seconds[e]} for e in engines}
    return Comparison(
        calibration=cal,
        nuts=runs[0],
        nuts_repeat=runs[1],
        diagnostics=mcmc_diagnostics(runs[0]),
        metrics=metrics,
        floor=floor,
        prior_metrics=prior_metrics,
        agreement=compared["fsbm"]["agreement"],
        engines=compared,
    )


def _check_engines(engines) -> tuple[str, ...]:
    """``engines`` as names of :data:`APPROXIMATIONS`, FSBM's first, each once."""
    engines = label_list(engines, "compare: engines")
    unknown = [e for e in engines if e not in APPROXIMATIONS]
    if unknown:
        raise DataError(
            f"compare: unknown engine {unknown[0]!r}: expected some of {', '.join(APPROXIMATIONS)}"
            " (NUTS is the reference every one is compared with)"
        )
    return tuple(dict.fromkeys(["fsbm", *engines]))


def _approximation(name: str, cal: Calibration, key) -> Posterior:
    """The approximation ``name`` of ``cal``'s posterior (FSBM's is ``cal.fsbm``)."""
    if name == "laplace":
        from bayesarm.inference.laplace import fit_laplace_map

        return fit_laplace_map(cal.model, cal.data, cal.prior, init=cal.fsbm)
    if name == "pathfinder":
        from bayesarm.inference.pathfinder import fit_pathfinder

        return fit_pathfinder(key, cal.model, cal.data, cal.prior, init=cal.fsbm)
    if name == "flow":
        from bayesarm.inference.flow import fit_flow

        return fit_flow(key, cal.model, cal.data, cal.prior, init=cal.fsbm)
    from bayesarm.inference.svi import fit_svi

    return fit_svi(key, cal.model, cal.data, cal.prior, init=cal.fsbm)
