"""Result folders are written whole or not at all, and only over bayesarm's own results."""

import json
import os
import subprocess
import sys
import threading

import pytest

from bayesarm import DataError
from bayesarm.cli import main
from bayesarm.files import MARKER, check_output_folder, write_results


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], check=True,
                          capture_output=True, text=True)  # fmt: skip
    return int(proc.stdout)


def test_results_replace_an_earlier_set_whole(tmp_path):
    out = tmp_path / "out"
    write_results(out, {"report.json": b"{}", "old.png": b"png"})
    assert json.loads((out / MARKER).read_text())["files"] == ["old.png", "report.json"]
    written = write_results(out, {"report.json": b"{1}"})
    assert written == [out / "report.json"]
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "report.json"]  # no stale figure
    assert (out / "report.json").read_bytes() == b"{1}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporaries


def test_a_failure_while_writing_leaves_the_earlier_set_and_no_temporary(tmp_path):
    out = tmp_path / "out"
    write_results(out, {"report.json": b"first"})
    with pytest.raises(TypeError):
        write_results(out, {"report.json": b"second", "figure.png": "not bytes"})
    assert (out / "report.json").read_bytes() == b"first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_resumable_tasks_are_carried_over_and_a_killed_runs_leftovers_removed(tmp_path):
    out = tmp_path / "out"
    (out / "tasks").mkdir(parents=True)
    (out / "tasks" / "run.json").write_text("{}")
    (out / "tasks" / "nuts-000000.npz").write_bytes(b"task")
    leftover = tmp_path / f".out.bayesarm-{_dead_pid()}-abc123.partial"  # a killed run's
    leftover.mkdir()
    (leftover / "report.json").write_bytes(b"half")
    write_results(out, {"validation.json": b"{}"})
    assert (out / "tasks" / "nuts-000000.npz").read_bytes() == b"task"
    assert (out / "validation.json").exists() and not leftover.exists()


@pytest.mark.parametrize("what", ["empty", "file", "foreign"])
def test_unusable_folders_are_refused(tmp_path, what):
    target = {"empty": "", "file": tmp_path / "a.txt", "foreign": tmp_path / "mine"}[what]
    if what == "file":
        target.write_text("x")
    if what == "foreign":
        target.mkdir()
        (target / "thesis.tex").write_text("do not delete")
    message = {"empty": "an output folder is needed", "file": "is a file", "foreign": "thesis.tex"}
    with pytest.raises(DataError, match=message[what]):
        check_output_folder(target)
    if what == "foreign":
        with pytest.raises(DataError):
            write_results(target, {"report.json": b"{}"})
        assert os.listdir(target) == ["thesis.tex"]


def test_cli_refuses_an_unusable_out_before_the_fit(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    for out in ("", str(mine)):
        assert main(["calibrate", "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.startswith("bayesarm: error: --out") and err.count("\n") == 1
    assert os.listdir(mine) == ["notes.txt"]


@pytest.mark.parametrize("added", ["notes.txt", "analysis/fig.txt"])
def test_a_file_added_to_a_result_folder_is_never_replaced(tmp_path, capsys, added):
    out = tmp_path / "out"
    write_results(out, {"report.json": b"{}"})
    (out / added).parent.mkdir(exist_ok=True)
    (out / added).write_text("mine")
    first = added.split("/")[0]
    with pytest.raises(DataError, match=f"holds {first}, which bayesarm did not write"):
        write_results(out, {"report.json": b"{1}"})
    assert main(["calibrate", "--out", str(out)]) == 2  # refused before the fit
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "choose another --out or move it" in err
    assert (out / added).read_text() == "mine" and (out / "report.json").read_bytes() == b"{}"


@pytest.mark.parametrize("name", ["*", "keep", "[k]eep", "kee?"])
def test_no_users_folder_matches_a_temporary(tmp_path, name):
    mine = tmp_path / ".keep.me.partial"  # a user's, next to --out: no name is a pattern
    mine.mkdir()
    (mine / "data.csv").write_text("keep")
    also = tmp_path / f".{name}.bayesarm-x.partial"  # not a pid: not bayesarm's
    also.mkdir()
    write_results(tmp_path / name, {"report.json": b"{}"})
    write_results(tmp_path / name, {"report.json": b"{1}"})
    assert (mine / "data.csv").read_text() == "keep" and also.is_dir()
    assert (tmp_path / name / "report.json").read_bytes() == b"{1}"


def test_a_live_writers_temporary_is_not_stale(tmp_path):
    out = tmp_path / "out"
    live = tmp_path / f".out.bayesarm-{os.getppid()}-abc.partial"  # its writer runs
    live.mkdir()
    write_results(out, {"report.json": b"{}"})
    assert live.is_dir()


def test_concurrent_writers_to_one_out_both_finish(tmp_path):
    out, errors = tmp_path / "out", []

    def writer(tag):
        try:
            for i in range(15):
                write_results(out, {"report.json": f"{tag}{i}".encode(), f"{tag}.png": b"x"})
        except BaseException as err:
            errors.append(err)

    threads = [threading.Thread(target=writer, args=(t,)) for t in "ab"]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    names = sorted(p.name for p in out.iterdir())
    assert names in ([MARKER, "a.png", "report.json"], [MARKER, "b.png", "report.json"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_results_killed_between_the_renames_come_back(tmp_path):
    out = tmp_path / "out"
    write_results(out, {"report.json": b"first"})
    holder = tmp_path / f".out.bayesarm-{_dead_pid()}-abc.partial"  # as the kill left it
    holder.mkdir()
    os.rename(out, holder / "out")
    with pytest.raises(TypeError):  # the next run fails: the earlier results are back
        write_results(out, {"report.json": "not bytes"})
    assert (out / "report.json").read_bytes() == b"first"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("where", [".", "..", "/"])
def test_the_current_folder_and_those_above_it_are_refused(tmp_path, monkeypatch, where):
    work = tmp_path / "work"
    work.mkdir()
    (work / "data.csv").write_text("keep")
    monkeypatch.chdir(work)
    with pytest.raises(DataError, match="the current folder or one above it"):
        write_results(where, {"report.json": b"{}"})
    assert os.listdir(work) == ["data.csv"]
