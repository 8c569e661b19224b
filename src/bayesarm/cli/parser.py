"""The command line's arguments: ``bayesarm calibrate|compare|identify|validate|init|design``."""

from __future__ import annotations

import argparse

from bayesarm.model.registry import JOINT_MODELS, NOISE_MODELS
from bayesarm.workflows.comparison import APPROXIMATIONS

__all__ = ["build_parser"]


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return value


def _integer(lo: int, hi: int | None, expected: str):
    """An argparse type: an integer in [lo, hi) (no upper end when hi is None)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < lo or (hi is not None and value >= hi):
            raise argparse.ArgumentTypeError(f"expected {expected}, got {text}")
        return value

    return parse


_positive_int = _integer(1, None, "a positive integer")
_non_negative_int = _integer(0, None, "a non-negative integer")
#: The noise models' names (bayesarm.model.registry: importing bayesarm.cli imports the package).
ERROR_MODELS = tuple(NOISE_MODELS)
#: What a JAX PRNG key takes (bayesarm.errors.check_seed).
_seed = _integer(0, 2**31, "an integer in [0, 2^31)")


def _add_error_model(cmd: argparse.ArgumentParser) -> None:
    cmd.add_argument(
        "--error-model",
        choices=tuple(ERROR_MODELS),
        default=None,
        help="how values err: iid (independently, the paper's), seating (lengths: a shared "
        "3-D error per seating of the probe plus a per-length noise), seating-scale (seating, "
        "and a scale error shared by a configuration's lengths), seating-anisotropic (seating, "
        "with an sd of its own along the hole's axis: [artifact] hole_axis) or student-t "
        "(heavy-tailed errors per measurement, [errors] nu degrees of freedom, default 4: "
        "outliers weigh little); default: the dataset's [errors] model, else iid",
    )


#: The bundled datasets' names (bayesarm.datasets.BUNDLED, tested equal; not imported here,
#: so that --help does not load JAX).
BUNDLED_NAMES = (
    "paper",
    "six-dof",
    "six-dof-tracker",
    "six-dof-mixed",
    "ur5e-tracker",
    "pr2-mocap",
)


def _add_dataset(cmd: argparse.ArgumentParser) -> None:
    cmd.add_argument(
        "dataset",
        nargs="?",
        default=None,
        help="dataset folder (dataset.toml + CSVs) or a bundled name ("
        + ", ".join(BUNDLED_NAMES)
        + "); default: the bundled paper data",
    )


def _add_common(cmd: argparse.ArgumentParser) -> None:
    _add_dataset(cmd)
    _add_error_model(cmd)
    cmd.add_argument(
        "--expansion",
        choices=("auto", "mle", "marginal"),
        default="auto",
        help="where FSBM expands the log-likelihood: at the MLE (the paper's) or where the noise "
        "levels account for the fitted parameters (marginal: REML-like; honest noise levels "
        "with correlated errors or few measurements per parameter); auto (default): marginal "
        "for correlated errors or few values per parameter, else the MLE",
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bayesarm", description="Bayesian kinematic calibration of serial arms."
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", required=True)
    cal = sub.add_parser(
        "calibrate",
        help="regression, MLE and FSBM update on a dataset; writes report.json and figures",
        description="Calibrate an arm from artifact lengths and/or tracker points: regression "
        "(one kind of measurement), MLE and the FSBM update, with bounds on both splits.",
    )
    _add_common(cal)
    cal.add_argument(
        "--exact",
        choices=("auto", "always", "never"),
        default="auto",
        help="the exact posterior (NUTS): auto (default) samples it where a quick PSIS check "
        "rejects FSBM's Gaussian and recommends it; always samples it; never only checks",
    )
    cal.add_argument("--seed", type=_seed, default=0, help="seed of the check and of NUTS")
    cal.add_argument(
        "--sensitivity",
        action="store_true",
        help="also rerun over rho 0/0.2/0.5 and each noise level's central sd x 0.5/1/1.5 "
        "(the paper's Tables V-VI: sigma 2/4/6 mm)",
    )
    cal.add_argument(
        "--leave-one-session-out",
        action="store_true",
        help="also calibrate on every session but one and predict that one as a new day, for "
        "each session of the points (one calibration per session)",
    )
    cmp = sub.add_parser(
        "compare",
        help="FSBM (and Laplace, SVI, Pathfinder, a flow) against NUTS on the same likelihood; "
        "writes compare.json "
        "and figures",
        description="Sample the exact posterior with NUTS (twice, for the Monte Carlo noise "
        "floor) and compare it with the FSBM Gaussian, and with the other approximations "
        "--engines names: moments, PSIS k-hat, coverage, seconds.",
    )
    _add_common(cmp)
    cmp.add_argument("--chains", type=_positive_int, default=4)
    cmp.add_argument("--warmup", type=_positive_int, default=1000)
    cmp.add_argument("--draws", type=_positive_int, default=1000)
    cmp.add_argument("--seed", type=_seed, default=0)
    cmp.add_argument(
        "--diagonal-mass",
        action="store_true",
        help="diagonal mass matrix adaptation (default: dense where the warmup has 15 draws per "
        "parameter, else diagonal; the chains run whitened by FSBM's covariance either way)",
    )
    cmp.add_argument(
        "--engines",
        default="fsbm",
        help="comma-separated approximations to set beside NUTS (of "
        f"{','.join(APPROXIMATIONS)}; FSBM's always): moments, k-hat, coverage and seconds of "
        "each (default: fsbm)",
    )
    cmp.add_argument(
        "--strict",
        action="store_true",
        help="exit with status 3 when the NUTS run fails its diagnostics",
    )
    ver = sub.add_parser(
        "verify",
        help="is the calibrated arm within its specification? conformance probabilities, "
        "risks and the ISO 14253-1 verdict; writes verification.json and a figure",
        description="Calibrate (as calibrate does), then test the calibrated arm against "
        "SPEC.toml's maximum permissible errors on the dataset's verification split or on "
        "--tests: each test's and the whole test's probability of conformance, predicted and "
        "given the measured errors, the decision rule's consumer's and producer's risks, the "
        "guard-banded verdict, and whether the measured errors are what the calibration "
        "predicts (drift).",
    )
    _add_common(ver)
    ver.add_argument("--spec", required=True, help="the specification, a TOML file")
    ver.add_argument(
        "--tests",
        default=None,
        help="a dataset folder of the same arm whose measurements (both splits) are the test "
        "(a later verification campaign); default: DATASET's verification split",
    )
    ver.add_argument(
        "--exact",
        choices=("auto", "always", "never"),
        default="auto",
        help="as calibrate's: the belief tested is the one the PSIS check recommends",
    )
    ver.add_argument(
        "--test-draws",
        type=_positive_int,
        default=4000,
        help="draws of the test's errors (default 4000)",
    )
    ver.add_argument("--seed", type=_seed, default=0)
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
        help="bundled dataset to start from: paper (artifact lengths, default), six-dof, "
        "six-dof-tracker (laser tracker points), six-dof-mixed (both) or ur5e-tracker (a URDF "
        "arm, tracker points)",
    )
    ident = sub.add_parser(
        "identify",
        help="which parameters the data can identify; writes identify.json",
        description="SVD of the prior-sd-scaled Jacobian of the calibration residuals at the "
        "nominal arm: rank, parameters without effect, collinear groups, and parameters that "
        "could be freed.",
    )
    _add_dataset(ident)
    ident.add_argument(
        "--params",
        default="all",
        help="comma-separated parameters to examine (default: all 5 per joint)",
    )
    ident.add_argument("--out", required=True, help="output folder")
    val = sub.add_parser(
        "validate",
        help="simulation-based calibration of the engines; writes validation.json and figures",
        description="Draw parameters from the prior, simulate the measurements of a fixed design "
        "(lengths, points or both), fit every engine and check its calibration: SBC rank ECDFs "
        "with simultaneous bands, coverage of parameter intervals and of the held-out "
        "measurements' bounds (Clopper-Pearson), PSIS k-hat, errors against NUTS. NUTS runs as "
        "Dask tasks, resumable from --out.",
    )
    val.add_argument(
        "--arm",
        default="paper",
        help="the design of a bundled dataset (paper: Table VII's readings; "
        + ", ".join(BUNDLED_NAMES[1:])
        + ") or of a dataset folder: lengths, points or both",
    )
    _add_error_model(val)
    val.add_argument(
        "--engines",
        default="fsbm,laplace-map",
        help="comma-separated: fsbm, laplace-map, fsbm-marginal (FSBM with noise levels that "
        "account for the fitted parameters), svi, pathfinder, flow (one fit per simulation, "
        "from its FSBM Gaussian), nuts (default fsbm,laplace-map)",
    )
    val.add_argument("--num-simulations", type=_positive_int, default=200)
    val.add_argument(
        "--likelihood",
        choices=("gaussian", "paper"),
        default="gaussian",
        help="likelihood the engines fit with; data are always simulated from the gaussian one",
    )
    val.add_argument("--seed", type=_seed, default=0)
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
    models = sub.add_parser(
        "compare-models",
        help="fit every error model and compare them by PSIS-LOO and evidence; writes models.json",
        description="Calibrate the dataset under each error model (FSBM, MLE), sample each "
        "exact posterior with NUTS, and compare them by PSIS-LOO leaving out one configuration "
        "(or point) at a time, with k-hat diagnostics, and by the Laplace evidence.",
    )
    _add_dataset(models)
    models.add_argument(
        "--error-models",
        default=None,
        help=f"comma-separated models to compare: an error model (of {','.join(ERROR_MODELS)}), "
        f"each with + and the joint models to switch on (of {','.join(JOINT_MODELS)}), e.g. "
        "iid,iid+compliance; default: every error model that fits the dataset's kinds of "
        "measurement, and the dataset's own with each joint model that applies toggled",
    )
    models.add_argument("--chains", type=_positive_int, default=4)
    models.add_argument("--warmup", type=_positive_int, default=1000)
    models.add_argument("--draws", type=_positive_int, default=1000)
    models.add_argument(
        "--loo-refits",
        type=_non_negative_int,
        default=20,
        help="at most this many LOO groups per model whose Pareto k-hat is above ArviZ's "
        "threshold get their elpd from an exact NUTS refit without them (default 20; 0: none)",
    )
    models.add_argument("--seed", type=_seed, default=0)
    models.add_argument("--out", required=True, help="output folder")
    des = sub.add_parser(
        "design",
        help="choose the next measurements from a candidate pool; writes design.json",
        description="Greedy Bayesian design: choose --select measurements (artifact "
        "configurations or probe positions) from the dataset's calibration data, or from the "
        "measurements of a candidate dataset of the same arm (then starting from the "
        "posterior of the data already taken), by their linearised effect on the posterior: "
        "expected information gain (d), A-optimality (a), or the mean (i) / largest (g) "
        "parameter-driven sd of the verification measurements; random designs as a baseline, "
        "and optionally a proof by simulation (--check).",
    )
    _add_dataset(des)
    _add_error_model(des)
    des.add_argument("--select", type=_positive_int, required=True, help="how many to choose")
    des.add_argument(
        "--criterion", choices=("d", "a", "i", "g"), default="i", help="what to optimise"
    )
    des.add_argument(
        "--candidates",
        default=None,
        help="a dataset folder of the same arm whose measurements (both splits) are the pool; "
        "the design then starts from the posterior of DATASET's calibration data",
    )
    des.add_argument(
        "--sample",
        type=_non_negative_int,
        default=0,
        help="points data: a pool of this many readings drawn by quasi-Monte Carlo within the "
        "joint limits of a URDF arm, else the range of the dataset's readings (the design then "
        "starts from the posterior)",
    )
    des.add_argument(
        "--start",
        choices=("prior", "posterior"),
        default=None,
        help="the belief before the design (default: prior; posterior with --candidates)",
    )
    des.add_argument(
        "--random", type=_non_negative_int, default=200, help="random designs as a baseline"
    )
    des.add_argument(
        "--check",
        type=_non_negative_int,
        default=0,
        help="simulations per design for a proof by simulation (0: none): the design and "
        "--check-designs random ones, FSBM fitted to each simulated dataset",
    )
    des.add_argument("--check-designs", type=_positive_int, default=10)
    des.add_argument("--seed", type=_seed, default=0)
    des.add_argument("--out", required=True, help="output folder")
    return parser
