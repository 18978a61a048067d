"""Durable file and folder writes, and removal restricted to folders radarviz wrote.

Atomic file write: the bytes go to a temp file in the same folder, which is fsync'ed, renamed over the
target with ``os.replace`` and followed by an fsync of the folder. A reader sees the old or the new
content, never a mix, and after a crash the rename is either durable or not there at all. Temp files
are named ``.<name>.<pid>.<thread>.tmp``; :func:`clean_stale_temps` removes the ones a killed process
left behind (only files of that pattern, only for a given target name).

Owned folders: every folder radarviz creates as an output (report folders, exports, training runs) holds
a marker file :data:`OWNED_MARKER` naming its kind. :func:`remove_owned_tree` and :func:`check_replaceable`
refuse a folder without it, a folder of another kind (a report replaces only a report), and a training
run (kind ``run``) for every other command, so ``--overwrite`` can never remove a folder someone else
made, nor checkpoints. File outputs follow the same rule through :func:`check_file_replaceable`.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from core.errors import DataError

__all__ = ["atomic_write", "atomic_path", "fsync_dir", "clean_stale_temps", "OWNED_MARKER",
           "check_output_place", "make_folders", "remove_created", "mark_owned", "is_owned", "owned_kind", "RUN_KIND", "check_replaceable", "check_file_replaceable",
           "json_format_of", "remove_owned_tree", "atomic_dir"]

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


# ------------------------------------------------------------------------------------ output places

def check_output_place(out: str | Path) -> None:
    """DataError (one line naming ``out``) unless ``out`` can be created: its nearest existing ancestor
    is a folder this process may write in (a read-only file system, a file in the way and missing
    permissions are found here, before any work starts; a full disk only when the write fails)."""
    out = Path(out)
    folder = out.parent
    while not (folder.exists() or folder.is_symlink()) and folder.parent != folder:
        folder = folder.parent
    if not folder.is_dir():
        raise DataError(f"cannot be created: {folder} is not a folder", path=out)
    if not os.access(str(folder), os.W_OK | os.X_OK):
        try:
            ro = bool(os.statvfs(str(folder)).f_flag & os.ST_RDONLY)
        except OSError:
            ro = False
        why = "is on a read-only file system" if ro else "is not writable"
        raise DataError(f"cannot be created: the folder {folder} {why}", path=out)


def make_folders(folder: str | Path) -> list[Path]:
    """``mkdir -p folder``; returns the folders it created (outermost first) for
    :func:`remove_created` to take back. DataError naming ``folder`` when one cannot be made."""
    folder = Path(folder)
    missing: list[Path] = []
    p = folder
    while not (p.exists() or p.is_symlink()) and p.parent != p:
        missing.append(p)
        p = p.parent
    missing.reverse()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        remove_created(missing)
        raise DataError(f"cannot create the folder: {e.strerror or e}", path=folder) from None
    return missing


def remove_created(created: list[Path]) -> None:
    """Remove folders :func:`make_folders` created (innermost first), with what this process wrote in
    them; a folder that was there before is never in the list."""
    for p in reversed(created):
        shutil.rmtree(p, ignore_errors=True)


# ------------------------------------------------------------------------------------ owned folders

#: The marker kind of a training run folder (core.train): no other command ever removes or replaces one.
RUN_KIND = "run"


def mark_owned(folder: str | Path, kind: str) -> Path:
    """Write the marker that says radarviz made ``folder`` (``kind``: "report", "export", "run", ...)."""
    marker = Path(folder) / OWNED_MARKER
    atomic_write(marker, json.dumps({"format": "radarviz-output/1", "kind": kind}) + "\n")
    return marker


def is_owned(folder: str | Path) -> bool:
    """True when ``folder`` is a real folder (not a symlink) holding radarviz's marker file."""
    folder = Path(folder)
    marker = folder / OWNED_MARKER
    return folder.is_dir() and not folder.is_symlink() and marker.is_file() and not marker.is_symlink()


def owned_kind(folder: str | Path) -> str | None:
    """The marker's kind of a folder radarviz wrote ("" when the marker names none or does not parse);
    None when ``folder`` is not one (:func:`is_owned`)."""
    folder = Path(folder)
    if not is_owned(folder):
        return None
    from core.parsers import loads_json

    try:
        doc = loads_json((folder / OWNED_MARKER).read_bytes()[:4096], folder / OWNED_MARKER)
    except (OSError, DataError):
        return ""
    kind = doc.get("kind") if isinstance(doc, dict) else None
    return kind if isinstance(kind, str) else ""


def _kind_refusal(folder: Path, kind: str | None, verb: str) -> DataError | None:
    """Why ``folder`` must not be replaced / removed by an output of ``kind`` (None: it may be)."""
    if not is_owned(folder):
        return DataError(f"is not a folder radarviz wrote (no {OWNED_MARKER} marker); not {verb} it", path=folder)
    have = owned_kind(folder)
    if have == RUN_KIND and kind != RUN_KIND:
        return DataError(f"is a training run radarviz wrote (checkpoints); no other command may {verb[:-3]}e it",
                         path=folder)
    if kind is not None and have != kind:
        what = f"a {have} folder" if have else "a folder of an unknown kind"
        return DataError(f"is {what} radarviz wrote, not a {kind} folder; not {verb} it", path=folder)
    return None


def check_replaceable(out: str | Path, overwrite: bool, kind: str | None = None) -> None:
    """Raise DataError unless ``out`` is absent, or ``overwrite`` is set and radarviz wrote ``out`` as an
    output of the same ``kind`` (the marker's; None: any kind but a training run). A training run
    folder is never replaced by another command.

    Called before any work starts, so a refused ``--overwrite`` touches nothing.
    """
    out = Path(out)
    if not (out.exists() or out.is_symlink()):
        check_output_place(out)
        return
    if not overwrite:
        raise DataError("exists (pass --overwrite to replace it)", path=out)
    check_output_place(out)
    if out.is_symlink() or not out.is_dir():
        raise DataError("exists and is not a folder radarviz wrote; not replacing it", path=out)
    why = _kind_refusal(out, kind, "replacing")
    if why is not None:
        raise why


def check_file_replaceable(out: str | Path, overwrite: bool, ours: Callable[[Path], bool], what: str) -> None:
    """The same rule for a file output: absent, or ``overwrite`` set and ``ours(out)`` (radarviz wrote
    this kind of file there). ``what`` names the kind in the message ("review queue")."""
    out = Path(out)
    if not (out.exists() or out.is_symlink()):
        check_output_place(out)
        return
    if out.is_dir() and not out.is_symlink():
        raise DataError(f"is a folder; name the {what} file to write", path=out)
    if not overwrite:
        raise DataError("exists (pass --overwrite to replace it)", path=out)
    if out.is_symlink() or not out.is_file() or not ours(out):
        raise DataError(f"exists and is not a {what} radarviz wrote; not replacing it", path=out)
    check_output_place(out)


def json_format_of(path: str | Path, limit: int = 64 << 20) -> str | None:
    """The ``"format"`` id of a JSON document file (None: not a JSON object with one, or too big)."""
    from core.parsers import loads_json

    path = Path(path)
    try:
        if path.stat().st_size > limit:
            return None
        doc = loads_json(path.read_bytes(), path)
    except (OSError, DataError):
        return None
    fmt = doc.get("format") if isinstance(doc, dict) else None
    return fmt if isinstance(fmt, str) else None


def remove_owned_tree(folder: str | Path, kind: str | None = None) -> None:
    """Delete ``folder`` and everything in it, but only if radarviz wrote it (marker present) as an
    output of ``kind`` (None: any kind but a training run, which only its own run may remove)."""
    folder = Path(folder)
    why = _kind_refusal(folder, kind, "deleting")
    if why is not None:
        raise why
    shutil.rmtree(folder)


@contextlib.contextmanager
def atomic_dir(out: str | Path, overwrite: bool, kind: str = "report") -> Iterator[Path]:
    """Yield a fresh temp folder beside ``out``; on success it becomes ``out`` (marked as ours, ``kind``).

    ``out`` is checked with :func:`check_replaceable` (same kind) before the block runs and again before
    it is replaced, so a folder radarviz did not write, or wrote as another kind, is never removed. A
    missing or unwritable parent, a full disk: DataError naming ``out``; on error the temp folder goes.
    """
    out = Path(out)
    check_replaceable(out, overwrite, kind)
    tmp = out.parent / f".{out.name}.{os.getpid()}.{time.monotonic_ns() % 10**9}.tmpdir"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
    except OSError as e:
        raise DataError(f"cannot create the output folder: {e.strerror or e}", path=out) from None
    try:
        mark_owned(tmp, kind)
    except DataError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        cause = e.__cause__
        raise DataError(f"cannot write the output folder: {getattr(cause, 'strerror', None) or e}", path=out) from None
    try:
        yield tmp
        check_replaceable(out, overwrite, kind)
        if out.exists():
            old = out.parent / f".{out.name}.{os.getpid()}.old"
            out.rename(old)
            tmp.rename(out)
            remove_owned_tree(old, kind)
        else:
            tmp.rename(out)
        fsync_dir(out.parent)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise DataError(f"cannot write the output folder: {e.strerror or e}", path=out) from None
    except DataError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if e.path is not None and tmp in e.path.parents:  # a write inside the temp folder: name the output
            cause = e.__cause__
            why = getattr(cause, "strerror", None) or str(e).split(": ", 1)[-1]
            raise DataError(f"cannot write the output folder: {why}", path=out) from None
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
