"""The validation suite at benchmark scale: SBC and coverage of every engine, paper and six-dof.

    python benchmarks/bench_validation.py [--quick]

Runs (each a :func:`bayesarm.validation.validate` call, timed in this process):

1. paper arm, correct likelihood: fsbm + laplace-map over 1000 simulations, then NUTS (Dask
   LocalCluster, 2 workers, 2 chains x (500 + 500)) over the first 200 with fsbm/laplace
   compared against it;
2. paper arm, misspecified ("paper" normalisation): fsbm + laplace-map, 1000 simulations;
3. six-dof design: fsbm + laplace-map, 1000 simulations, and NUTS over 50.

Writes benchmarks/results/bench_validation.json (the validation summaries, seconds, date and
machine) and the figures of run 1 into benchmarks/results/validation_paper/.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from bayesarm.report import format_validation, render_validation, write_outputs
from bayesarm.validation import load_problem, validate
from common import RESULTS, write_result


def timed(label, **kwargs):
    start = time.perf_counter()
    result = validate(**kwargs)
    seconds = time.perf_counter() - start
    print(f"--- {label}: {seconds:.1f} s")
    print(format_validation(result))
    return result, seconds


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="100 / 20 simulations (smoke run)")
    args = parser.parse_args()
    n_gauss, n_nuts, n_six_nuts = (100, 20, 10) if args.quick else (1000, 200, 50)
    nuts = dict(num_chains=2, num_warmup=500, num_samples=500, num_workers=2)
    paper, six = load_problem("paper"), load_problem("six-dof")
    work = Path(tempfile.mkdtemp(prefix="bayesarm-bench-"))
    runs = {}
    try:
        gaussian = ("fsbm", "laplace-map")
        with_nuts = (*gaussian, "nuts")
        plan = [  # label, problem, engines, simulations, likelihood
            ("paper_gaussian_fsbm_laplace", paper, gaussian, n_gauss, "gaussian"),
            ("paper_gaussian_with_nuts", paper, with_nuts, n_nuts, "gaussian"),
            ("paper_misspecified", paper, gaussian, n_gauss, "paper"),
            ("six_dof_fsbm_laplace", six, gaussian, n_gauss, "gaussian"),
            ("six_dof_with_nuts", six, with_nuts, n_six_nuts, "gaussian"),
        ]
        for label, problem, engines, n, likelihood in plan:
            kwargs = dict(
                problem=problem, engines=engines, num_simulations=n, normalisation=likelihood
            )
            if "nuts" in engines:
                kwargs.update(out=work / label, **nuts)
            result, seconds = timed(label, **kwargs)
            files = render_validation(result)
            runs[label] = {"wall_seconds": seconds, "summary": json.loads(files["validation.json"])}
            if label == "paper_gaussian_with_nuts":
                figures = RESULTS / ("validation_paper_quick" if args.quick else "validation_paper")
                write_outputs(figures, files)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    out = write_result("bench_validation_quick" if args.quick else "bench_validation", runs)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
