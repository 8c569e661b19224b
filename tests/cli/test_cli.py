"""``bayesarm calibrate``: report.json keys, figures, and one-line errors with nothing written."""

import json
import subprocess
import sys

import numpy as np
import pytest

import bayesarm.workflows.calibration
import bayesarm.workflows.comparison
from bayesarm import NumericalError
from bayesarm.cli import main

from helpers import EQ34, NUTS_SHORT, copy_paper_dataset

PARAMS = ["a2", "a3", "d3", "alpha1", "alpha2", "gamma2", "gamma3", "beta2", "lambda"]


def test_calibrate_bundled_data_writes_report_and_figures(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bayesarm.cli",
            "calibrate",
            "--likelihood",
            "paper",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "fsbm" in proc.stdout and "1.537" in proc.stdout
    rep = json.loads((out / "report.json").read_text())
    assert rep["param_names"] == PARAMS
    assert rep["k"] == 2.0 and rep["likelihood"] == "paper"
    assert round(rep["nominal"]["lengths"]["rms_mm"]["calibration"], 3) == 8.472
    assert round(rep["regression"]["lengths"]["rms_mm"]["verification"], 3) == 1.805
    assert rep["regression"]["converged"] is True
    # The check against the exact posterior accepts FSBM here: no NUTS run, FSBM recommended.
    assert rep["recommended"] == "fsbm" and "nuts" not in rep
    assert 0.0 <= rep["recommendation"]["checks"]["psis_khat"] <= 0.7
    assert "recommended: fsbm (PSIS k-hat" in proc.stdout
    assert set(rep["regression"]["deviation"]) == set(PARAMS[:-1])
    assert set(rep["mle"]) >= {"deviation", "noise"}
    assert rep["mle"]["noise"]["lengths"]["parameter"] == "lambda"
    assert (
        rep["model"]["kinds"] == ["lengths"] and rep["dataset"]["num_lengths"]["calibration"] == 440
    )
    for key in ("prior", "fsbm"):
        entry = rep[key]
        assert set(entry["mean"]) == set(entry["sd"]) == set(PARAMS)
        assert len(entry["corr"]) == 9 and all(len(r) == 9 for r in entry["corr"])
        for split in ("calibration", "verification"):
            assert set(entry["lengths"]["sigma_mm"][split]) >= {"s1", "s2", "s3"}
            assert 0.0 <= entry["lengths"]["coverage"][split] <= 1.0
            assert entry["lengths"]["rms_mm"][split] > 0
    assert round(rep["fsbm"]["mean"]["lambda"], 5) == EQ34["lambda"][0]
    assert round(rep["fsbm"]["lengths"]["sigma_mm"]["calibration"]["s1"], 3) == 2.177
    for png in ("regression_lengths.png", "prior_lengths.png", "fsbm_lengths.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_level_sets_k(tmp_path, capsys):
    assert main(["calibrate", "--level", "0.95", "--out", str(tmp_path)]) == 0
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["k"] == pytest.approx(1.959963984540054, rel=1e-12)
    assert rep["likelihood"] == "gaussian"
    assert "gaussian likelihood" in capsys.readouterr().out


def _run_error(argv, capsys):
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def test_bad_dataset_is_one_line_and_writes_nothing(tmp_path, capsys):
    folder = copy_paper_dataset(tmp_path / "ds")
    text = (folder / "readings.csv").read_text().replace("1,1,255.78", "1,1,nan", 1)
    (folder / "readings.csv").write_text(text)
    out = tmp_path / "out"
    code, err = _run_error(["calibrate", str(folder), "--out", str(out)], capsys)
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "readings.csv, row 2, column q1" in err
    assert not out.exists()


def test_numerical_failure_exits_3(tmp_path, capsys, monkeypatch):
    def fail(*args, **kwargs):
        raise NumericalError("regression did not converge after 2 evaluations")

    monkeypatch.setattr("bayesarm.workflows.calibration.fit_regression", fail)
    code, err = _run_error(["calibrate", "--out", str(tmp_path / "out")], capsys)
    assert code == 3
    assert (
        err.strip()
        == "bayesarm: numerical failure: regression did not converge after 2 evaluations"
    )
    assert not (tmp_path / "out").exists()


def test_bad_prior_option(tmp_path, capsys):
    code, err = _run_error(
        ["calibrate", "--prior-sigma-mm", "1", "--out", str(tmp_path / "o")], capsys
    )
    assert code == 2 and "sigma_mm > sigma_halfrange_mm > 0" in err and "Traceback" not in err


def test_k_and_level_are_exclusive(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "--k", "2", "--level", "0.9", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.slow  # ~33 s; compare() itself runs in tests/test_models.py's slow cases too
def test_compare_writes_its_report_and_flags_a_short_run(tmp_path, capsys, monkeypatch):
    """A deliberately short NUTS run: compare.json has its keys, and the run is flagged (ESS)."""
    monkeypatch.setenv("BAYESARM_CACHE_DIR", "")
    seen, real = {}, bayesarm.workflows.comparison.compare
    monkeypatch.setattr(
        bayesarm.workflows.comparison,
        "compare",
        lambda *a, **kw: seen.setdefault("comp", real(*a, **kw)),
    )
    out = tmp_path / "cmp"
    argv = [
        "compare",
        "--chains",
        "2",
        "--warmup",
        str(NUTS_SHORT["num_warmup"]),
        "--draws",
        str(NUTS_SHORT["num_samples"]),
        "--out",
        str(out),
    ]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "NOT trustworthy" in captured.out
    assert "warning: the NUTS run is not trustworthy" in captured.err and "ESS" in captured.err
    rep = json.loads((out / "compare.json").read_text())
    assert rep["param_names"] == PARAMS
    for engine in ("fsbm", "nuts"):
        assert set(rep[engine]["mean"]) == set(rep[engine]["sd"]) == set(PARAMS)
        assert set(rep["lengths"]["coverage"][engine]) == {"calibration", "verification"}
    diag = rep["nuts"]["diagnostics"]
    assert {"rhat_max", "ess_bulk_min", "ess_tail_min", "divergences", "seconds"} <= set(diag)
    assert diag["trustworthy"] is False and diag["problems"]
    metrics = rep["metrics"]
    assert set(metrics["z_error"]) == set(metrics["sd_ratio"]) == set(PARAMS)
    assert {"corr_diff_max", "psis_khat", "w2", "kl"} <= set(metrics)
    assert set(rep["noise_floor"]) >= {"z_error", "sd_ratio", "corr_diff_max", "psis_khat"}
    for png in ("marginals.png", "pairs.png", "trace_rank.png", "coverage_lengths.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
    draws = bayesarm.load_draws(out / "posterior.nc")  # the draws, as ArviZ InferenceData
    np.testing.assert_array_equal(draws.draws, seen["comp"].nuts.draws)
    assert draws.layout == seen["comp"].calibration.model.layout
    # --strict turns the warning into exit status 3 (the same comparison, not sampled again).
    monkeypatch.setattr(bayesarm.workflows.comparison, "compare", lambda *a, **kw: seen["comp"])
    assert main([*argv, "--strict", "--out", str(tmp_path / "strict")]) == 3


@pytest.mark.slow
def test_unidentifiable_free_set_is_warned(tmp_path, capsys):
    folder = copy_paper_dataset(tmp_path / "ds")
    toml = (folder / "dataset.toml").read_text().replace('"beta2"]', '"beta2", "d2"]', 1)
    (folder / "dataset.toml").write_text(toml)
    assert main(["calibrate", str(folder), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "identify only 8 of the 9 free parameters" in err and "bayesarm identify" in err
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    assert rep["regression"]["jacobian_rank"] == 8 and len(rep["warnings"]) == 1


@pytest.mark.slow
def test_calibrated_arm_reloads_and_predicts_as_the_posterior_mean(tmp_path, cal_gaussian):
    out = tmp_path / "out"
    assert main(["calibrate", "--out", str(out)]) == 0
    folder = copy_paper_dataset(tmp_path / "ds")
    (folder / "calibrated_arm.toml").write_text((out / "calibrated_arm.toml").read_text())
    text = (folder / "dataset.toml").read_text()
    start, end = text.index("[arm]"), text.index("[prior]")
    (folder / "dataset.toml").write_text(
        text[:start] + '[arm]\nfile = "calibrated_arm.toml"\n\n' + text[end:]
    )
    from bayesarm import calibrate, load_dataset

    again = calibrate(load_dataset(folder))
    for split in ("calibration", "verification"):
        # The reloaded arm's nominal lengths are the FSBM mean's predictions, to float64 precision.
        np.testing.assert_allclose(
            again.predictions["nominal"]["lengths"][split].mean,
            cal_gaussian.predictions["fsbm"]["lengths"][split].mean,
            rtol=0,
            atol=1e-12,
        )


def test_init_writes_a_working_template_and_refuses_to_overwrite(tmp_path, capsys):
    folder = tmp_path / "mine"
    assert main(["init", str(folder)]) == 0
    from bayesarm import load_dataset

    ds = load_dataset(folder)
    assert ds.lengths("calibration").num_lengths == 440
    assert (folder / "dataset.toml").read_text().startswith("# A bayesarm dataset")
    capsys.readouterr()
    assert main(["init", str(folder)]) == 2
    assert "already exist; not overwritten" in capsys.readouterr().err
    tracker = tmp_path / "tracker"
    assert main(["init", str(tracker), "--example", "six-dof-tracker"]) == 0
    assert sorted(p.name for p in tracker.iterdir()) == ["dataset.toml", "points.csv"]
    assert load_dataset(tracker).point_data("verification").num_points == 20
    assert main(["init", str(tmp_path / "x"), "--example", "ur10"]) == 2
    assert "no bundled dataset 'ur10'" in capsys.readouterr().err


@pytest.mark.slow
def test_results_far_from_the_prior_are_warned(tmp_path, capsys):
    """A joint's a written 0 (a2 then moves ~0.3 m, hundreds of prior sds; leaving it out is
    refused at load) and a noise prior 30x too small are flagged in report.json and on stderr;
    the paper's own results (gamma2 ~10 prior sds out, lambda 5) are not."""
    from bayesarm import calibrate, paper_dataset

    assert calibrate(paper_dataset()).warnings == ()
    folder = copy_paper_dataset(tmp_path / "ds")
    toml = (folder / "dataset.toml").read_text()
    toml = toml.replace("a = 0.295, ", "a = 0.0, ", 1).replace(
        "sigma_mm = 4.0", "sigma_mm = 0.05", 1
    )
    toml = toml.replace("sigma_halfrange_mm = 1.5", "sigma_halfrange_mm = 0.02", 1)
    (folder / "dataset.toml").write_text(toml)
    # --exact never: the check alone (a result this far out is no Gaussian: NUTS would run).
    out = tmp_path / "out"
    assert main(["calibrate", str(folder), "--exact", "never", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    rep = json.loads((tmp_path / "out" / "report.json").read_text())
    far = [w for w in rep["warnings"] if w.startswith("FSBM puts a2 +")]
    assert far and "prior sds from their prior means" in far[0] and far[0] in err
    noise = [w for w in rep["warnings"] if w.startswith("the MLE noise level lambda is")]
    assert noise and "mm declared as m?" in noise[0]
