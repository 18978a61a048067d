"""Durable file and folder writes, and removal restricted to folders radarviz wrote.

Atomic file write: the bytes go to a temp file in the same folder, which is fsync'ed, renamed over the
target with ``os.replace`` and followed by an fsync of the folder. A reader sees the old or the new
content, never a mix, and after a crash the rename is either durable or not there at all. Temp files
are named ``.<name>.<pid>.<thread>.tmp``; :func:`clean_stale_temps` removes the ones a killed process
left behind (only files of that pattern, only for a given target name).

Owned folders: every folder radarviz creates as an output (report folders, exports, training runs) holds
a marker file :data:`OWNED_MARKER`. :func:`remove_owned_tree` refuses to delete a folder without it, so
``--overwrite`` can never remove a folder someone else made.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from core.errors import DataError

__all__ = ["atomic_write", "atomic_path", "fsync_dir", "clean_stale_temps", "OWNED_MARKER",
           "mark_owned", "is_owned", "check_replaceable", "remove_owned_tree", "atomic_dir"]

OWNED_MARKER = ".radarviz-output"


def fsync_dir(folder: str | Path) -> None:
    """fsync a folder so a new or renamed entry in it is durable (a no-op where unsupported)."""
    try:
        fd = os.open(str(folder), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _temp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")


@contextlib.contextmanager
def atomic_path(path: str | Path, *, fsync: bool = True) -> Iterator[Path]:
    """Yield a temp path beside ``path``; when the block ends without error, the file written there
    is fsync'ed and renamed onto ``path`` (then the folder is fsync'ed). On error the temp is removed.

    For writers that need a path of their own (``torch.save``, ``np.save``, an encoder)::

        with atomic_path(ckpt) as tmp:
            torch.save(payload, tmp)

    ``fsync=False`` keeps the rename (never a torn file) but skips both fsyncs: only for bulk files (point
    files of an export) whose folder is committed later by a file written with ``fsync=True``.
    """
    path = Path(path)
    tmp = _temp_name(path)
    try:
        yield tmp
        if fsync:
            fd = os.open(str(tmp), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, path)
    except OSError as e:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise DataError(f"cannot write: {e.strerror or e}", path=path) from e
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if fsync:
        fsync_dir(path.parent)


def atomic_write(path: str | Path, data: bytes | str, *, fsync: bool = True) -> Path:
    """Replace ``path`` by ``data`` (str is UTF-8 encoded) durably; readers never see a torn file.

    ``fsync``: as in :func:`atomic_path`.

    Raises DataError naming ``path`` when it cannot be written (read-only folder, full disk, ...).
    """
    path = Path(path)
    payload = data.encode() if isinstance(data, str) else bytes(data)
    with atomic_path(path, fsync=fsync) as tmp:
        try:
            fd = os.open(str(tmp), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except OSError as e:
            raise DataError(f"cannot write: {e.strerror or e}", path=path) from e
        try:
            view = memoryview(payload)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)
    return path


def clean_stale_temps(path: str | Path) -> list[Path]:
    """Remove temp files that :func:`atomic_path` left for ``path`` when a process was killed.

    Only ``.<name>.<pid>.<thread>.tmp`` files whose pid is not a running process are removed.
    Returns the removed paths.
    """
    path = Path(path)
    removed: list[Path] = []
    if not path.parent.is_dir():
        return removed
    prefix = f".{path.name}."
    for p in path.parent.iterdir():
        name = p.name
        if not (name.startswith(prefix) and name.endswith(".tmp")) or not p.is_file():
            continue
        parts = name[len(prefix):-len(".tmp")].split(".")
        if len(parts) != 2 or not parts[0].isdigit():
            continue
        if _pid_alive(int(parts[0])) and int(parts[0]) != os.getpid():
            continue
        with contextlib.suppress(OSError):
            p.unlink()
            removed.append(p)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# ------------------------------------------------------------------------------------ owned folders

def mark_owned(folder: str | Path, kind: str) -> Path:
    """Write the marker that says radarviz made ``folder`` (``kind``: "report", "export", "run", ...)."""
    marker = Path(folder) / OWNED_MARKER
    atomic_write(marker, json.dumps({"format": "radarviz-output/1", "kind": kind}) + "\n")
    return marker


def is_owned(folder: str | Path) -> bool:
    """True when ``folder`` is a real folder (not a symlink) holding radarviz's marker file."""
    folder = Path(folder)
    return folder.is_dir() and not folder.is_symlink() and (folder / OWNED_MARKER).is_file()


def check_replaceable(out: str | Path, overwrite: bool) -> None:
    """Raise DataError unless ``out`` is absent, or ``overwrite`` is set and radarviz wrote ``out``.

    Called before any work starts, so a refused ``--overwrite`` touches nothing.
    """
    out = Path(out)
    if not (out.exists() or out.is_symlink()):
        return
    if not overwrite:
        raise DataError("exists (pass --overwrite to replace it)", path=out)
    if out.is_symlink() or not out.is_dir():
        raise DataError("exists and is not a folder radarviz wrote; not replacing it", path=out)
    if not is_owned(out):
        raise DataError(f"is not a folder radarviz wrote (no {OWNED_MARKER} marker); not replacing it",
                        path=out)


def remove_owned_tree(folder: str | Path) -> None:
    """Delete ``folder`` and everything in it, but only if radarviz wrote it (marker present)."""
    folder = Path(folder)
    if not is_owned(folder):
        raise DataError(f"is not a folder radarviz wrote (no {OWNED_MARKER} marker); not deleting it",
                        path=folder)
    shutil.rmtree(folder)


@contextlib.contextmanager
def atomic_dir(out: str | Path, overwrite: bool, kind: str = "report") -> Iterator[Path]:
    """Yield a fresh temp folder beside ``out``; on success it becomes ``out`` (marked as ours).

    ``out`` is checked with :func:`check_replaceable` before the block runs and again before it is
    replaced, so a folder radarviz did not write is never removed. On error the temp folder goes.
    """
    out = Path(out)
    check_replaceable(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}.{time.monotonic_ns() % 10**9}.tmpdir"
    tmp.mkdir()
    mark_owned(tmp, kind)
    try:
        yield tmp
        check_replaceable(out, overwrite)
        if out.exists():
            old = out.parent / f".{out.name}.{os.getpid()}.old"
            out.rename(old)
            tmp.rename(out)
            remove_owned_tree(old)
        else:
            tmp.rename(out)
        fsync_dir(out.parent)
    except BaseException:
        if is_owned(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
        raise
