"""The seating error model against iid length errors: honesty under each truth, and cost.

    python benchmarks/bench_seating.py [--quick]

1. **Coverage under each truth** (the paper's design: 44 configurations, 440 calibration and 220
   held-out lengths). For every simulation a truth is drawn from a prior, the calibration and
   held-out lengths are simulated from the truth's error model (the seating model simulates
   EXACTLY: 3-D seating errors moved through the length, not linearised), and both error
   models are fitted (MLE + FSBM, each with its own prior). Recorded per fitted model: the
   coverage of the kinematic parameters' 95 % intervals (pooled over the 8 deviations), the RMS
   of their z-scores ``(FSBM mean - truth) / sd`` (1 if honest), and the coverage of the held-out
   lengths' 95 % bounds.
   - truth "seating": deviations from the paper's prior, seating sd and per-length noise from
     the seating model's default prior (1 +- 0.9 mm per coordinate; 0.1 +- 0.09 mm);
   - truth "iid": deviations from the paper's prior, the length sd from 1.5 +- 0.5 mm (about the
     paper data's).
2. **Cost**: the log-likelihood, its gradient and its Hessian on the paper's calibration data,
   seating against iid, timed in the same run (ratios: the machine is shared).

Writes benchmarks/results/bench_seating.json.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats

from bayesarm import fit_fsbm, fit_mle, predict
from bayesarm.datasets import paper_dataset
from bayesarm.errors import NumericalError
from bayesarm.model.model import compiled
from bayesarm.model.priors import prior_for
from bayesarm.model.registry import model_for
from bayesarm.validation.summary import clopper_pearson
from common import write_result

Z95 = scipy.stats.norm.ppf(0.975)


def setups():
    paper = paper_dataset()
    iid = paper.with_error_model("iid")
    seating = paper.with_error_model("seating")
    models = {"iid": model_for(iid), "seating": model_for(seating)}
    priors = {
        "iid": prior_for(iid, models["iid"]),
        "seating": prior_for(seating, models["seating"]),
    }
    truth_priors = {
        "seating": priors["seating"],
        "iid": prior_for(iid, models["iid"], sigma_mm=1.5, sigma_halfrange_mm=0.5),
    }
    data = {name: m.check_data(paper.measurements("calibration")) for name, m in models.items()}
    held = {name: m.check_data(paper.measurements("verification")) for name, m in models.items()}
    return paper, models, priors, truth_priors, data, held


def coverage_run(num: int, seed: int) -> dict:
    _, models, priors, truth_priors, data, held = setups()
    rng = np.random.default_rng(seed)
    out = {}
    for truth_name in ("seating", "iid"):
        tm, tp = models[truth_name], truth_priors[truth_name]
        stats = {name: {"z": [], "held": [], "failed": 0} for name in models}
        start = time.perf_counter()
        for i in range(num):
            theta = rng.multivariate_normal(tp.mean, tp.cov)
            key = jax.random.PRNGKey(seed * 100003 + i)
            k1, k2 = jax.random.split(key)
            sim = tm.simulate(k1, jnp.asarray(theta), data[truth_name])["lengths"]
            sim_held = tm.simulate(k2, jnp.asarray(theta), held[truth_name])["lengths"]
            dev_true = theta[tm.layout.slice("deviation")]
            for name, model in models.items():
                try:
                    obs = model.check_data({"lengths": sim._replace(seatings=None)})
                    mle = fit_mle(model, obs)
                    post = fit_fsbm(model, obs, priors[name], mle=mle)
                except NumericalError:
                    stats[name]["failed"] += 1
                    continue
                dev = post.block("deviation")
                stats[name]["z"].append((dev.mean - dev_true) / dev.sd)
                new = {"lengths": sim_held._replace(seatings=None)}
                pred = predict(model, post, new, k=Z95)["lengths"]
                stats[name]["held"].append(pred.coverage())
        seconds = time.perf_counter() - start
        entry = {"num_simulations": num, "seconds": seconds}
        for name, s in stats.items():
            z = np.asarray(s["z"])
            inside = int(np.sum(np.abs(z) < Z95))
            entry[f"fit_{name}"] = {
                "failed": s["failed"],
                "parameter_coverage_95": inside / z.size,
                "parameter_coverage_band": list(clopper_pearson(inside, z.size)),
                "parameter_z_rms": float(np.sqrt(np.mean(z**2))),
                "parameter_z_rms_each": dict(
                    zip(
                        models[name].arm.free,
                        np.sqrt(np.mean(z**2, axis=0)).round(3).tolist(),
                        strict=True,
                    )
                ),
                "held_out_coverage_95": float(np.mean(s["held"])),
            }
        out[f"truth_{truth_name}"] = entry
        print(truth_name, {k: v for k, v in entry.items() if k.startswith("fit_")})
    return out


def _time(fn, *args, repeat: int = 50) -> float:
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeat):
            jax.block_until_ready(fn(*args))
        best = min(best, (time.perf_counter() - start) / repeat)
    return best


def cost_run() -> dict:
    _, models, priors, _, data, _ = setups()
    out = {}
    for name, model in models.items():
        x = jnp.asarray(priors[name].mean)
        f = jax.jit(model.log_likelihood)
        g = jax.jit(jax.grad(model.log_likelihood))
        gh = compiled(model).grad_hessian
        out[name] = {
            "log_likelihood_s": _time(f, x, data[name]),
            "gradient_s": _time(g, x, data[name]),
            "grad_hessian_rolled_s": _time(gh, x, data[name], repeat=10),
        }
    out["ratio_seating_over_iid"] = {k: out["seating"][k] / out["iid"][k] for k in out["iid"]}
    print(out)
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="20 simulations per truth")
    args = parser.parse_args()
    num = 20 if args.quick else 200
    result = {"cost": cost_run(), "coverage": coverage_run(num, seed=1)}
    name = "bench_seating_quick" if args.quick else "bench_seating"
    print(f"wrote {write_result(name, result)}")


if __name__ == "__main__":
    main()
