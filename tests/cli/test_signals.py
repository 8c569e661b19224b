"""SIGINT and SIGTERM at any moment (issue 27 item 2): one line on stderr, exit 130 or 143, an
earlier --out untouched; through the command's process entry (bayesarm_launch), as a user runs
it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from bayesarm.cli import commands, main, signals

LAUNCH = "import sys, bayesarm_launch; sys.argv[0] = 'bayesarm'; sys.exit(bayesarm_launch.main())"


def _signalled(args, sig, after_s: float):
    proc = subprocess.Popen(
        [sys.executable, "-c", LAUNCH, *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    time.sleep(after_s)
    running = proc.poll() is None
    proc.send_signal(sig)
    err = proc.communicate(timeout=120)[1]
    return running, proc.returncode, err


@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_the_libraries_import_is_one_line(tmp_path, sig, status):
    # 0.3 s in, NumPy or JAX is importing: a KeyboardInterrupt raised there became an
    # ImportError traceback (or was swallowed and the run went on to write --out).
    running, code, err = _signalled(["calibrate", "--out", str(tmp_path / "out")], sig, 0.3)
    assert running and code == status, err
    assert err == "bayesarm: interrupted; nothing was written\n"
    assert not (tmp_path / "out").exists()


def test_a_swallowed_interrupt_still_stops_the_command_before_it_writes(tmp_path, monkeypatch):
    def swallowing(args):  # as JAX's garbage-collector callback does: "Exception ignored"
        try:
            signals._handler(signal.SIGINT, None)
        except KeyboardInterrupt:
            pass
        commands._write(args, {"report.json": b"{}"}, "summary", 0.0)
        return 0

    monkeypatch.setattr(commands, "_calibrate", swallowing)
    assert main(["calibrate", "--out", str(tmp_path / "out")]) == 130
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.parametrize("after_s", [3.0, 8.0])
@pytest.mark.parametrize(("sig", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_fit_leaves_the_earlier_results(tmp_path, sig, status, after_s):
    out = tmp_path / "out"
    args = ["calibrate", "six-dof-tracker", "--exact", "always", "--out", str(out)]
    assert main(["identify", "--out", str(out)]) == 0  # an earlier result set
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    running, code, err = _signalled(args, sig, after_s)  # --exact always: NUTS, > 30 s
    assert running and code == status, err
    assert err == "bayesarm: interrupted; nothing was written\n"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(12))
def test_a_signal_at_a_random_moment_leaves_earlier_or_whole_new_results(tmp_path, seed):
    """Fuzzed over the command's whole life (import, compile, fit, report, write): a signal
    before the end stops it with one line and the earlier result set as it was; one after it
    finds the new set whole. No temporary is left either way."""
    import random

    rng = random.Random(seed)
    sig, status = rng.choice([(signal.SIGINT, 130), (signal.SIGTERM, 143)])
    out = tmp_path / "out"
    assert main(["identify", "--out", str(out)]) == 0  # an earlier result set
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    running, code, err = _signalled(["calibrate", "--out", str(out)], sig, rng.uniform(0.1, 12.0))
    if running and code != 0:
        assert code == status, err
        assert err == "bayesarm: interrupted; nothing was written\n"
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    else:  # finished before the signal, or the signal came once its results were in place
        assert code == 0, err
        assert (out / "report.json").is_file() and "report.json" not in before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_signal_while_the_results_swap_in_is_too_late_to_undo_them(tmp_path, monkeypatch):
    """Between the two renames that put a result set in place a signal is held back, and once
    the set is there it is ignored: the results are whole and the status 0 (raised there, it
    would leave the new set in place with "nothing was written" said)."""
    import contextlib

    swap = signals.final_swap

    @contextlib.contextmanager
    def swap_with_a_signal():
        with swap():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)  # the handler runs here, held back
            yield

    out = tmp_path / "out"
    assert main(["identify", "--out", str(out)]) == 0  # an earlier set, replaced below
    monkeypatch.setattr(signals, "final_swap", swap_with_a_signal)
    assert main(["identify", "--out", str(out), "--params", "a2,a3"]) == 0
    assert (out / "identify.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert not signals.pending()
