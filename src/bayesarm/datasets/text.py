"""Reading a dataset's text files: UTF-8 (a byte-order mark accepted, anything else named), and
CSV tables with exactly the expected columns, every error naming the file, row and column."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from bayesarm.errors import DataError

__all__ = ["read_csv", "read_text"]


def read_text(path: Path) -> str:
    """A text file's contents: UTF-8, with or without the byte-order mark spreadsheet programs
    write; anything else is a DataError naming the file and the first bad byte."""
    raw = path.read_bytes()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        bad = raw[err.start : err.start + 4]
        raise DataError(
            f"{path}: not UTF-8 text (byte {err.start}: {bad!r}); save it as UTF-8"
        ) from None


def read_csv(
    path: Path, columns: list[str], int_columns: set[str], *, aliases: dict | None = None
) -> list[dict]:
    """Rows of a CSV file with exactly these columns, numbers parsed, errors with row/column.

    With ``aliases`` ({column: other name}), a header naming the columns so (e.g. readings by
    joint name rather than q1..qn) is accepted too; the rows are keyed by ``columns``.
    """
    named = [(aliases or {}).get(c, c) for c in columns]
    if not path.is_file():
        raise DataError(f"{path}: file not found")
    with io.StringIO(read_text(path), newline="") as fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise DataError(f"{path}: file is empty; expected header {','.join(columns)}") from None
        if header != columns and header != named:
            expected = ",".join(columns) + ("" if named == columns else f" or {','.join(named)}")
            raise DataError(f"{path}: header is {','.join(header)}; expected {expected}")
        rows = []
        for lineno, raw in enumerate(reader, start=2):
            if not raw or all(not c.strip() for c in raw):
                continue
            if len(raw) != len(columns):
                raise DataError(f"{path}, row {lineno}: {len(raw)} values, expected {len(columns)}")
            row = {}
            for col, text in zip(columns, raw, strict=True):
                text = text.strip()
                try:
                    value = int(text) if col in int_columns else float(text)
                except ValueError:
                    kind = "an integer" if col in int_columns else "a number"
                    raise DataError(
                        f"{path}, row {lineno}, column {col}: {text!r} is not {kind}"
                    ) from None
                if not math.isfinite(value):
                    raise DataError(f"{path}, row {lineno}, column {col}: {text} is not finite")
                row[col] = value
            rows.append(row)
    if not rows:
        raise DataError(f"{path}: no data rows")
    return rows
