"""Reading a dataset's text files: UTF-8 (a byte-order mark accepted, anything else named), and
CSV tables with exactly the expected columns (and any of the optional ones, e.g. a ``session``
label), every error naming the file, row and column.

Tables are read column-wise, in chunks of rows: time linear in the rows and memory that of the
parsed arrays (10^6 rows of readings in seconds; ``benchmarks/bench_loading.py``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
from pathlib import Path

import numpy as np

from bayesarm.errors import DataError

__all__ = ["MAX_FIELD_CHARS", "MAX_FILE_BYTES", "Table", "read_csv", "read_text"]

#: Rows parsed at a time: bounds the memory of the text rows held before they are arrays.
_CHUNK = 1 << 16
#: The largest file read (bytes): a dataset's CSV of 10^7 rows of readings is ~0.6 GB.
MAX_FILE_BYTES = 1 << 30
#: The longest CSV field (characters; Python's csv module's limit): a number needs ~25.
MAX_FIELD_CHARS = csv.field_size_limit()


def _check_size(path: Path) -> None:
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise DataError(
            f"{path}: {size / 2**20:.0f} MiB, more than the {MAX_FILE_BYTES / 2**20:.0f} MiB "
            "bayesarm reads from one file"
        )


def read_text(path: Path) -> str:
    """A text file's contents: UTF-8, with or without the byte-order mark spreadsheet programs
    write; anything else is a DataError naming the file and the first bad byte."""
    _check_size(path)
    raw = path.read_bytes()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        bad = raw[err.start : err.start + 4]
        raise DataError(
            f"{path}: not UTF-8 text (byte {err.start}: {bad!r}); save it as UTF-8"
        ) from None


@dataclasses.dataclass(frozen=True)
class Table:
    """A CSV file's data rows as columns: ``columns[name]`` an int64, float64 or (a label
    column) str array, and ``rows`` the row number in the file of each (the header is row 1;
    blank rows skipped). An optional column the file does not have is not in ``columns``."""

    path: Path
    columns: dict[str, np.ndarray]
    rows: np.ndarray

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def stack(self, names: list[str]) -> np.ndarray:
        """The named columns side by side, shape (rows, len(names))."""
        return np.stack([self.columns[n] for n in names], axis=1).astype(float)

    def at(self, index: int, column: str | None = None) -> str:
        """``"file, row R[, column C]"`` of data row ``index``: the start of an error message."""
        where = f"{self.path}, row {int(self.rows[index])}"
        return where if column is None else f"{where}, column {column}"


def _cell(path, lineno, col, text, is_int):
    """One cell's number, parsed by Python's rules; anything else a DataError naming it."""
    text = text.strip()
    try:
        value = int(text) if is_int else float(text)
    except ValueError:
        kind = "an integer" if is_int else "a number"
        raise DataError(f"{path}, row {lineno}, column {col}: {text!r} is not {kind}") from None
    if is_int and not -(2**63) <= value < 2**63:
        raise DataError(f"{path}, row {lineno}, column {col}: {text} is too large")
    if not np.isfinite(value):
        raise DataError(f"{path}, row {lineno}, column {col}: {text} is not finite")
    return value


def _labels(path, lines, col, cells) -> np.ndarray:
    """A label column's cells, stripped; an empty one a DataError naming it."""
    values = np.array([c.strip() for c in cells], dtype=str)
    empty = np.flatnonzero(values == "")
    if empty.size:
        raise DataError(f"{path}, row {lines[empty[0]]}, column {col}: empty (expected a label)")
    return values


def _parse(path, lines, chunk, columns, int_columns, text_columns=frozenset()):
    """One chunk of text rows (all of the right width) as arrays, column by column: numpy's
    parser first, and cell by cell (naming the first bad one) where it fails."""
    out = []
    for col, cells in zip(columns, zip(*chunk, strict=True), strict=True):
        if col in text_columns:
            out.append(_labels(path, lines, col, cells))
            continue
        dtype = np.int64 if col in int_columns else np.float64
        try:
            values = np.array(cells, dtype=dtype)
            ok = dtype is np.int64 or np.isfinite(values).all()
        except (ValueError, OverflowError):
            ok = False
        if not ok:
            values = np.array(
                [
                    _cell(path, n, col, t, dtype is np.int64)
                    for n, t in zip(lines, cells, strict=True)
                ],
                dtype=dtype,
            )
        out.append(values)
    return out


def _data_rows(reader, path: Path, columns: list[str], int_columns: set[str], text_columns):
    """The parsed chunks of a reader past the header, and the row number of each row."""
    width = len(columns)
    parts: list[list[np.ndarray]] = []
    numbers: list[np.ndarray] = []
    chunk: list[list[str]] = []
    lines: list[int] = []
    for lineno, raw in enumerate(reader, start=2):
        if len(raw) != width or not raw[0].strip():
            if not "".join(raw).strip():
                continue  # a blank row
            if len(raw) != width:
                raise DataError(f"{path}, row {lineno}: {len(raw)} values, expected {width}")
        chunk.append(raw)
        lines.append(lineno)
        if len(chunk) == _CHUNK:
            parts.append(_parse(path, lines, chunk, columns, int_columns, text_columns))
            numbers.append(np.asarray(lines, dtype=np.int64))
            chunk, lines = [], []
    if chunk:
        parts.append(_parse(path, lines, chunk, columns, int_columns, text_columns))
        numbers.append(np.asarray(lines, dtype=np.int64))
    return parts, numbers


def read_csv(
    path: Path,
    columns: list[str],
    int_columns: set[str],
    *,
    aliases: dict | None = None,
    labels: tuple[str, ...] = (),
) -> Table:
    """The data rows of a CSV file with exactly these columns, numbers parsed, errors with
    row/column.

    With ``aliases`` ({column: other name}), a header naming the columns so (e.g. readings by
    joint name rather than q1..qn) is accepted too; the columns are keyed by ``columns``.
    ``labels``: optional columns of text labels (e.g. ``session``), anywhere in the header.
    """
    named = [(aliases or {}).get(c, c) for c in columns]
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    _check_size(path)
    # Decoded as it is read (no second copy of the text); on a bad byte, read_text names it.
    reader = None
    try:
        with io.TextIOWrapper(io.BytesIO(path.read_bytes()), "utf-8-sig", newline="") as fh:
            reader = csv.reader(fh)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise DataError(
                    f"{path}: file is empty; expected header {','.join(columns)}"
                ) from None
            present = [h for h in header if h in labels]
            required = [h for h in header if h not in labels]
            if (required != columns and required != named) or len(set(present)) < len(present):
                expected = ",".join(columns)
                if named != columns:
                    expected += f" or {','.join(named)}"
                if labels:
                    expected += f" (and optionally {', '.join(labels)}, once)"
                raise DataError(f"{path}: header is {','.join(header)}; expected {expected}")
            source = columns if required == columns else named
            order = [h if h in labels else columns[source.index(h)] for h in header]
            parts, numbers = _data_rows(reader, path, order, int_columns, set(labels))
    except UnicodeDecodeError:
        read_text(path)
        raise
    except csv.Error as err:  # a field beyond MAX_FIELD_CHARS, a NUL byte, a stray quote
        row = "" if reader is None else f", row {reader.line_num}"
        raise DataError(
            f"{path}{row}: not a CSV table of numbers ({err}; a field holds at most "
            f"{MAX_FIELD_CHARS} characters)"
        ) from None
    if not parts:
        raise DataError(f"{path}: no data rows")
    arrays = {c: np.concatenate([p[i] for p in parts]) for i, c in enumerate(order)}
    return Table(path, arrays, np.concatenate(numbers))
