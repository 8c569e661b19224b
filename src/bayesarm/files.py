"""Writing results: every file atomically, and a command's results as one whole folder.

- :func:`write_atomic`: one file, written to a temporary sibling and renamed over its target, so a
  reader (or a resumed run) sees the whole file or none.
- :func:`write_results`: a command's whole result set (``--out DIR``). Every file is written into
  a temporary sibling folder, which then replaces ``DIR``: a failure (a full disk, a kill) leaves
  the earlier ``DIR`` as it was and no temporary behind (a killed run's leftovers are removed by
  the next run), and an earlier result set is replaced whole, never mixed with the new one. A
  folder is only replaced when bayesarm wrote it (it holds the marker file :data:`MARKER`) or when
  it is empty; :func:`check_output_folder` refuses anything else before any fit starts.
- :func:`write_files`: files added to a folder that may hold others (``bayesarm init``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from bayesarm.errors import DataError

__all__ = ["MARKER", "check_output_folder", "write_atomic", "write_files", "write_results"]

#: The file that marks a folder as a bayesarm result set (its list of files).
MARKER = ".bayesarm-results.json"
#: Entries of a result folder that a run keeps (validate's resumable NUTS task files).
RESUMABLE = ("tasks",)


def _umask() -> int:
    """The process's umask (reading it means setting it: set it back at once)."""
    umask = os.umask(0)
    os.umask(umask)
    return umask


def write_atomic(path: str | Path, content: bytes) -> Path:
    """Write ``content`` to ``path`` atomically (temporary sibling, then rename), with the
    permissions a plain write would give under the current umask."""
    path = Path(path)
    umask = _umask()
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


def write_files(folder: str | Path, files: dict[str, bytes]) -> list[Path]:
    """Add ``{name: content}`` to ``folder`` (created if needed), each file atomically."""
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    return [write_atomic(out / name, content) for name, content in files.items()]


def _is_resumable(entry: Path) -> bool:
    return entry.name in RESUMABLE and entry.is_dir() and (entry / "run.json").is_file()


def check_output_folder(out_dir) -> Path:
    """The result folder ``out_dir`` as a Path, or a DataError saying why it cannot be one: an
    empty name, a file, or a folder holding files bayesarm did not write. Call it before the fit.
    """
    if out_dir is None or not str(out_dir).strip():
        raise DataError("--out: an output folder is needed (got an empty name)")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DataError(f"--out {out}: is a file, not a folder")
    if out.is_dir():
        entries = list(out.iterdir())
        ours = (out / MARKER).is_file() or all(_is_resumable(e) for e in entries)
        if entries and not ours:
            shown = ", ".join(sorted(e.name for e in entries)[:3])
            raise DataError(
                f"--out {out}: holds files bayesarm did not write ({shown}"
                f"{', ...' if len(entries) > 3 else ''}); results replace their folder whole, "
                "so choose a new or empty folder"
            )
    parent = out.resolve().parent
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise DataError(f"--out {out}: cannot write in {parent}")
    return out


def write_results(out_dir, files: dict[str, bytes]) -> list[Path]:
    """Write a command's result set ``{name: content}`` as the folder ``out_dir``, whole (see
    the module's description); validate's resumable ``tasks`` folder is carried over.

    Returns the paths of the files written, in the order given.
    """
    out = check_output_folder(out_dir)
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    for stale in parent.glob(f".{out.name}.*.partial"):  # left by a killed run
        shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=parent))
    moved: list[str] = []
    previous = None  # where the earlier result set waits while the new one moves in
    try:
        os.chmod(tmp, 0o777 & ~_umask())
        for name, content in files.items():
            (tmp / name).write_bytes(content)
        (tmp / MARKER).write_text(json.dumps({"files": sorted(files)}, indent=2) + "\n")
        for name in RESUMABLE:
            if (out / name).exists():
                os.rename(out / name, tmp / name)
                moved.append(name)
        if out.exists():
            holder = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=parent))
            previous = holder / out.name
            os.rename(out, previous)  # the earlier set leaves in one step ...
            os.rename(tmp, out)  # ... and the new one arrives in one step
            shutil.rmtree(holder, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        if previous is not None and previous.exists() and not out.exists():
            os.rename(previous, out)  # the earlier set comes back
            shutil.rmtree(previous.parent, ignore_errors=True)
        for name in moved:  # and so does the resumable state
            if (tmp / name).exists() and out.is_dir() and not (out / name).exists():
                os.rename(tmp / name, out / name)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / name for name in files]
