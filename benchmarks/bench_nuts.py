"""The reference posterior's cost: plain NumPyro NUTS vs bayesarm's NUTS vs FSBM, one run.

On the paper data (gaussian likelihood, 440 calibration lengths), same posterior, 4 chains x
(1000 warmup + 1000 draws), dense mass matrix:

(a) NUTS as a newcomer writes it: a NumPyro model with ``theta ~ MultivariateNormal(prior)`` and
    ``numpyro.factor`` of bayesarm's log-likelihood (the model's, with its joint loop rolled as
    the other engines compile it); default initialisation (uniform in (-2, 2) in unconstrained
    space) and adaptation. The FK lever is measured by bench_core.py (gradient of the lean
    likelihood vs 4x4 link transforms with plain autodiff).
(b) :func:`bayesarm.inference.nuts.fit_nuts` as shipped: whitened by the FSBM Gaussian, started at
its
    mode, the lean likelihood with the joint loop unrolled.
(c) FSBM (regression + MLE + update), for scale.

Each NUTS configuration runs twice (seeds 0 and 1): the first run includes compilation, the
second does not (the compiled sampler is reused), so compile = first - second. Printed, and
written to benchmarks/results/bench_nuts.json with the date and machine.

Run: python benchmarks/bench_nuts.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.infer import MCMC, NUTS

import bayesarm
from bayesarm import Posterior
from bayesarm.inference.diagnostics import mcmc_diagnostics
from bayesarm.inference.nuts import fit_nuts
from common import write_result


def newcomer_nuts(cal, seed, num_chains, num_warmup, num_samples):
    """(a): the model a newcomer would write, with bayesarm's model, data and prior."""
    log_likelihood, data, prior = cal.model.log_likelihood, cal.data, cal.prior

    def model():
        theta = numpyro.sample("theta", dist.MultivariateNormal(prior.mean, prior.cov))
        numpyro.factor("log_likelihood", log_likelihood(theta, data))

    mcmc = MCMC(
        NUTS(model, dense_mass=True),
        num_warmup=num_warmup,
        num_samples=num_samples,
        num_chains=num_chains,
        chain_method="vectorized",
        progress_bar=False,
    )
    start = time.perf_counter()
    mcmc.run(jax.random.PRNGKey(seed), extra_fields=("diverging", "num_steps", "energy"))
    draws = np.asarray(mcmc.get_samples(group_by_chain=True)["theta"])
    seconds = time.perf_counter() - start
    extra = mcmc.get_extra_fields(group_by_chain=True)
    num_steps = np.asarray(extra["num_steps"]).astype(int)
    stats = {
        "diverging": np.asarray(extra["diverging"]),
        "num_steps": num_steps,
        "tree_depth": np.ceil(np.log2(num_steps + 1)).astype(int),
        "energy": np.asarray(extra["energy"]),
    }
    return Posterior(
        names=cal.model.names,
        mean=draws.reshape(-1, 9).mean(0),
        draws=draws,
        engine="newcomer",
        diagnostics={"sample_stats": stats, "seconds": seconds},
    )


def summarise(runs):
    cold, warm = runs
    diag = mcmc_diagnostics(warm)
    sampling = warm.diagnostics["seconds"]
    return {
        "first_run_seconds": cold.diagnostics["seconds"],
        "sampling_seconds": sampling,
        "compile_seconds": cold.diagnostics["seconds"] - sampling,
        "ess_bulk_min": diag["ess_bulk_min"],
        "ess_tail_min": diag["ess_tail_min"],
        "ess_bulk_min_per_second": diag["ess_bulk_min"] / sampling,
        "ess_bulk_min_per_second_with_compile": diag["ess_bulk_min"] / cold.diagnostics["seconds"],
        "leapfrog_steps_per_iteration": diag["mean_steps"],
        "divergences": diag["divergences"],
        "rhat_max": diag["rhat_max"],
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "--quick", action="store_true", help="2 chains x (300 + 300), for a smoke run"
    )
    args = parser.parse_args()
    shape = (2, 300, 300) if args.quick else (4, 1000, 1000)

    ds = bayesarm.paper_dataset()
    start = time.perf_counter()
    cal = bayesarm.calibrate(ds)
    fsbm_seconds = time.perf_counter() - start  # includes JAX compilation of the fits
    start = time.perf_counter()
    bayesarm.calibrate(ds)
    fsbm_warm = time.perf_counter() - start

    chains, warmup, samples = shape
    options = dict(num_chains=chains, num_warmup=warmup, num_samples=samples)
    shipped = [
        fit_nuts(jax.random.PRNGKey(s), cal.model, cal.data, cal.prior, fsbm=cal.fsbm, **options)
        for s in (0, 1)
    ]
    plain = [newcomer_nuts(cal, s, chains, warmup, samples) for s in (0, 1)]
    a, b = summarise(plain), summarise(shipped)
    result = {
        "chains_warmup_draws": shape,
        "a_newcomer_numpyro": a,
        "b_bayesarm_nuts": b,
        "c_fsbm": {"calibrate_seconds_first": fsbm_seconds, "calibrate_seconds_warm": fsbm_warm},
        "ratio_b_over_a": {
            "ess_bulk_min_per_second": b["ess_bulk_min_per_second"] / a["ess_bulk_min_per_second"],
            "ess_bulk_min_per_second_with_compile": b["ess_bulk_min_per_second_with_compile"]
            / a["ess_bulk_min_per_second_with_compile"],
            "sampling_seconds": b["sampling_seconds"] / a["sampling_seconds"],
        },
    }
    print(f"paper data, {chains} chains x ({warmup} + {samples}), {os.cpu_count()} cores")
    fmt = (
        "  {:28s} first {first_run_seconds:6.1f} s  sampling {sampling_seconds:6.1f} s  "
        "compile {compile_seconds:5.1f} s  ESS_bulk min {ess_bulk_min:6.0f}  "
        "{ess_bulk_min_per_second:7.1f} ESS/s  {leapfrog_steps_per_iteration:5.1f} steps/iter  "
        "div {divergences}  R-hat {rhat_max:.3f}"
    )
    print(fmt.format("(a) newcomer NumPyro NUTS", **a))
    print(fmt.format("(b) bayesarm NUTS", **b))
    print(f"  (c) FSBM calibrate           first {fsbm_seconds:6.2f} s  warm {fsbm_warm:6.3f} s")
    r = result["ratio_b_over_a"]
    print(
        f"  (b)/(a): ESS/s x{r['ess_bulk_min_per_second']:.1f} (sampling only), "
        f"x{r['ess_bulk_min_per_second_with_compile']:.1f} (with compilation)"
    )
    out = write_result("bench_nuts_quick" if args.quick else "bench_nuts", result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
