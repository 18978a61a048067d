"""Session folders: where they may be (under the sessions root), creating one, copying one.

:func:`new_session` creates a folder with a session.toml; :func:`new_like` one with another session's
source, model and config; :func:`save_as` copies a session's session.toml + labels.journal +
state.toml (+ reports/) to a new folder. Both rewrite relative paths in [source] / [model] (and the
state's checkpoint) so they still point at the same files. With a sessions root, a destination must
be a new folder strictly inside it (:func:`under_root`); nothing is created outside it.
:func:`set_cluster` writes (or removes) a session's ``[cluster] address``: the Ray cluster its jobs run on.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path
from typing import Any

import tomli_w

from core.errors import DataError
from core.fsio import check_output_place, fsync_dir, make_folders, remove_created
from radarviz.labelling.journal import JOURNAL_NAME
from radarviz.session.folder import SESSION_NAME, check_cluster, read_session_toml
from radarviz.session.state import load_state, save_state, write_atomic

__all__ = ["under_root", "new_session_dest", "existing_session", "new_session", "new_like", "save_as", "rebase",
           "set_cluster"]


def under_root(root: str | Path, path: str | Path) -> Path:
    """``path`` (relative paths are taken from ``root``) as an absolute, symlink-free path strictly
    inside ``root``; DataError when it escapes (``..``, an absolute path elsewhere, a symlink that
    leads out) or names the root itself.

    Resolution follows every symlink of the part that exists, so a link inside the root that points
    outside is caught; the part that does not exist yet is taken literally (after ``..`` is folded).
    """
    root_r = Path(root).expanduser().resolve()
    text = str(path).strip()
    if not text:
        raise DataError(f"no folder given (a folder under the sessions root {root_r})")
    p = Path(text).expanduser()
    p = p if p.is_absolute() else root_r / p
    resolved = p.resolve()
    if resolved == root_r or not resolved.is_relative_to(root_r):
        raise DataError(f"is outside the sessions root {root_r} (only folders under it can be opened "
                        "or written; --sessions-root changes it)", path=text)
    return resolved


def new_session_dest(root: str | Path, path: str | Path) -> Path:
    """A destination for save-as / new: under ``root`` (see :func:`under_root`) and not there yet.
    An existing session is "a session already exists here"; any other existing entry is refused too."""
    dest = under_root(root, path)
    if (dest / SESSION_NAME).exists():
        raise DataError("a session already exists here", path=dest)
    if dest.exists() or dest.is_symlink():
        raise DataError("exists and is not a session folder; pick a new folder name", path=dest)
    return dest


def existing_session(root: str | Path, path: str | Path) -> Path:
    """A session folder to open: under ``root`` and holding a session.toml (DataError otherwise)."""
    d = under_root(root, path)
    if not (d / SESSION_NAME).is_file():
        what = "does not exist" if not d.exists() else "is not a session folder (no session.toml)"
        raise DataError(what, path=d)
    return d


def _mkdir_under(root: str | Path | None, dest: Path) -> list[Path]:
    """Create ``dest`` (and missing parents; a read-only place is one DataError); with a ``root``, check
    again afterwards that nothing on the way was swapped for a link out of it. Returns the folders it
    created (core.fsio.make_folders), which a failed write takes back."""
    check_output_place(dest / SESSION_NAME)  # written inside dest, which may already exist
    created = make_folders(dest)
    if root is not None:
        under_root(root, dest)
    return created


def rebase(value: Any, src: Path, dst: Path) -> Any:
    """A relative path string that exists under ``src`` -> the same file seen from ``dst``."""
    if not isinstance(value, str) or not value or os.path.isabs(value) or value == "bundled":
        return value
    target = src / value
    if not target.exists():
        return value
    return os.path.relpath(target.resolve(), dst.resolve())


def new_session(dest: str | Path, *, name: str | None = None, source: dict[str, Any] | None = None,
                model: dict[str, Any] | None = None, config: dict[str, Any] | None = None,
                root: str | Path | None = None, cluster: str | None = None) -> Path:
    """Create session folder ``dest`` with a session.toml (default source: synthetic urban, seed 0).

    Refuses an existing session folder (DataError). With ``root`` (the sessions root), ``dest`` must
    be a new folder under it (:func:`new_session_dest`). Returns the folder.
    """
    dest = Path(dest) if root is None else new_session_dest(root, dest)
    if (dest / SESSION_NAME).exists():
        raise DataError("a session already exists here", path=dest)
    created = _mkdir_under(root, dest)
    doc: dict[str, Any] = {
        "session": {"name": name or dest.name},
        "source": dict(source or {"kind": "synthetic", "scenario": "urban", "seed": 0, "duration_s": 20.0,
                                  "rig": "paper8", "lidar_beams": 32}),
        "model": dict(model or {"checkpoint": "bundled"}),
    }
    if config:
        doc["config"] = config
    if cluster is not None:
        doc["cluster"] = {"address": check_cluster({"address": cluster}, dest / SESSION_NAME)}
    try:
        write_atomic(dest / SESSION_NAME, tomli_w.dumps(doc))
    except DataError:
        remove_created(created)  # a full disk leaves no empty session folder
        raise
    return dest


def save_as(src: str | Path, dest: str | Path, *, name: str | None = None, root: str | Path | None = None) -> Path:
    """Copy session ``src`` to a new folder ``dest``: session.toml (renamed, paths rebased),
    labels.journal, state.toml and reports/. Refuses an existing destination session; with ``root``
    (the sessions root) ``dest`` must be a new folder under it (:func:`new_session_dest`)."""
    src = Path(src)
    doc = read_session_toml(src)
    dest = Path(dest) if root is None else new_session_dest(root, dest)
    if (dest / SESSION_NAME).exists():
        raise DataError("a session already exists here", path=dest)
    if src.resolve() == dest.resolve():
        raise DataError("save-as needs a different folder", path=dest)
    created = _mkdir_under(root, dest)
    try:
        _copy_session(src, dest, doc, name)
    except (OSError, DataError) as e:
        remove_created(created)
        with contextlib.suppress(OSError):
            (dest / (JOURNAL_NAME + ".copy")).unlink()
        if isinstance(e, DataError):
            raise
        raise DataError(f"cannot copy the session: {e.strerror or e}", path=dest) from None
    return dest


def _copy_session(src: Path, dest: Path, doc: dict[str, Any], name: str | None) -> None:
    doc.setdefault("session", {})["name"] = name or dest.name
    for section in ("source", "model"):
        if isinstance(doc.get(section), dict):
            doc[section] = {k: rebase(v, src, dest) for k, v in doc[section].items()}
    journal = src / JOURNAL_NAME
    if journal.exists():
        tmp = dest / (JOURNAL_NAME + ".copy")
        shutil.copyfile(journal, tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, dest / JOURNAL_NAME)
    state = load_state(src)
    if state:
        if "checkpoint" in state:
            state["checkpoint"] = rebase(state["checkpoint"], src, dest)
        save_state(dest, state)
    if (src / "reports").is_dir():
        shutil.copytree(src / "reports", dest / "reports", dirs_exist_ok=True)
    write_atomic(dest / SESSION_NAME, tomli_w.dumps(doc))  # last: its presence marks a complete copy
    fsync_dir(dest)


def new_like(src: str | Path, dest: str | Path, name: str | None = None, root: str | Path | None = None) -> Path:
    """A new empty session with ``src``'s source / model / config (relative paths rebased); with
    ``root``, ``dest`` must be a new folder under it."""
    src = Path(src)
    doc = read_session_toml(src)
    dest = Path(dest) if root is None else new_session_dest(root, dest)

    def rebased(table: str) -> dict[str, Any]:
        return {k: rebase(v, src, dest) for k, v in (doc.get(table) or {}).items()}

    return new_session(dest, name=name, source=rebased("source"), model=rebased("model") or None,
                       config=doc.get("config"), root=root, cluster=(doc.get("cluster") or {}).get("address"))


def set_cluster(folder: str | Path, address: str | None) -> None:
    """Write ``[cluster] address = ADDRESS`` into ``folder``'s session.toml (None: remove the table, the
    jobs run on this machine). DataError naming the file for a malformed address; the rest of the file
    is kept as it is."""
    path = Path(folder) / SESSION_NAME
    doc = read_session_toml(folder)
    if address is None:
        doc.pop("cluster", None)
    else:
        doc["cluster"] = {"address": check_cluster({"address": address}, path)}
    write_atomic(path, tomli_w.dumps(doc))
