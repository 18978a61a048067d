"""A session folder: ``session.toml`` parsed and validated, plus where the session keeps its files.

Schema::

    [session] name = "..."                       (optional; default: the folder name)
    [source]  open_source() spec: kind = "synthetic" | "nuscenes" | "rosbag" plus that kind's keys;
              relative paths resolve against the session folder
    [model]   checkpoint = "bundled" or a path relative to the session folder
    [config.<section>] overrides of core.config.Config sections
    [cluster] address = "auto" | "HOST:PORT" | "ray://HOST:PORT" | "local"   (optional: the app's jobs
              that take ``--ray`` run on that Ray cluster; absent: on this machine, without Ray)

Everything wrong in the file (unknown key, wrong type, a value out of range, a string that is no
usable path, missing checkpoint / mapping file, a [config] value the core.config dataclasses refuse)
raises :class:`core.errors.DataError` naming the file and the key, before anything starts. A recording
folder that is missing is *not* an error of the file: the session loads with ``data_problem`` set,
so the app can start and say so in the GUI.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.config import Config, from_dict, read_toml
from core.errors import DataError

__all__ = ["Session", "SOURCE_KEYS", "SESSION_NAME", "read_session_toml", "check_inside", "check_cluster",
           "WRITTEN_HERE"]

SESSION_NAME = "session.toml"

# kind -> {key: (accepted python types, is a path that must exist, required)}
SOURCE_KEYS: dict[str, dict[str, tuple[tuple[type, ...], bool, bool]]] = {
    "synthetic": {
        "scenario": ((str,), False, False), "seed": ((int,), False, False),
        "duration_s": ((int, float), False, False), "rig": ((str,), False, False),
        "lidar_beams": ((int,), False, False),
    },
    "nuscenes": {
        "dataroot": ((str,), True, True), "version": ((str,), False, False),
        "scene": ((str,), False, False), "filter_states": ((bool,), False, False),
    },
    "rosbag": {"path": ((str,), True, True), "mapping": ((str,), False, False)},
}
_TABLES = {"session": {"name": (str,), "description": (str,)}, "model": {"checkpoint": (str,)},
           "cluster": {"address": (str,)}}
_SYNTH_CHOICES = {"scenario": ("urban", "highway"), "rig": ("paper8", "nuscenes5"), "lidar_beams": (32, 128)}
# the synthetic world's own limits (core.sources.synthetic.make_sequence), checked here to name the key
_SYNTH_RANGES = {"seed": (0, 2**32 - 1), "duration_s": (0.1, 600.0)}


def _check_text(v: str, key: str, path: Path) -> None:
    if "\x00" in v:
        raise DataError(f"key '{key}': contains a NUL character", path=path)


@dataclass(frozen=True)
class Session:
    """A loaded, validated session folder.

    ``source``: the [source] table with relative paths made absolute. ``checkpoint``: "bundled"
    or an absolute path. ``config``: core Config with the [config.*] overrides applied.
    ``data_problem``: None, or a sentence saying why the recording cannot be opened (missing folder).
    """

    dir: Path
    name: str
    source: dict[str, Any]
    checkpoint: str = "bundled"
    config: Config = field(default_factory=Config)
    data_problem: str | None = None
    cluster: str | None = None  # [cluster] address (checked by core.cluster.connect.parse_spec); None: none

    @property
    def toml_path(self) -> Path:
        return self.dir / SESSION_NAME

    @property
    def cache_dir(self) -> Path:
        return self.dir / "cache"

    @property
    def reports_dir(self) -> Path:
        return self.dir / "reports"

    @classmethod
    def load(cls, directory: str | Path) -> "Session":
        """Read ``directory/session.toml`` (a path to the toml itself is accepted too)."""
        d = Path(directory)
        path = d if d.suffix == ".toml" else d / SESSION_NAME
        d = path.parent.resolve()
        data = read_session_toml(path.parent, name=path.name)

        known = {"session", "source", "model", "config", "cluster"}
        for k, v in data.items():
            if k not in known:
                raise DataError(f"unknown key '{k}' (known tables: {', '.join(sorted(known))})", path=path)
            if not isinstance(v, dict):
                raise DataError(f"key '{k}': expected a table, got {v!r}", path=path)
        for table, keys in _TABLES.items():
            for k, v in data.get(table, {}).items():
                if k not in keys:
                    raise DataError(f"unknown key '{table}.{k}' (known: {', '.join(sorted(keys))})", path=path)
                if not isinstance(v, keys[k]):
                    raise DataError(f"key '{table}.{k}': expected a string, got {v!r}", path=path)
                _check_text(v, f"{table}.{k}", path)
        if not data.get("session", {}).get("name", "x").strip():
            raise DataError("key 'session.name': must not be empty", path=path)

        source, problem = _check_source(data.get("source"), d, path)
        checkpoint = data.get("model", {}).get("checkpoint", "bundled")
        if checkpoint != "bundled":
            cp = Path(checkpoint)
            cp = cp if cp.is_absolute() else d / cp
            if not cp.is_file():
                raise DataError(f"key 'model.checkpoint': file {cp} does not exist", path=path)
            checkpoint = str(cp)
        config = from_dict(Config, data.get("config", {}), where=path, prefix="config.").validate(path)
        check_inside(d)
        name = data.get("session", {}).get("name", d.name)
        return cls(dir=d, name=name, source=source, checkpoint=checkpoint, config=config, data_problem=problem,
                   cluster=check_cluster(data.get("cluster"), path))

    def open_sequence(self):
        """The session's core.types.Sequence (generated data cached under cache/). DataError when
        the recording is missing or unreadable."""
        from core.sources import open_source

        if self.data_problem:
            raise DataError(self.data_problem, path=self.toml_path)
        return open_source(self.source, base_dir=self.dir, cache_dir=self.cache_dir, where=self.toml_path)

    def checkpoint_path(self) -> Path | None:
        """Absolute checkpoint path; "bundled" -> core.model.bundled_checkpoint() (None if unavailable)."""
        if self.checkpoint != "bundled":
            return Path(self.checkpoint)
        try:
            from core.model import bundled_checkpoint
        except ImportError:
            return None
        p = Path(bundled_checkpoint())
        return p if p.is_file() else None


#: What radarviz writes in a session folder: each must resolve inside it (a link out is refused).
WRITTEN_HERE = ("labels.journal", "reports", "cache")  # (state.toml is replaced by a rename, never written through)


def check_inside(folder: Path) -> None:
    """DataError naming the entry when one of :data:`WRITTEN_HERE` is a link (or under one) that resolves
    outside ``folder``: radarviz would write or copy there (the journal, kept reports, the frame cache)."""
    root = folder.resolve()
    for name in WRITTEN_HERE:
        p = folder / name
        if not (p.exists() or p.is_symlink()):
            continue
        target = p.resolve()
        if target != root and root not in target.parents:
            raise DataError(f"{name} resolves to {target}, outside the session folder; radarviz writes only "
                            "inside it (replace the link by a file or folder of the session)", path=p)


def check_cluster(table: dict[str, Any] | None, path: Path) -> str | None:
    """The [cluster] table's address, stripped, or None without one; DataError naming the file and the
    key for a malformed address (the forms of ``--ray``, :func:`core.cluster.connect.parse_spec`)."""
    if not table:
        return None
    if "address" not in table:
        raise DataError("missing key 'cluster.address' (auto, HOST:PORT, ray://HOST:PORT or local)", path=path)
    from core.cluster.connect import parse_spec

    address = str(table["address"]).strip()
    try:
        parse_spec(address)
    except DataError as e:
        raise DataError(f"key 'cluster.address': {str(e).replace('--ray ', '', 1)}", path=path) from None
    return address


def read_session_toml(folder: str | Path, name: str = SESSION_NAME) -> dict[str, Any]:
    """The raw tables of ``folder/session.toml``; DataError when the folder is not a session (no such
    file) or the file is not TOML. The one reader of session.toml: :meth:`Session.load` validates it."""
    path = Path(folder) / name
    if not path.is_file():
        raise DataError("no session.toml here (not a session folder)", path=path)
    return read_toml(path)


def _check_source(src: Any, d: Path, path: Path) -> tuple[dict[str, Any], str | None]:
    if src is None:
        raise DataError("missing table [source] (e.g. kind = \"synthetic\")", path=path)
    kind = src.get("kind")
    if not isinstance(kind, str) or kind not in SOURCE_KEYS:
        raise DataError(f"key 'source.kind': {kind!r} is not one of {list(SOURCE_KEYS)}", path=path)
    spec: dict[str, Any] = {"kind": kind}
    problem = None
    keys = SOURCE_KEYS[kind]
    for k, v in src.items():
        if k == "kind":
            continue
        if k not in keys:
            raise DataError(f"unknown key 'source.{k}' for a {kind} source (known: {', '.join(sorted(keys))})",
                            path=path)
        types, is_path, _ = keys[k]
        if isinstance(v, bool) and bool not in types or not isinstance(v, types):
            raise DataError(f"key 'source.{k}': expected {' or '.join(t.__name__ for t in types)}, got {v!r}",
                            path=path)
        if kind == "synthetic" and k in _SYNTH_CHOICES and v not in _SYNTH_CHOICES[k]:
            raise DataError(f"key 'source.{k}': {v!r} is not one of {list(_SYNTH_CHOICES[k])}", path=path)
        if kind == "synthetic" and k in _SYNTH_RANGES:
            lo, hi = _SYNTH_RANGES[k]
            if not lo <= v <= hi:  # also False for NaN
                raise DataError(f"key 'source.{k}': must be in [{lo}, {hi}] (got {v!r})", path=path)
        if isinstance(v, str):
            _check_text(v, f"source.{k}", path)
            if (is_path or k == "mapping") and not v.strip():
                raise DataError(f"key 'source.{k}': must not be empty", path=path)
        if isinstance(v, str) and (is_path or k == "mapping"):
            p = Path(v)
            p = p if p.is_absolute() else d / p
            v = str(p)
            if not p.exists():
                if k == "mapping":  # a file the session.toml names: its absence is an error of the file
                    raise DataError(f"key 'source.{k}': file {p} does not exist", path=path)
                problem = (f"the recording named by 'source.{k}' is missing: {p} does not exist "
                           "(moved or deleted?). Fix session.toml or restore the data.")
        spec[k] = float(v) if k == "duration_s" else v
    for k, (_, _, required) in keys.items():
        if required and k not in spec:
            raise DataError(f"missing key 'source.{k}' for a {kind} source", path=path)
    return spec, problem
