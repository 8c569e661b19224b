"""Writing results: every file atomically, through one helper.

A file is written to a temporary sibling and renamed over its target, so a reader (or a resumed
run) sees the whole file or none, and a failure leaves no partial file behind.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["write_atomic", "write_outputs"]


def write_atomic(path: str | Path, content: bytes) -> Path:
    """Write ``content`` to ``path`` atomically (temporary sibling, then rename), with the
    permissions a plain write would give under the current umask."""
    path = Path(path)
    umask = os.umask(0)
    os.umask(umask)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(content)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_outputs(out_dir: str | Path, files: dict[str, bytes]) -> list[Path]:
    """Write ``{name: content}`` into ``out_dir`` (created if needed), each file atomically.

    Everything is rendered before this is called, so a failure in the numbers or the figures
    writes nothing.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [write_atomic(out / name, content) for name, content in files.items()]
