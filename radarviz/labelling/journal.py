"""The label journal: an append-only JSON-lines file (sessions/NAME/labels.journal), fsync'ed per entry.

One JSON object per line::

    {"seq": 7, "time": 1765755123.41, "kind": "edit", "edit": {...radarviz.labelling.edits.Edit...}}
    {"seq": 8, "time": 1765755125.02, "kind": "undo"}
    {"seq": 9, "time": 1765755126.77, "kind": "redo"}

``seq`` increases by one per entry (strictly increasing is what loading checks); ``time`` is wall-clock
seconds (UTC epoch). :meth:`Journal.append` returns only after every byte of the line is written (a
short write is continued) and ``os.fsync``'ed, so an edit the GUI confirms survives a kill -9 or power
cut. A write that fails part-way (a full disk: ENOSPC; a quota; EIO) is truncated back, so the file holds
whole lines only, and the edit is refused with a message starting "not saved": it is not applied and
the store stays writable, so the same edit can be made again once there is space. Loading replays the lines in order; a line
that is torn (a crash mid-write), not JSON, out of sequence, not a valid edit, outside the physical
bounds (radarviz.labelling.edits) or addressed to a frame or label that does not exist at that point is reported
as a warning naming the file and line number and skipped; the rest loads.

A journal that cannot be written (read-only file or folder) is found when the store opens: the store
is then read-only (``LabelStore.readonly`` says why; every edit is refused with that reason, nothing
is written) and the app says so at start.

:class:`LabelStore` ties an :class:`~radarviz.labelling.edits.EditModel` to a journal: build -> append (durable)
-> apply -> notify listeners (the GUI broadcasts to every tab). Its lock serialises writers, so two tabs
editing the same box are applied in arrival order: the later one wins and nothing is dropped.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import math
import os
import re
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from core.errors import DataError, SkippedRecordWarning
from core.fsio import fsync_dir
from core.parsers import json_lines
from radarviz.labelling.edits import Edit, EditError, EditModel
from radarviz.labelling.noop import changes_nothing

__all__ = ["Journal", "JournalEntry", "JournalWriteError", "LabelStore", "replay", "JOURNAL_NAME", "NOT_SAVED"]

JOURNAL_NAME = "labels.journal"
NOT_SAVED = "not saved"  # how a refused write starts its message (the GUI's notification says so)


@dataclass(frozen=True)
class JournalEntry:
    seq: int
    time: float
    kind: str  # "edit" | "undo" | "redo"
    edit: Edit | None = None
    line: int = 0  # line number in the journal file (0: not read from a file)


@dataclass
class Journal:
    """An append-only journal file. ``load()`` first (it sets the next sequence number), then ``append``."""

    path: Path
    warnings: list[str] = field(default_factory=list)
    next_seq: int = 1

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        self.count = 0  # records in the file: the ones loaded plus the ones appended since
        self._lock = threading.Lock()
        self._fd: int | None = None

    def load(self) -> list[JournalEntry]:
        """Parse the file (missing file: empty). Bad lines go to ``self.warnings`` and are skipped."""
        self.warnings = []
        entries: list[JournalEntry] = []
        if not self.path.exists():
            return entries
        try:
            raw = self.path.read_bytes()
        except OSError as e:
            raise DataError(f"cannot read journal: {e.strerror}", path=self.path) from e
        last = 0
        torn_tail = not raw.endswith(b"\n") and raw != b""
        for row in json_lines(raw):  # core.parsers: the one JSON-lines reader (depth-limited)
            n = row.number
            where = f"{self.path}: line {n}"
            if row.error is not None:
                tail = " (torn last line: the write was cut off)" if row.torn else ""
                self.warnings.append(f"{where}: {row.error}{tail}, skipped")
                continue
            try:
                entry = dataclasses.replace(_entry_from(row.value), line=n)
            except (EditError, DataError, KeyError, TypeError, ValueError, OverflowError, RecursionError) as e:
                self.warnings.append(f"{where}: {e}, skipped")
                continue
            if entry.seq <= last:
                self.warnings.append(f"{where}: sequence number {entry.seq} not above {last}, skipped")
                continue
            last = entry.seq
            entries.append(entry)
        self.next_seq = last + 1
        self._torn_tail = torn_tail
        self.count = len(entries)
        return entries

    def writable(self) -> str | None:
        """None when entries can be appended, else why not (read-only file, folder or file system).
        Writes nothing: an existing file is opened for appending and closed, a missing one is checked
        through its folder."""
        try:
            if self.path.exists() or self.path.is_symlink():
                if not self.path.is_file():
                    return f"{self.path} is not a file"
                fd = os.open(str(self.path), os.O_WRONLY | os.O_APPEND)
                os.close(fd)
                return None
            folder = self.path.parent
            while not folder.exists() and folder.parent != folder:  # created on the first append
                folder = folder.parent
            if not folder.is_dir():
                return f"{folder} is not a folder"
            if not os.access(str(folder), os.W_OK):
                return f"its folder {folder} is not writable"
        except OSError as e:
            return f"{self.path} cannot be written ({e.strerror or e})"
        return None

    def _open(self) -> int:
        if self._fd is None:
            new = not self.path.exists()
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(str(self.path), os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            if new:
                os.fsync(self._fd)
                fsync_dir(self.path.parent)
        return self._fd

    def append(self, kind: str, edit: Edit | None = None) -> JournalEntry:
        """Write one entry whole and fsync it; returns when it is durable. JournalWriteError (nothing of the
        entry left in the file) when it cannot be."""
        if kind not in ("edit", "undo", "redo"):
            raise ValueError(f"unknown journal entry kind {kind!r}")
        with self._lock:
            entry = JournalEntry(seq=self.next_seq, time=time.time(), kind=kind, edit=edit)
            obj: dict[str, Any] = {"seq": entry.seq, "time": round(entry.time, 6), "kind": kind}
            if edit is not None:
                obj["edit"] = edit.to_dict()
            data = (json.dumps(obj, separators=(",", ":"), allow_nan=False) + "\n").encode()
            if getattr(self, "_torn_tail", False):
                data = b"\n" + data  # end the torn line so this entry starts clean
            try:
                fd = self._open()
            except OSError as e:
                raise JournalWriteError(f"cannot write journal: {e.strerror}", e.errno, path=self.path) from e
            _write_all(fd, data, self.path)
            self._torn_tail = False
            self.next_seq += 1
            self.count += 1
            return entry

    def close(self) -> None:
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None


#: errno values after which the disk may take the next write (full, over quota, a failing device): the
#: edit is "not saved" and refused, the store stays writable. Other errors make it read-only.
TRANSIENT_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EIO})


class JournalWriteError(DataError):
    """An entry was not written (nothing of it is left in the file where truncation could undo it).
    ``errno`` is the OSError's; ``transient`` is True for a full disk, a quota or an I/O error."""

    def __init__(self, message: str, err: int | None, *, path: str | Path | None = None) -> None:
        super().__init__(message, path=path)
        self.errno = err
        self.transient = err in TRANSIENT_ERRNOS


def _write_all(fd: int, data: bytes, path: Path) -> None:
    """Append every byte of ``data`` and fsync, or leave the file as it was and raise JournalWriteError.

    ``os.write`` may write part of a buffer (a nearly full disk writes what fits and returns the
    count); the rest is written in a loop, and a write of 0 bytes counts as a full disk. On any error the
    file is truncated back to its size before this entry, so a refused entry leaves no torn line."""
    try:
        start = os.fstat(fd).st_size
    except OSError as e:
        raise JournalWriteError(f"cannot write journal: {e.strerror}", e.errno, path=path) from e
    view = memoryview(data)
    try:
        while view:
            n = os.write(fd, view)
            if n <= 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            view = view[n:]
        os.fsync(fd)
    except OSError as e:
        with contextlib.suppress(OSError):  # take back what part of the entry reached the file
            os.ftruncate(fd, start)
            os.fsync(fd)
        written = len(data) - len(view)
        raise JournalWriteError(f"cannot write journal: {e.strerror or e} ({written} of {len(data)} bytes of "
                                "the entry written, taken back)", e.errno, path=path) from e


def _entry_from(obj: Any) -> JournalEntry:
    if not isinstance(obj, dict):
        raise ValueError("entry is not a JSON object")
    seq, t, kind = obj.get("seq"), obj.get("time"), obj.get("kind")
    if not isinstance(seq, int) or isinstance(seq, bool):
        raise ValueError(f"'seq' must be an integer, got {seq!r}")
    if not isinstance(t, (int, float)) or isinstance(t, bool) or not math.isfinite(t):
        raise ValueError(f"'time' must be a finite number, got {t!r}")
    if kind not in ("edit", "undo", "redo"):
        raise ValueError(f"'kind' must be edit, undo or redo, got {kind!r}")
    edit = Edit.from_dict(obj.get("edit")) if kind == "edit" else None
    return JournalEntry(seq=seq, time=float(t), kind=kind, edit=edit)


def replay(entries: list[JournalEntry], model: EditModel, where: str | Path = JOURNAL_NAME) -> list[str]:
    """Apply journal entries to a model in order (undo / redo with nothing to act on are no-ops).

    An edit that does not apply at its point of the history (:meth:`EditModel.check_applicable`: a
    frame or label that does not exist, a box placed beyond range) is skipped; returns one warning
    per skipped line, naming ``where`` and the line number."""
    warnings = []
    for e in entries:
        if e.kind == "edit":
            try:
                model.check_applicable(e.edit)  # type: ignore[arg-type]
            except EditError as err:
                warnings.append(f"{where}: line {e.line}: {err}, skipped")
                continue
            model.push(e.edit)  # type: ignore[arg-type]
        elif e.kind == "undo":
            model.undo()
        else:
            model.redo()
    return warnings


def _line_of(warning: str) -> int:
    m = re.search(r": line (\d+):", warning)
    return int(m.group(1)) if m else 0


Listener = Callable[[str, Edit | None], None]


class LabelStore:
    """Durable label edits of one session: EditModel + Journal + listeners, safe from any thread.

    Every mutating method validates (EditError on bad input, nothing written), appends to the journal
    with fsync, applies, then calls listeners ``fn(kind, edit)`` outside the lock. ``last_commit_s`` is
    the time (perf_counter seconds) the last durable write took, for the app benchmark.
    """

    def __init__(self, folder: str | Path, source: Callable, journal_name: str = JOURNAL_NAME,
                 n_frames: int | None = None) -> None:
        self.folder = Path(folder)
        self.model = EditModel(source, n_frames=n_frames)
        self.journal = Journal(self.folder / journal_name)
        entries = self.journal.load()
        self.warnings = list(self.journal.warnings)
        self.warnings += replay(entries, self.model, where=self.journal.path)
        self.warnings.sort(key=_line_of)
        for w in self.warnings:  # commands (export-labels) list them; the app shows them too
            warnings.warn(w, SkippedRecordWarning, stacklevel=2)
        why = self.journal.writable()
        #: None, or why edits are refused (the journal cannot be written); set at open or on a failed write
        self.readonly: str | None = None if why is None else f"editing is disabled: the label journal {why}"
        self._lock = threading.RLock()
        self._listeners: list[Listener] = []
        self.last_commit_s = 0.0

    def on_change(self, fn: Listener) -> Listener:
        self._listeners.append(fn)
        return fn

    def _notify(self, kind: str, edit: Edit | None) -> None:
        for fn in list(self._listeners):
            try:
                fn(kind, edit)
            except Exception:  # a broken listener must not undo a durable edit
                import logging
                logging.getLogger(__name__).exception("label listener failed")

    def commit(self, build: Callable[[EditModel], Edit],
               on_durable: Callable[[Edit], None] | None = None) -> Edit | None:
        """``build(model) -> Edit`` under the lock (so it sees the latest state), journal, apply;
        ``on_durable(edit)`` (the GUI's confirmation) runs next, before the listeners redraw. An edit
        that would change nothing (radarviz.labelling.noop) is neither written nor applied: None."""
        with self._lock:
            self._check_writable()
            t0 = time.perf_counter()
            edit = build(self.model)
            self.model.check_applicable(edit)
            if changes_nothing(self.model, edit):
                return None
            self._append("edit", edit)
            self.model.push(edit)
            self.last_commit_s = time.perf_counter() - t0
        if on_durable is not None:
            on_durable(edit)
        self._notify("edit", edit)
        return edit

    def undo(self, on_durable: Callable[[Edit], None] | None = None) -> Edit | None:
        with self._lock:
            self._check_writable()
            if not self.model.applied:
                return None
            self._append("undo")
            e = self.model.undo()
        if on_durable is not None:
            on_durable(e)
        self._notify("undo", e)
        return e

    def redo(self, on_durable: Callable[[Edit], None] | None = None) -> Edit | None:
        with self._lock:
            self._check_writable()
            if not self.model.redo_stack:
                return None
            self._append("redo")
            e = self.model.redo()
        if on_durable is not None:
            on_durable(e)
        self._notify("redo", e)
        return e

    def _check_writable(self) -> None:
        if self.readonly is not None:
            raise EditError(self.readonly)

    def _append(self, kind: str, edit: Edit | None = None) -> None:
        """Journal one entry; a write that fails makes the store read-only (EditError says why)."""
        try:
            self.journal.append(kind, edit)
        except JournalWriteError as e:
            if e.transient:  # full disk / quota / I/O error: this edit is refused, the next may fit
                raise EditError(f"{NOT_SAVED}: {e}; the edit was not applied (free some space and redo it)") from e
            self.readonly = f"editing is disabled: {e}"
            raise EditError(f"{NOT_SAVED}: {self.readonly}") from e
        except DataError as e:
            self.readonly = f"editing is disabled: {e}"
            raise EditError(f"{NOT_SAVED}: {self.readonly}") from e

    # conveniences mirroring EditModel.make_*
    def add(self, frame: int, center_rig: Any, yaw_rig: float, size: Any, label: int) -> Edit | None:
        return self.commit(lambda m: m.make_add(frame, center_rig, yaw_rig, size, label))

    def move(self, frame: int, key: str, center_rig: Any, yaw_rig: float, scope: str = "box") -> Edit | None:
        return self.commit(lambda m: m.make_pose(frame, key, center_rig, yaw_rig, scope))

    def resize(self, frame: int, key: str, size: Any, scope: str = "box") -> Edit | None:
        return self.commit(lambda m: m.make_size(frame, key, size, scope))

    def set_class(self, frame: int, key: str, label: int | str, scope: str = "box") -> Edit | None:
        return self.commit(lambda m: m.make_class(frame, key, label, scope))

    def flag(self, op: str, frame: int, key: str, scope: str = "box") -> Edit | None:
        return self.commit(lambda m: m.make_flag(op, frame, key, scope))

    def corrected(self, frame: int):
        return self.model.corrected(frame)

    def close(self) -> None:
        self.journal.close()
