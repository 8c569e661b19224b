"""Writing results: every file atomically, and a command's results as one whole folder.

- :func:`write_atomic`: one file, written to a temporary sibling and renamed over its target, so a
  reader (or a resumed run) sees the whole file or none.
- :func:`write_results`: a command's whole result set (``--out DIR``). Every file is written into
  a temporary sibling folder, which then replaces ``DIR``: a failure (a full disk, a kill) leaves
  the earlier ``DIR`` as it was, and an earlier result set is replaced whole, never mixed with
  the new one. The contract: bayesarm deletes only what it wrote. A folder is replaced only when
  it is empty or holds nothing but the files its marker (:data:`MARKER`) lists as bayesarm's
  (and validate's resumable ``tasks``); :func:`check_output_folder` refuses anything else
  before any fit starts, naming the entry. Temporaries are named
  ``.DIR.bayesarm-PID-XXXX.partial`` (PID: the writing process) and are cleared only when that
  process is gone; one a run killed between its two renames still holds the earlier results,
  which the next run puts back before anything else. Writers to one parent folder are
  serialised by a lock on it (``flock``), so two runs on one ``--out`` both finish, the later
  one's results in place.
- :func:`write_files`: files added to a folder that may hold others (``bayesarm init``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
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


def _recorded(out: Path) -> set[str] | None:
    """The entries the marker of ``out`` says bayesarm wrote, or None where there is no
    readable marker."""
    try:
        files = json.loads((out / MARKER).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    return {*files, MARKER}


def _foreign(out: Path) -> list[str]:
    """Entries of an existing folder ``out`` that bayesarm did not write (sorted)."""
    recorded = _recorded(out) or set()
    return sorted(e.name for e in out.iterdir() if e.name not in recorded and not _is_resumable(e))


def check_output_folder(out_dir) -> Path:
    """The result folder ``out_dir`` as a Path, or a DataError saying why it cannot be one: an
    empty name, the current folder or one above it, a file (or a path through one), or a
    folder holding anything bayesarm did not write (named). A symbolic link is followed: the
    results replace the folder it points to and the link stays. Call it before the fit.
    """
    out = _check_path(out_dir)
    if out.is_dir():
        foreign = _foreign(out)
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            which = "which bayesarm did not write" if len(foreign) == 1 else "not bayesarm's"
            raise DataError(
                f"--out {out}: holds {shown}, {which}: results replace their folder whole, so "
                "choose another --out or move it"
            )
    return out


def _check_path(out_dir) -> Path:
    """What :func:`check_output_folder` checks of the name alone (not the folder's entries)."""
    if out_dir is None or not str(out_dir).strip():
        raise DataError("--out: an output folder is needed (got an empty name)")
    if "\x00" in str(out_dir):
        raise DataError("--out: a folder's name cannot hold a NUL character")
    out = Path(os.path.normpath(out_dir))  # "a/b/.." is "a": a rename cannot target "b/.."
    try:
        if out.is_symlink():  # results go where the link points; the user's link stays
            out = out.resolve()
        resolved = out.resolve()
    except (OSError, RuntimeError) as err:  # a loop of links (RuntimeError up to Python 3.12)
        raise DataError(f"--out {out_dir}: cannot be followed ({err})") from None
    above = next((p for p in resolved.parents if p.exists()), None)
    if above is not None and not above.is_dir():
        raise DataError(f"--out {out_dir}: {above} is a file, not a folder")
    longest = _name_max(above) - TEMPORARY_EXTRA
    too_long = [p for p in resolved.parts[1:-1] if len(os.fsencode(p)) > longest + TEMPORARY_EXTRA]
    if too_long or len(os.fsencode(resolved.name)) > longest:
        raise DataError(
            f"--out {out_dir}: a folder name is too long for the file system (at most {longest} "
            "bytes for the results' folder, whose temporary sibling is longer)"
        )
    if resolved == Path(resolved.anchor) or Path.cwd().resolve().is_relative_to(resolved):
        raise DataError(
            f"--out {out_dir}: is the current folder or one above it, which results would "
            "replace; name a folder for them, e.g. --out results"
        )
    if out.exists() and not out.is_dir():
        raise DataError(f"--out {out}: is a file, not a folder")
    parent = resolved.parent
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise DataError(f"--out {out}: cannot write in {parent}")
    return out


#: Bytes a temporary's name adds to its folder's: ``.`` NAME ``.bayesarm-PID-XXXXXXXX.partial``.
TEMPORARY_EXTRA = len("..bayesarm-4194304-xxxxxxxx.partial")


def _name_max(folder: Path | None) -> int:
    """The longest file name (bytes) the file system of ``folder`` takes (255 if unknown)."""
    try:
        return os.pathconf(folder or "/", "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _partial_pattern(name: str) -> re.Pattern:
    return re.compile(rf"\.{re.escape(name)}\.bayesarm-(\d+)-[A-Za-z0-9_]+\.partial")


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _clear_stale(out: Path, parent: Path) -> None:
    """Temporaries of ``out`` whose writer is gone: an earlier result set one of them holds
    (a run killed between its two renames) goes back to ``out`` if ``out`` is missing; then
    they are removed. Nothing but bayesarm's own names is touched."""
    pattern = _partial_pattern(out.name)
    for entry in sorted(parent.iterdir()):
        match = pattern.fullmatch(entry.name)
        if not match or not entry.is_dir() or _alive(int(match.group(1))):
            continue
        held = entry / out.name
        if not out.exists() and held.is_dir() and (held / MARKER).is_file():
            os.rename(held, out)
        shutil.rmtree(entry, ignore_errors=True)


@contextlib.contextmanager
def _locked(folder: Path):
    """An exclusive lock on ``folder`` (``flock`` on the folder itself: no file is created),
    held while a result set moves in."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _temporary(out: Path, parent: Path) -> Path:
    prefix = f".{out.name}.bayesarm-{os.getpid()}-"
    return Path(tempfile.mkdtemp(prefix=prefix, suffix=".partial", dir=parent))


def write_results(out_dir, files: dict[str, bytes], swap=contextlib.nullcontext) -> list[Path]:
    """Write a command's result set ``{name: content}`` as the folder ``out_dir``, whole (see
    the module's description); validate's resumable ``tasks`` folder is carried over. ``swap``
    (a context manager factory) is entered around the renames that put the set in place and
    left once it is there: the CLI's holds signals back over them (:mod:`bayesarm.cli.signals`).

    Returns the paths of the files written, in the order given.
    """
    out = _check_path(out_dir)
    parent = out.resolve().parent
    parent.mkdir(parents=True, exist_ok=True)
    with _locked(parent):  # what the folder holds, read while no other writer moves it
        _clear_stale(out, parent)
        out = check_output_folder(out_dir)
        return _swap_in(out, parent, files, swap)


def _swap_in(out: Path, parent: Path, files: dict[str, bytes], swap) -> list[Path]:
    tmp = _temporary(out, parent)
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
        holder = _temporary(out, parent) if out.exists() else None
        with swap():
            if holder is not None:
                previous = holder / out.name
                os.rename(out, previous)  # the earlier set leaves in one step ...
            os.rename(tmp, out)  # ... and the new one arrives in one step
        if holder is not None:
            shutil.rmtree(holder, ignore_errors=True)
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
