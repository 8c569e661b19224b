"""The posterior-validation suite: SBC ranks, coverage, the engines' calibration, Dask, resume."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
import scipy.optimize
import scipy.stats

import bayesarm
from bayesarm import DataError
from bayesarm.datasets import BUNDLED
from bayesarm.datasets.recipes import write_six_dof_design
from bayesarm.inference.laplace import fit_laplace_map
from bayesarm.model.model import compiled
from bayesarm.report import render_validation
from bayesarm.validation import (
    clopper_pearson,
    load_problem,
    problem_from_dataset,
    rank_ecdf,
    simulate,
    validate,
)

from helpers import assert_regenerated

NUTS_FAST = dict(num_chains=2, num_warmup=150, num_samples=200)  # slow tier: enough ESS


@pytest.fixture(scope="module")
def paper_problem():
    return load_problem("paper")


def test_clopper_pearson_matches_scipy():
    for k, n in ((0, 20), (7, 20), (20, 20), (190, 200)):
        ci = scipy.stats.binomtest(k, n).proportion_ci(0.95, method="exact")
        assert clopper_pearson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_rank_ecdf_passes_uniform_ranks_and_flags_skewed_ones():
    rng = np.random.default_rng(0)
    uniform = rng.integers(0, 100, size=(400, 3))
    assert rank_ecdf(uniform, 99)["ok"].all()
    # An overconfident posterior puts the truth in its tails: U-shaped ranks.
    z = rng.standard_normal((400, 1)) * 1.5
    draws = rng.standard_normal((400, 99))
    u_shaped = np.sum(draws < z, axis=1, keepdims=True)
    biased = np.minimum(rng.integers(0, 100, size=(400, 1)) + 15, 99)
    result = rank_ecdf(np.hstack([u_shaped, biased]), 99)
    assert not result["ok"].any()
    with pytest.raises(DataError, match="multiple of 20"):
        rank_ecdf(uniform, 50)


def test_simulations_are_reproducible_per_index(paper_problem):
    a = simulate(paper_problem, 3, [0, 1, 2, 3])
    b = simulate(paper_problem, 3, [2, 3])
    (lengths_a,), (lengths_b,) = a[1]["lengths"], b[1]["lengths"]
    np.testing.assert_array_equal(lengths_a[2:], lengths_b)
    theta = a[0]
    # theta is a prior draw; lengths are near the true lengths of theta (noise exp(lambda)).
    design = paper_problem.design["lengths"]
    exact = bayesarm.predicted_lengths(theta[0, :-1], paper_problem.model.arm, design)
    resid = lengths_a[0] - np.asarray(exact)
    # 440 lengths: the sample sd is within 3.5 of its relative standard errors (3.4 %).
    assert np.std(resid) == pytest.approx(np.exp(theta[0, -1]), rel=0.12)


@pytest.mark.parametrize(
    "normalisation", ["gaussian", pytest.param("paper", marks=pytest.mark.slow)]
)
def test_vectorised_engines_are_the_single_dataset_ones(paper_problem, normalisation):
    """The validation suite's batched path (vmap) on the paper's own data gives the MLE and the
    FSBM posterior of :func:`bayesarm.calibrate`."""
    from bayesarm.validation.gaussian import _fit

    cal = bayesarm.calibrate(normalisation=normalisation)
    observed = jax.tree_util.tree_map(lambda v: np.asarray(v)[None], cal.model.observed(cal.data))
    x0 = cal.model.initial_point(cal.data)[None]
    fits = _fit(paper_problem, cal.model, ("fsbm",), observed, x0)
    mean, cov, ok = (v[0] for v in fits["fsbm"])
    assert bool(ok)
    np.testing.assert_allclose((mean - cal.fsbm.mean) / cal.fsbm.sd, 0.0, atol=1e-6)
    scale = np.outer(cal.fsbm.sd, cal.fsbm.sd)
    np.testing.assert_allclose(cov / scale, cal.fsbm.cov / scale, rtol=0, atol=1e-6)


def test_laplace_map_is_the_posterior_mode(cal_gaussian):
    cal = cal_gaussian
    lap = fit_laplace_map(cal.model, cal.data, cal.prior, init=cal.fsbm)
    assert lap.engine == "laplace-map"
    sd = cal.fsbm.sd
    prec = cal.prior.precision

    def neg_log_post(u):
        x = cal.fsbm.mean + sd * u
        r = x - cal.prior.mean
        return -float(compiled(cal.model).log_likelihood(x, cal.data)) + 0.5 * r @ prec @ r

    sol = scipy.optimize.minimize(
        neg_log_post,
        np.zeros_like(sd),
        method="Nelder-Mead",
        options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": 20000},
    )
    np.testing.assert_allclose((lap.mean - cal.fsbm.mean) / sd, sol.x, atol=2e-3)
    # The mode differs from FSBM's mean (expanded at the MLE), most for lambda.
    shift = (lap.mean - cal.fsbm.mean) / sd
    assert abs(shift[-1]) > 0.3 and abs(shift[-1]) == pytest.approx(np.max(np.abs(shift)))


@pytest.fixture(scope="module")
def paper_gaussian(paper_problem):
    return validate(paper_problem, engines=("fsbm", "laplace-map"), num_simulations=256)


def _lambda_bias(validation, engine):
    """Mean over simulations of (truth - posterior mean) / posterior sd of lambda, as reported,
    checked against the records."""
    rec = validation.records[engine]
    z = (rec["theta"][:, -1] - rec["mean"][:, -1]) / rec["sd"][:, -1]
    reported = validation.summary["engines"][engine]["truth_z"]["lambda"]
    assert reported["mean"] == pytest.approx(np.mean(z), rel=1e-12)
    assert reported["se"] == pytest.approx(np.std(z, ddof=1) / np.sqrt(z.size), rel=1e-12)
    return reported["mean"]


@pytest.mark.slow
def test_laplace_map_calibration_on_the_paper_arm(paper_gaussian):
    """The mode's lambda is less biased than the MLE's (it still ignores the marginalisation
    over the 8 kinematic parameters: at 1000 simulations SBC detects it, see the benchmark)."""
    s = paper_gaussian.summary["engines"]["laplace-map"]
    assert s["num_failed"] == 0
    assert all(s["rank_ecdf_ok"].values()), s["problems"]
    for kind in ("parameters", "lengths"):
        for level, c in s["coverage"][kind].items():
            assert c["lo"] <= float(level) <= c["hi"], (kind, level, c)
    assert s["psis_khat"]["median"] < 0.5
    assert 0 < _lambda_bias(paper_gaussian, "laplace-map") < _lambda_bias(paper_gaussian, "fsbm")


@pytest.mark.slow
def test_fsbm_calibration_is_measured_as_it_is(paper_gaussian):
    """FSBM expands at the MLE, whose lambda ignores the fitted parameters' degrees of freedom
    (m = 440, p = 8): lambda sits ~0.3 posterior sd below the truth on average. The kinematic
    parameters and the length bounds are calibrated."""
    s = paper_gaussian.summary["engines"]["fsbm"]
    kinematic = [n for n in s["rank_ecdf_ok"] if n != "lambda"]
    assert all(s["rank_ecdf_ok"][n] for n in kinematic)
    c = s["coverage"]["lengths"]["0.95"]
    assert c["lo"] <= 0.95 <= c["hi"]
    # The bias, 3 standard errors (1 / sqrt(N)) from 0 at least. At N = 256 the ECDF test may
    # not yet see it; at 1000 it does (benchmarks/results/bench_validation.json).
    n = s["num_simulations"]
    assert max(0.15, 3 / np.sqrt(n)) < _lambda_bias(paper_gaussian, "fsbm") < 0.5


@pytest.mark.slow
def test_svi_and_pathfinder_are_validated_like_the_vectorised_engines(paper_problem):
    """One fit per simulation from its FSBM Gaussian, scored by the same records (ranks,
    intervals, held-out coverage, k-hat): on the paper's arm both are calibrated, and neither
    inherits FSBM's low lambda (they fit the exact posterior, not the MLE's curvature)."""
    v = validate(paper_problem, engines=("fsbm", "svi", "pathfinder"), num_simulations=40,
                 num_khat_simulations=10)  # fmt: skip
    for engine in ("svi", "pathfinder"):
        s = v.summary["engines"][engine]
        assert s["num_failed"] == 0 and s["calibrated"], (engine, s["problems"])
        rec = v.records[engine]
        assert rec["ranks"].shape == (40, len(paper_problem.prior.names))
        assert np.all(np.isfinite(rec["khat"][:10])) and np.all(np.isnan(rec["khat"][10:]))
        assert s["psis_khat"]["median"] < 0.7
        # the same simulations: their means differ from FSBM's by a fraction of an sd
        z = (rec["mean"] - v.records["fsbm"]["mean"]) / v.records["fsbm"]["sd"]
        assert np.median(np.abs(z[:, :-1])) < 0.2


@pytest.mark.slow
def test_a_flow_is_validated_from_its_draws(paper_problem):
    """The flow's draws scored as NUTS's are (ranks among its draws, quantile intervals,
    predictions from its draws), its k-hat its own: on the paper's arm it is calibrated and
    does not inherit FSBM's low lambda."""
    v = validate(paper_problem, engines=("fsbm", "flow"), num_simulations=40)
    s = v.summary["engines"]["flow"]
    assert s["num_failed"] == 0 and s["calibrated"], s["problems"]
    rec = v.records["flow"]
    assert rec["ranks"].shape == (40, len(paper_problem.prior.names))
    assert np.all(np.isfinite(rec["khat"])) and s["psis_khat"]["median"] < 0.7
    assert abs(s["truth_z"]["lambda"]["mean"]) < 3 * s["truth_z"]["lambda"]["se"] + 0.1
    z = (rec["mean"] - v.records["fsbm"]["mean"]) / v.records["fsbm"]["sd"]
    assert np.median(np.abs(z[:, :-1])) < 0.2


@pytest.mark.slow
def test_misspecified_likelihood_is_flagged(paper_problem):
    v = validate(paper_problem, engines=("fsbm",), num_simulations=128, normalisation="paper")
    assert v.summary["misspecified"]
    for engine, s in v.summary["engines"].items():
        assert not s["calibrated"], engine
        assert not s["rank_ecdf_ok"]["lambda"]
        # sigma is overestimated by sqrt(2): the length bounds are far too wide.
        assert s["coverage"]["lengths"]["0.5"]["lo"] > 0.5
        assert any("coverage differs" in p for p in s["problems"])


def test_bad_arguments_are_data_errors(paper_problem, tmp_path):
    with pytest.raises(DataError, match="unknown engine"):
        validate(paper_problem, engines=("mcmc",), num_simulations=4)
    with pytest.raises(DataError, match="output folder"):
        validate(paper_problem, engines=("nuts",), num_simulations=4)
    with pytest.raises(
        DataError,
        match="expected paper, six-dof, six-dof-tracker, six-dof-mixed, ur5e-tracker, pr2-mocap or",
    ):
        load_problem("no-such-arm")


@pytest.mark.slow
def test_six_dof_design_is_reproducible(tmp_path):
    write_six_dof_design(tmp_path)
    assert_regenerated(
        tmp_path, BUNDLED["six-dof"], ("dataset.toml", "artifact.csv", "readings.csv")
    )


@pytest.mark.slow
def test_six_dof_design_validates():
    problem = load_problem("six-dof")
    assert problem.model.arm.num_joints == 6 and problem.model.arm.num_free == 9
    v = validate(problem, engines=("fsbm",), num_simulations=64)
    for s in v.summary["engines"].values():
        assert s["num_failed"] == 0
        c = s["coverage"]["lengths"]["0.95"]
        assert c["lo"] <= 0.95 <= c["hi"]


def _cli(*args):
    return [sys.executable, "-m", "bayesarm.cli", *args]


@pytest.mark.slow
def test_nuts_on_a_dask_local_cluster_resumes_after_a_kill(paper_problem, tmp_path):
    """Kill a NUTS validation run mid-way (process group, workers included); the rerun keeps
    every finished task file as it was, computes only the rest, and the result is calibrated."""
    out = tmp_path / "run"
    n = 16
    args = (
        "validate",
        "--engines",
        "fsbm,nuts",
        "--num-simulations",
        str(n),
        "--chains",
        "2",
        "--warmup",
        str(NUTS_FAST["num_warmup"]),
        "--draws",
        str(NUTS_FAST["num_samples"]),
        "--rank-draws",
        "19",
        "--workers",
        "2",
        "--no-progress",
        "--out",
        str(out),
    )
    proc = subprocess.Popen(
        _cli(*args), start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 300
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            done = sorted((out / "tasks").glob("nuts-*.npz"))
            if len(done) >= 3:
                break
            time.sleep(0.5)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = sorted((out / "tasks").glob("nuts-*.npz"))
    assert 3 <= len(done) < n, "the run was not interrupted mid-way"
    before = {p.name: p.stat().st_mtime_ns for p in done}
    assert not (out / "validation.json").exists()

    # The rerun goes to a running cluster (``--scheduler``): the other path to Dask.
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=":0") as cluster:
        v = validate(
            paper_problem,
            engines=("fsbm", "nuts"),
            num_simulations=n,
            out=out,
            num_rank_draws=19,
            scheduler=cluster.scheduler_address,
            **NUTS_FAST,
        )
    assert v.summary["nuts_tasks_computed"] == n - len(before)
    assert {p.name: p.stat().st_mtime_ns for p in done} == before
    s = v.summary["engines"]["nuts"]
    assert s["num_simulations"] == n and s["num_failed"] == 0
    assert s["sampler"]["simulations_with_divergences"] == 0
    assert all(s["rank_ecdf_ok"].values())
    for kind in ("parameters", "lengths"):
        c = s["coverage"][kind]["0.95"]
        assert c["lo"] <= 0.95 <= c["hi"]
    # NUTS sampled the posterior FSBM approximates, not something else (e.g. the prior).
    vs = v.summary["engines"]["fsbm"]["vs_nuts"]
    for name in paper_problem.prior.names[:-1]:
        assert abs(vs["z_error"][name]["median"]) < 0.2, name
        assert 0.85 < vs["sd_ratio"][name]["median"] < 1.15, name

    # The draws of every simulation, in one InferenceData file.
    path = tmp_path / "posterior.nc"
    path.write_bytes(render_validation(v)["posterior.nc"])
    one = bayesarm.load_draws(path, simulation=5)
    p = len(paper_problem.prior.names)
    assert one.draws.shape == (2, NUTS_FAST["num_samples"], p)
    assert one.layout == paper_problem.model.layout
    np.testing.assert_allclose(one.mean, v.records["nuts"]["mean"][5], rtol=1e-12)

    # Another seed in the same folder would mix runs: refused.
    with pytest.raises(DataError, match="different run"):
        validate(
            paper_problem,
            engines=("nuts",),
            num_simulations=n,
            out=out,
            seed=1,
            num_rank_draws=19,
            **NUTS_FAST,
        )


@pytest.mark.slow  # a minute on 2 cores (a subprocess compiling the vectorised engines)
def test_cli_validate_writes_the_report(tmp_path):
    """The report and figures; validate() itself runs in the default tier
    (tests/test_models.py::test_validation_runs_on_every_model)."""
    out = tmp_path / "v"
    done = subprocess.run(
        _cli("validate", "--num-simulations", "40", "--engines", "fsbm", "--out", str(out)),
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    report = json.loads((out / "validation.json").read_text())
    fsbm = report["engines"]["fsbm"]
    assert set(fsbm["coverage"]) == {"parameters", "lengths", "per_parameter"}
    assert set(fsbm["coverage"]["lengths"]) == {"0.5", "0.8", "0.9", "0.95"}
    assert set(fsbm["rank_ecdf_ok"]) == set(bayesarm.paper_dataset().arm.free) | {"lambda"}
    assert fsbm["num_simulations"] == 40 and fsbm["seconds"] > 0
    for name in ("rank_ecdf_fsbm.png", "coverage.png", "khat.png"):
        assert (out / name).stat().st_size > 1000
    assert "fsbm:" in done.stdout


def test_cli_validate_refuses_a_missing_arm_in_one_line(tmp_path):
    bad = subprocess.run(
        _cli("validate", "--arm", str(tmp_path / "none"), "--out", str(tmp_path / "v")),
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr


@pytest.mark.slow
def test_ctrl_c_of_a_dask_run_is_one_line(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group, workers included (issue 15 class 7):
    one line, exit 130, finished tasks kept, no tracebacks of workers or nannies, no report."""
    out = tmp_path / "run"
    args = ("validate", "--engines", "fsbm,nuts", "--num-simulations", "16", "--chains", "2")
    args += ("--warmup", "100", "--draws", "100", "--rank-draws", "19", "--workers", "2")
    proc = subprocess.Popen(
        _cli(*args, "--no-progress", "--out", str(out)),
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((out / "tasks").glob("nuts-*.npz"))) >= 2:
            break
        time.sleep(0.5)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert err.count("\n") == 1 and "rerun the same command to resume" in err, err
    assert "Traceback" not in err and not (out / "validation.json").exists()
    assert len(list((out / "tasks").glob("nuts-*.npz"))) >= 2
    assert not list(tmp_path.glob(".run.*")) and not list((out / "tasks").glob(".nuts-*.tmp"))


def test_user_dataset_is_a_problem(tmp_path):
    problem = problem_from_dataset(bayesarm.paper_dataset())
    assert problem.design["lengths"].num_lengths == 440
    assert problem.held_out["lengths"].num_lengths == 220
    # Equal problems are one problem (their compiled programs are shared).
    assert problem == load_problem("paper") and hash(problem) == hash(load_problem("paper"))


def test_ctrl_c_is_one_line_and_says_how_to_resume(monkeypatch, tmp_path, capsys):
    import bayesarm.validation
    from bayesarm.cli import main

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(bayesarm.validation, "validate", interrupted)
    assert main(["validate", "--engines", "nuts", "--out", str(tmp_path)]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rerun the same command to resume" in err


@pytest.mark.parametrize("seed", [2**64, -1, 1.5, True])
def test_a_seed_out_of_range_is_refused(paper_problem, seed):
    with pytest.raises(DataError, match=r"seed must be an integer in \[0, 2\^31\)"):
        validate(paper_problem, engines=("fsbm",), num_simulations=4, seed=seed)


def test_cli_refuses_a_huge_seed(capsys):
    from bayesarm.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["validate", "--seed", str(2**70), "--out", "x"])
    assert exc.value.code == 2 and "expected an integer in [0, 2^31)" in capsys.readouterr().err


def test_more_simulations_than_memory_holds_are_refused_before_any_work(tmp_path, capsys):
    from bayesarm.cli import main

    out = tmp_path / "v"
    assert main(["validate", "--num-simulations", str(10**12), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "simulations need about" in err and "GiB of memory" in err
    assert not out.exists()
