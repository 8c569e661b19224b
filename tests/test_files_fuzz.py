"""``--out`` fuzzed (issue 27 items 1 and 4's "a fuzz test of your own"): in a folder of a user's
files, folders, links (to folders, dangling, looping) and earlier result sets, a result set
written to a random path (made of those names, ``..``, ``.``, glob characters, spaces, line
breaks, NUL, very long names, trailing slashes) is either written whole where the path leads or
refused with a DataError; no file, folder or link of the user's is ever changed or deleted, and
nothing else is left behind (no temporary).

Seeded (the same paths on every run): 400 in the default tier, 3600 more in the slow tier.
"""

from __future__ import annotations

import json
import os
import random
from pathlib import Path

import pytest

from bayesarm.errors import DataError
from bayesarm.files import MARKER, check_output_folder, write_results

RESULTS = {"report.json": b"{}\n", "summary.txt": b"fit\n"}
#: Path components: the user's entries (made by _garden), earlier result sets, and odd names.
PARTS = (
    *("notes", "notes/draft.txt", "data", "data/run1", "file.txt", "exe"),
    *("to_data", "to_results", "dangling", "loop", "results", "results/report.json"),
    *("..", ".", "new", "*", "?", "[ab]", "a b", "tab\there", "line\nbreak", "\u00e9t\u00e9"),
    *(".hidden", "-dash", "~", "x" * 300, "nul\x00", ".results.bayesarm-1-ab.partial"),
)


def _garden(root: Path) -> None:
    """The user's tree, and one earlier result set (``results``)."""
    (root / "notes").mkdir()
    (root / "notes" / "draft.txt").write_text("mine")
    (root / "data" / "run1").mkdir(parents=True)
    (root / "data" / "run1" / "points.csv").write_text("point,x\n1,0\n")
    (root / "file.txt").write_text("a file")
    (root / "exe").write_text("#!/bin/sh\n")
    (root / "exe").chmod(0o755)
    (root / "to_data").symlink_to("data")
    (root / "dangling").symlink_to("nowhere/at/all")
    (root / "loop").symlink_to("loop")
    write_results(root / "results", RESULTS)
    (root / "to_results").symlink_to("results")


def _snapshot(root: Path) -> dict:
    """Every entry under ``root`` that bayesarm did not write: its kind and content (links
    not followed). Result sets (folders with a marker) are left out: bayesarm may replace them."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        here = Path(dirpath)
        if (here / MARKER).is_file():
            dirnames[:] = []
            continue
        for name in dirnames + filenames:
            path = here / name
            key = str(path.relative_to(root))
            if path.is_symlink():
                out[key] = ("link", os.readlink(path))
            elif path.is_dir():
                out[key] = ("folder", None)
            else:
                out[key] = ("file", path.read_bytes(), path.stat().st_mode)
    return out


def _random_out(rng: random.Random) -> str:
    parts = [rng.choice(PARTS) for _ in range(rng.choice((1, 1, 2, 3)))]
    return "/".join(parts) + ("/" if rng.random() < 0.1 else "")


def _check(seed: int, root: Path) -> None:
    rng = random.Random(seed)
    out = _random_out(rng)
    before = _snapshot(root)
    try:
        check_output_folder(out)
        written = write_results(out, RESULTS)
    except DataError as error:
        assert "\n" not in str(error).replace(out, ""), f"{out!r}: {error}"
        written = None
    after = _snapshot(root)
    changed = {k for k in before if after.get(k) != before[k]}
    assert not changed, f"--out {out!r} changed the user's {sorted(changed)}"
    leftovers = [p for p in root.rglob("*.partial") if "bayesarm-1-ab" not in p.name]
    assert not leftovers, f"--out {out!r} left {leftovers}"
    if written is not None:
        folder = written[0].parent
        assert json.loads((folder / MARKER).read_text())["files"] == sorted(RESULTS)
        assert {p.name for p in folder.iterdir()} == {*RESULTS, MARKER}


def _run(seeds, tmp_path, monkeypatch):
    for seed in seeds:
        root = tmp_path / f"case{seed}"
        root.mkdir()
        _garden(root)
        monkeypatch.chdir(root)
        _check(seed, root)


@pytest.mark.parametrize("block", range(4))
def test_out_never_touches_a_users_entry(tmp_path, monkeypatch, block):
    _run(range(100 * block, 100 * (block + 1)), tmp_path, monkeypatch)


@pytest.mark.slow
@pytest.mark.parametrize("block", range(4, 40))
def test_out_never_touches_a_users_entry_more_paths(tmp_path, monkeypatch, block):
    _run(range(100 * block, 100 * (block + 1)), tmp_path, monkeypatch)
