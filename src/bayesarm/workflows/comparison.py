"""FSBM against the exact posterior on the same likelihood: NUTS twice (two seeds, for the Monte
Carlo noise floor of every metric), moments, PSIS k-hat and coverage side by side. What
``bayesarm compare`` runs; the metrics are :mod:`bayesarm.analysis.agreement`'s.
"""

from __future__ import annotations

import dataclasses
import functools

from bayesarm.analysis.prediction import Prediction
from bayesarm.errors import check_seed, count
from bayesarm.measurements.dataset import Dataset
from bayesarm.model.posterior import Posterior
from bayesarm.workflows.calibration import Calibration, calibrate

__all__ = ["Comparison", "compare"]


@dataclasses.dataclass(frozen=True, eq=False)
class Comparison:
    """FSBM (and the prior) against NUTS on the same likelihood, with a NUTS-vs-NUTS noise floor.

    ``metrics`` compares FSBM with ``nuts``; ``floor`` compares ``nuts_repeat`` (another seed)
    with ``nuts`` in the same way, so every metric has its Monte Carlo noise level beside it;
    ``prior_metrics`` compares the prior with ``nuts`` (how far the data moved the belief).
    """

    calibration: Calibration
    nuts: Posterior
    nuts_repeat: Posterior
    diagnostics: dict
    metrics: dict
    floor: dict
    prior_metrics: dict
    agreement: dict

    @functools.cached_property
    def predictions(self) -> dict[str, dict[str, dict[str, Prediction]]]:
        """``{"fsbm"|"nuts": {kind: {split: Prediction}}}``; NUTS's from its posterior
        predictive."""
        cal = self.calibration
        return {"fsbm": cal.predictions["fsbm"], "nuts": cal.predict(self.nuts)}

    @functools.cached_property
    def conditional_predictions(self) -> dict[str, dict[str, Prediction]]:
        """``{"fsbm"|"nuts": {kind: Prediction}}`` of the verification values given the
        calibration ones (:meth:`Calibration.predict_given`)."""
        cal = self.calibration
        return {
            "fsbm": cal.conditional_predictions["fsbm"],
            "nuts": cal.predict_given(self.nuts),
        }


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
    expansion: str = "mle",
    **prior_overrides,
) -> Comparison:
    """Calibrate (FSBM), then sample the exact posterior twice with NUTS (seeds ``seed`` and
    ``seed + 1``) and compare. See :mod:`bayesarm.analysis.agreement` for the metrics."""
    import jax

    from bayesarm.analysis.agreement import agreement, gaussian_metrics, psis_khat
    from bayesarm.inference.diagnostics import mcmc_diagnostics
    from bayesarm.inference.nuts import check_nuts_options, fit_nuts
    from bayesarm.inference.posterior_density import posterior_log_densities_fn

    seed = check_seed(seed)
    check_nuts_options(
        num_chains=num_chains, num_warmup=num_warmup, num_samples=num_samples, dense_mass=dense_mass
    )
    count(num_khat_draws, "num_khat_draws", 100)
    cal = calibrate(
        dataset, normalisation=normalisation, k=k, expansion=expansion, **prior_overrides
    )
    keys = jax.random.split(jax.random.PRNGKey(int(seed)), 4)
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
    return Comparison(
        calibration=cal,
        nuts=runs[0],
        nuts_repeat=runs[1],
        diagnostics=mcmc_diagnostics(runs[0]),
        metrics=metrics,
        floor=floor,
        prior_metrics=prior_metrics,
        agreement=agreement(metrics, floor),
    )
