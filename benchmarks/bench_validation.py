"""The validation suite at benchmark scale: SBC and coverage of every engine on every model.

    python benchmarks/bench_validation.py [--quick] [--only LABEL,...]

Runs (each a :func:`bayesarm.validation.validate` call, timed in this process):

1. paper arm, correct likelihood: fsbm + laplace-map over 1000 simulations, then NUTS (Dask
   LocalCluster, 2 workers, 2 chains x (500 + 500)) over the first 200 with fsbm/laplace
   compared against it;
2. paper arm, misspecified ("paper" normalisation): fsbm + laplace-map, 1000 simulations;
3. six-dof design (lengths): fsbm + laplace-map, 1000 simulations, and NUTS over 50;
4. six-dof-tracker (40 tracker points, base estimated): fsbm + laplace-map, 1000 simulations,
   and NUTS over 50;
5. the same arm with 120 tracker points (readings drawn as the tracker dataset's, 20 held out):
   fsbm + laplace-map, 1000 simulations (how the noise level's bias shrinks with more points);
6. six-dof-mixed (120 lengths and 20 tracker points, two noise levels): fsbm + laplace-map,
   1000 simulations, and NUTS over 50.
7. paper arm under the seating error model (data simulated from the EXACT seating model, fitted
   with its second-order moments): fsbm + fsbm-marginal, 1000 simulations, and NUTS over 50;
8. the noise levels' expansion (fsbm against fsbm-marginal) where it matters most: six-dof-
   tracker over 1000 simulations and with NUTS over 50; six-dof-mixed over 1000.

Writes benchmarks/results/bench_validation.json (the validation summaries, seconds, date and
machine) and the figures of runs 1, 4, 6 and 7 into benchmarks/results/validation_<design>/.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from bayesarm import PointData
from bayesarm.datasets.recipes import TRACKER_BASE, TRACKER_TRUE_DEVIATION
from bayesarm.datasets.simulate import simulate_points
from bayesarm.files import write_results
from bayesarm.report import format_validation, render_validation
from bayesarm.validation import Problem, load_problem, validate
from common import RESULTS, write_result

FIGURES = {
    "paper_gaussian_with_nuts": "validation_paper",
    "tracker_with_nuts": "validation_tracker",
    "mixed_with_nuts": "validation_mixed",
    "paper_seating_with_nuts": "validation_paper_seating",
    "tracker_marginal_with_nuts": "validation_tracker_marginal",
}


def tracker_design(num_points: int) -> Problem:
    """The tracker dataset's problem with ``num_points`` calibration points (readings simulated
    as the dataset's, its 20 held-out points kept), the same prior."""
    base = load_problem("six-dof-tracker")
    q, xyz = simulate_points(
        base.model.arm, TRACKER_TRUE_DEVIATION, TRACKER_BASE, num_points, 20e-6, seed=7
    )
    design = {"points": PointData.from_arrays(q, xyz)}
    return Problem(f"tracker-{num_points}", base.model, design, base.held_out, base.prior)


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
    parser.add_argument("--only", default="", help="comma-separated labels of runs to do")
    args = parser.parse_args()
    n_gauss, n_nuts, n_six_nuts = (100, 20, 10) if args.quick else (1000, 200, 50)
    nuts = dict(num_chains=2, num_warmup=500, num_samples=500, num_workers=2)
    paper, six = load_problem("paper"), load_problem("six-dof")
    tracker, mixed = load_problem("six-dof-tracker"), load_problem("six-dof-mixed")
    seating = load_problem("paper", error_model="seating")
    work = Path(tempfile.mkdtemp(prefix="bayesarm-bench-"))
    name = "bench_validation_quick" if args.quick else "bench_validation"
    runs = {}
    try:
        gaussian = ("fsbm", "laplace-map")
        with_nuts = (*gaussian, "nuts")
        marginal = "fsbm-marginal"
        plan = [  # label, problem, engines, simulations, likelihood
            ("paper_gaussian_fsbm_laplace", paper, gaussian, n_gauss, "gaussian"),
            ("paper_gaussian_with_nuts", paper, with_nuts, n_nuts, "gaussian"),
            ("paper_misspecified", paper, gaussian, n_gauss, "paper"),
            ("six_dof_fsbm_laplace", six, gaussian, n_gauss, "gaussian"),
            ("six_dof_with_nuts", six, with_nuts, n_six_nuts, "gaussian"),
            ("tracker_fsbm_laplace", tracker, gaussian, n_gauss, "gaussian"),
            ("tracker_with_nuts", tracker, with_nuts, n_six_nuts, "gaussian"),
            ("tracker_120_fsbm_laplace", tracker_design(120), gaussian, n_gauss, "gaussian"),
            ("mixed_fsbm_laplace", mixed, gaussian, n_gauss, "gaussian"),
            ("mixed_with_nuts", mixed, with_nuts, n_six_nuts, "gaussian"),
            ("paper_seating_fsbm", seating, ("fsbm", marginal), n_gauss, "gaussian"),
            ("paper_seating_with_nuts", seating, ("fsbm", "nuts"), n_six_nuts, "gaussian"),
            ("tracker_marginal", tracker, ("fsbm", marginal), n_gauss, "gaussian"),
            (
                "tracker_marginal_with_nuts",
                tracker,
                ("fsbm", marginal, "nuts"),
                n_six_nuts,
                "gaussian",
            ),
            ("mixed_marginal", mixed, ("fsbm", marginal), n_gauss, "gaussian"),
        ]
        only = [o for o in args.only.split(",") if o]
        for label, problem, engines, n, likelihood in plan:
            if only and label not in only:
                continue
            kwargs = dict(
                problem=problem, engines=engines, num_simulations=n, normalisation=likelihood
            )
            if "nuts" in engines:
                kwargs.update(out=work / label, **nuts)
            result, seconds = timed(label, **kwargs)
            files = render_validation(result)
            runs[label] = {"wall_seconds": seconds, "summary": json.loads(files["validation.json"])}
            if label in FIGURES:
                folder = FIGURES[label] + ("_quick" if args.quick else "")
                write_results(RESULTS / folder, files)
            save(name, runs, merge=bool(only))  # after every run: a cut-off run keeps the rest
    finally:
        shutil.rmtree(work, ignore_errors=True)


def save(name: str, runs: dict, merge: bool) -> None:
    """Write the runs so far; a partial rerun (``--only``) updates those runs of the last result."""
    if merge:
        previous = RESULTS / f"{name}.json"
        if previous.exists():
            old = json.loads(previous.read_text())
            runs = {
                **{k: v for k, v in old.items() if isinstance(v, dict) and "summary" in v},
                **runs,
            }
    print(f"wrote {write_result(name, runs)}")


if __name__ == "__main__":
    main()
