"""Issue 15's promise, fuzzed: the bundled datasets corrupted in the issue's classes (TOML values of
the wrong type or range, keys dropped, CSV cells, rows and encodings) are either still a dataset
or refused with one line naming the file; never a traceback, never anything written.

Hypothesis draws the corruptions (derandomized: the same cases on every run, so CI is
reproducible; ``--hypothesis-seed`` and a local profile can widen it).
"""

from __future__ import annotations

import contextlib
import copy
import csv
import io
import math
import shutil
import tomllib
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bayesarm import DataError, Dataset, load_dataset
from bayesarm.cli import main
from bayesarm.datasets import BUNDLED

NAMES = ("paper", "six-dof-tracker", "six-dof-mixed", "ur5e-tracker")


def _settings(max_examples: int):
    return settings(
        max_examples=max_examples,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


def _paths(value, path=()):
    """Every key path of a parsed TOML document: tables, lists, their items (two per list)."""
    if path:
        yield path
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, (*path, key))
    elif isinstance(value, list):
        for i, item in enumerate(value[:2]):
            yield from _paths(item, (*path, i))


SPECS = {name: tomllib.loads((BUNDLED[name] / "dataset.toml").read_text()) for name in NAMES}
PATHS = {name: sorted(_paths(spec), key=str) for name, spec in SPECS.items()}
CSVS = {name: sorted(p.name for p in BUNDLED[name].glob("*.csv")) for name in NAMES}

#: Values of every TOML type, and of the ranges the fields refuse.
VALUES = st.one_of(
    st.integers(-(2**63), 2**63 - 1),
    st.sampled_from([0, -1, 1, 2, 1e300, -1e-300, math.nan, math.inf, -math.inf, 0.0, 1.0, 90.0]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.sampled_from(["", "m", "mm", "deg", "rad", "auto", "nonexistent.csv", "../dataset.toml"]),
    st.text(max_size=8),
    st.lists(st.integers(-3, 30), max_size=4),
    st.lists(st.text(max_size=4), max_size=3),
    st.dictionaries(st.sampled_from(["a", "file", "alpha"]), st.integers(), max_size=2),
)
CELLS = st.one_of(
    st.sampled_from(["", " ", "x", "nan", "inf", "-inf", "1e400", "0x10", "1,2", '"', "1e-400"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(2**70), 2**70).map(str),
    st.text(max_size=6),
)


def _set(spec: dict, path: tuple, value) -> None:
    for key in path[:-1]:
        spec = spec[key]
    if value is _DROP:
        del spec[path[-1]]
    else:
        spec[path[-1]] = value


_DROP = object()


@st.composite
def corruptions(draw, name: str):
    """``(file, bytes)``: one file of the dataset rewritten in one of the issue's classes."""
    kind = draw(st.sampled_from(["value", "drop", "cell", "row", "encoding"]))
    if kind in ("value", "drop"):
        spec = copy.deepcopy(SPECS[name])
        path = draw(st.sampled_from(PATHS[name]))
        _set(spec, path, _DROP if kind == "drop" else draw(VALUES))
        try:
            return "dataset.toml", tomli_w.dumps(spec).encode()
        except (TypeError, ValueError):  # NaN keys and the like: TOML cannot hold them
            return "dataset.toml", b"name = 5\n"
    file = draw(st.sampled_from(CSVS[name]))
    rows = list(csv.reader(io.StringIO((BUNDLED[name] / file).read_text())))
    i = draw(st.integers(0, len(rows) - 1))
    if kind == "cell":
        j = draw(st.integers(0, len(rows[i]) - 1))
        rows[i][j] = draw(CELLS)
    elif kind == "row":
        action = draw(st.sampled_from(["drop", "duplicate", "extra cell", "short", "keep few"]))
        if action == "drop":
            del rows[i]
        elif action == "duplicate":
            rows.insert(i, list(rows[i]))
        elif action == "extra cell":
            rows[i].append("1")
        elif action == "short":
            rows[i] = rows[i][:-1]
        else:
            rows = rows[: draw(st.integers(0, 4))]
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerows(rows)
    text = out.getvalue()
    if kind == "encoding":
        how = draw(st.sampled_from(["latin-1", "bom", "nul", "utf-16"]))
        if how == "latin-1":
            return file, text.replace(",", ",\u00b0", 1).encode("latin-1")
        if how == "bom":
            return file, b"\xef\xbb\xbf" + text.encode()
        if how == "nul":
            return file, text.encode().replace(b",", b",\x00", 1)
        return file, text.encode("utf-16")
    return file, text.encode()


def _corrupted(tmp_path: Path, name: str, file: str, body: bytes) -> Path:
    folder = tmp_path / "ds"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(BUNDLED[name], folder)
    (folder / file).write_bytes(body)
    return folder


def _assert_promise(folder: Path, err: DataError) -> None:
    message = str(err)
    assert "\n" not in message, message
    assert str(folder) in message, f"the message names no file of the dataset: {message}"


@pytest.mark.slow_for("ur5e-tracker")  # ~20 s
@pytest.mark.parametrize("name", NAMES)
def test_a_corrupted_dataset_loads_or_is_refused_in_one_line(tmp_path, name):
    @_settings(60)
    @given(change=corruptions(name))
    def check(change):
        folder = _corrupted(tmp_path, name, *change)
        try:
            dataset = load_dataset(folder)
        except DataError as err:
            _assert_promise(folder, err)
        else:
            assert isinstance(dataset, Dataset)

    check()


@pytest.mark.slow_for("six-dof-tracker")
@pytest.mark.parametrize("name", ["paper", "six-dof-tracker"])
def test_the_cli_refuses_a_corrupted_dataset_with_one_line_and_writes_nothing(tmp_path, name):
    @_settings(12)
    @given(change=corruptions(name))
    def check(change):
        folder = _corrupted(tmp_path, name, *change)
        out = tmp_path / "out"
        if out.exists():
            shutil.rmtree(out)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["identify", str(folder), "--out", str(out)])
        text = err.getvalue()
        assert "Traceback" not in text
        if code == 0:
            assert (out / "identify.json").is_file()
        else:
            assert code == 2, text
            assert text.count("\n") == 1 and text.startswith("bayesarm: error: "), text
            assert str(folder) in text, text
            assert not out.exists() and not list(tmp_path.glob(".out*"))

    check()
