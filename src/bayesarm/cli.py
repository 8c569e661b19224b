"""Command line: ``bayesarm calibrate|compare|identify|validate|init``.

Exit status: 0 success, 2 bad input or usage, 3 numerical failure, 1 internal error, 130
interrupted (Ctrl-C). Errors are one line on stderr (``--debug`` shows the traceback); nothing is
written on error (``validate`` keeps its finished NUTS simulations, to resume).
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback

__all__ = ["main"]

EXIT_DATA, EXIT_NUMERICAL, EXIT_INTERNAL, EXIT_INTERRUPTED = 2, 3, 1, 130


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return value


def _add_common(cmd: argparse.ArgumentParser) -> None:
    cmd.add_argument(
        "dataset",
        nargs="?",
        default=None,
        help="dataset folder (dataset.toml + CSVs) or a bundled name (paper, six-dof, "
        "six-dof-tracker); default: the bundled paper data",
    )
    cmd.add_argument(
        "--likelihood",
        choices=("gaussian", "paper"),
        default="gaussian",
        help="likelihood normalisation (default gaussian; 'paper' reproduces eq. (34))",
    )
    width = cmd.add_mutually_exclusive_group()
    width.add_argument(
        "--k",
        type=_positive_float,
        default=None,
        help="half-width of the bounds in sds (default 2, as in the paper)",
    )
    width.add_argument(
        "--level",
        type=float,
        default=None,
        help="confidence level of the bounds instead of --k, e.g. 0.95",
    )
    cmd.add_argument(
        "--prior-rho",
        type=float,
        default=None,
        help="prior correlation within length and within angle parameters",
    )
    cmd.add_argument(
        "--prior-sigma-mm",
        type=_positive_float,
        default=None,
        help="prior central sd of a length, mm (default from the dataset: 4)",
    )
    cmd.add_argument("--out", required=True, help="output folder")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bayesarm", description="Bayesian kinematic calibration of serial arms."
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", required=True)
    cal = sub.add_parser(
        "calibrate",
        help="regression, MLE and FSBM update on a dataset; writes report.json and figures",
        description="Calibrate an arm from artifact lengths (paper: regression, MLE, FSBM).",
    )
    _add_common(cal)
    cal.add_argument(
        "--sensitivity",
        action="store_true",
        help="also rerun over rho 0/0.2/0.5 and sigma 2/4/6 mm (Tables V-VI)",
    )
    cmp = sub.add_parser(
        "compare",
        help="FSBM against NUTS on the same likelihood; writes compare.json and figures",
        description="Sample the exact posterior with NUTS (twice, for the Monte Carlo noise "
        "floor) and compare it with the FSBM Gaussian: moments, PSIS k-hat, coverage.",
    )
    _add_common(cmp)
    cmp.add_argument("--chains", type=_positive_int, default=4)
    cmp.add_argument("--warmup", type=_positive_int, default=1000)
    cmp.add_argument("--draws", type=_positive_int, default=1000)
    cmp.add_argument("--seed", type=int, default=0)
    cmp.add_argument(
        "--diagonal-mass",
        action="store_true",
        help="diagonal instead of dense mass matrix adaptation",
    )
    cmp.add_argument(
        "--strict",
        action="store_true",
        help="exit with status 3 when the NUTS run fails its diagnostics",
    )
    init = sub.add_parser(
        "init",
        help="write a dataset folder to edit: a bundled dataset, commented",
        description="Write DIR/dataset.toml and its CSV files: a bundled dataset (the paper's "
        "by default) as a working, commented example of the format. Refuses to overwrite.",
    )
    init.add_argument("dir", help="folder to create or fill")
    init.add_argument(
        "--example",
        default="paper",
        help="bundled dataset to start from: paper (artifact lengths, default), six-dof, or "
        "six-dof-tracker (laser tracker points)",
    )
    ident = sub.add_parser(
        "identify",
        help="which kinematic parameters the data can identify; writes identify.json",
        description="SVD of the prior-sd-scaled Jacobian of the calibration residuals at the "
        "nominal arm: rank, parameters without effect, collinear groups, and parameters that "
        "could be freed.",
    )
    ident.add_argument(
        "dataset",
        nargs="?",
        default=None,
        help="dataset folder or bundled name; default: the bundled paper data",
    )
    ident.add_argument(
        "--params",
        default="all",
        help="comma-separated parameters to examine (default: all 5 per joint)",
    )
    ident.add_argument("--out", required=True, help="output folder")
    val = sub.add_parser(
        "validate",
        help="simulation-based calibration of the engines; writes validation.json and figures",
        description="Draw parameters from the prior, simulate lengths for a fixed design, fit "
        "every engine and check its calibration: SBC rank ECDFs with simultaneous bands, "
        "coverage of parameter intervals and of held-out length bounds (Clopper-Pearson), "
        "PSIS k-hat, errors against NUTS. NUTS runs as Dask tasks, resumable from --out.",
    )
    val.add_argument(
        "--arm",
        default="paper",
        help="paper (Table VII's readings), six-dof (bundled UR5-like design) or a dataset folder",
    )
    val.add_argument(
        "--engines",
        default="fsbm,laplace-map",
        help="comma-separated: fsbm, laplace-map, nuts (default fsbm,laplace-map)",
    )
    val.add_argument("--num-simulations", type=_positive_int, default=200)
    val.add_argument(
        "--likelihood",
        choices=("gaussian", "paper"),
        default="gaussian",
        help="likelihood the engines fit with; data are always simulated from the gaussian one",
    )
    val.add_argument("--seed", type=int, default=0)
    val.add_argument(
        "--rank-draws",
        type=_positive_int,
        default=99,
        help="posterior draws per simulation for the SBC ranks (+1 a multiple of 20)",
    )
    val.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    val.add_argument(
        "--workers", type=_positive_int, default=2, help="LocalCluster worker processes"
    )
    val.add_argument("--chains", type=_positive_int, default=2, help="NUTS chains per simulation")
    val.add_argument("--warmup", type=_positive_int, default=500)
    val.add_argument("--draws", type=_positive_int, default=500)
    val.add_argument("--no-progress", action="store_true", help="no progress bar for NUTS tasks")
    val.add_argument(
        "--strict", action="store_true", help="exit with status 3 when an engine is miscalibrated"
    )
    val.add_argument("--out", required=True, help="output folder (NUTS task results in out/tasks)")
    return parser


def _validate(args) -> int:
    from bayesarm.report import format_validation, render_validation, write_outputs
    from bayesarm.validation import load_problem, validate

    start = time.perf_counter()
    problem = load_problem(args.arm)
    result = validate(
        problem,
        engines=[e.strip() for e in args.engines.split(",") if e.strip()],
        num_simulations=args.num_simulations,
        normalisation=args.likelihood,
        seed=args.seed,
        num_rank_draws=args.rank_draws,
        out=args.out,
        scheduler=args.scheduler,
        num_workers=args.workers,
        num_chains=args.chains,
        num_warmup=args.warmup,
        num_samples=args.draws,
        progress=not args.no_progress,
    )
    written = write_outputs(args.out, render_validation(result))
    print(format_validation(result))
    print(
        f"wrote {', '.join(p.name for p in written)} to {args.out} "
        f"({time.perf_counter() - start:.1f} s)"
    )
    if args.strict and not all(result.calibrated.values()):
        return EXIT_NUMERICAL
    return 0


def _identify(args) -> int:
    import json

    from bayesarm.datasets import load_dataset
    from bayesarm.identifiability import free_set_advice, identifiability
    from bayesarm.report import write_outputs

    dataset = load_dataset(args.dataset)
    names = None if args.params == "all" else [n.strip() for n in args.params.split(",")]
    ident = identifiability(dataset, names)
    advice = free_set_advice(dataset, ident)
    report = {**ident.to_dict(), "free_set": advice}
    write_outputs(args.out, {"identify.json": (json.dumps(report, indent=2) + "\n").encode()})
    s = ident.singular_values / ident.singular_values[0]
    print(
        f"{len(ident.names)} parameters, rank {ident.rank} (relative singular values "
        + " ".join(f"{v:.2g}" for v in s)
        + ")"
    )
    print(
        f"no effect on the data (to first order at the nominal arm): "
        f"{', '.join(ident.no_effect) or 'none'}"
    )
    for group in ident.collinear_groups:
        print(f"collinear, only their combination is identifiable: {', '.join(group)}")
    print(f"a maximal identifiable set: {', '.join(ident.identifiable_set)}")
    free = ", ".join(advice["free"])
    if advice["not_identifiable"]:
        print(
            f"the dataset's free set ({free}) has rank {advice['free_rank']}: "
            f"{', '.join(advice['not_identifiable'])} cannot be separated"
        )
    elif "rms_mm" in advice:
        rms = advice["rms_mm"]
        print(
            f"the dataset's free set ({free}) is identifiable; regression RMS "
            f"{rms['calibration']:.3f} / {rms['verification']:.3f} mm"
        )
    else:
        print(f"the dataset's free set ({free}) is identifiable")
    for name, c in advice["could_free"].items():
        if c:
            print(
                f"{name} is identifiable too but not free: freeing it gives regression RMS "
                f"{c['rms_mm']['calibration']:.3f} / {c['rms_mm']['verification']:.3f} mm, "
                f"{name} = {c['deviation']:+.6g}"
            )
        else:
            print(f"{name} is identifiable too but not free")
    print(f"wrote identify.json to {args.out}")
    return 0


def _init(args) -> int:
    from bayesarm.datasets import write_template

    written = write_template(args.dir, args.example)
    print(
        f"wrote a dataset template ({args.example} data) to {args.dir}: "
        f"{', '.join(p.name for p in written)}"
    )
    return 0


def _k(args) -> float:
    from bayesarm.bounds import k_for_level

    return k_for_level(args.level) if args.level is not None else (args.k or 2.0)


def _calibrate(args) -> int:
    from bayesarm.datasets import load_dataset
    from bayesarm.pipeline import calibrate
    from bayesarm.report import format_summary, render, write_outputs
    from bayesarm.sensitivity import check_dataset, sensitivity

    start = time.perf_counter()
    k = _k(args)
    dataset = load_dataset(args.dataset)
    if args.sensitivity:
        check_dataset(dataset)  # before the fit, not after it
    cal = calibrate(
        dataset,
        normalisation=args.likelihood,
        k=k,
        rho=args.prior_rho,
        sigma_mm=args.prior_sigma_mm,
    )
    sens = sensitivity(dataset, normalisation=args.likelihood, k=k) if args.sensitivity else None
    files = render(cal, sensitivity=sens)
    written = write_outputs(args.out, files)
    print(format_summary(cal))
    for note in cal.warnings:
        print(f"bayesarm: warning: {note}", file=sys.stderr)
    print(
        f"wrote {', '.join(p.name for p in written)} to {args.out} "
        f"({time.perf_counter() - start:.1f} s)"
    )
    return 0


def _compare(args) -> int:
    from bayesarm.datasets import load_dataset
    from bayesarm.pipeline import compare
    from bayesarm.report import format_comparison, render_comparison, write_outputs

    start = time.perf_counter()
    dataset = load_dataset(args.dataset)
    comp = compare(
        dataset,
        normalisation=args.likelihood,
        k=_k(args),
        seed=args.seed,
        num_chains=args.chains,
        num_warmup=args.warmup,
        num_samples=args.draws,
        dense_mass=not args.diagonal_mass,
        rho=args.prior_rho,
        sigma_mm=args.prior_sigma_mm,
    )
    written = write_outputs(args.out, render_comparison(comp))
    print(format_comparison(comp))
    print(
        f"wrote {', '.join(p.name for p in written)} to {args.out} "
        f"({time.perf_counter() - start:.1f} s)"
    )
    if not comp.diagnostics["trustworthy"]:
        print(
            "bayesarm: warning: the NUTS run is not trustworthy: "
            + "; ".join(comp.diagnostics["problems"]),
            file=sys.stderr,
        )
        return EXIT_NUMERICAL if args.strict else 0
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``bayesarm`` command; returns the exit status."""
    args = _parser().parse_args(argv)
    from bayesarm.errors import DataError, NumericalError

    try:
        if args.command != "init":
            from bayesarm.compilation import enable_compilation_cache

            enable_compilation_cache()
        commands = {
            "calibrate": _calibrate,
            "compare": _compare,
            "identify": _identify,
            "init": _init,
            "validate": _validate,
        }
        return commands[args.command](args)
    except KeyboardInterrupt:
        code, message = EXIT_INTERRUPTED, "interrupted; nothing was written"
        if args.command == "validate":
            message = (
                "interrupted; finished NUTS simulations are kept in OUT/tasks: rerun the same "
                "command to resume"
            )
    except Exception as err:
        if args.debug:
            traceback.print_exc()
        if isinstance(err, DataError | OSError):
            code, message = EXIT_DATA, f"error: {err}"
        elif isinstance(err, NumericalError):
            code, message = EXIT_NUMERICAL, f"numerical failure: {err}"
        else:
            code = EXIT_INTERNAL
            message = f"internal error ({type(err).__name__}: {err}); rerun with --debug"
    print(f"bayesarm: {message}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
