"""Result folders are written whole or not at all, and only over bayesarm's own results."""

import json
import os

import pytest

from bayesarm import DataError
from bayesarm.cli import main
from bayesarm.files import MARKER, check_output_folder, write_results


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
    leftover = tmp_path / ".out.abc123.partial"  # as a run killed mid-write leaves it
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
