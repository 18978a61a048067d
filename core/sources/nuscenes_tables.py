"""The 13 nuScenes JSON tables: loading, token indexes and foreign-key checks (no devkit).

``Tables(dataroot, version)`` reads ``<dataroot>/<version>/*.json`` once and indexes every record by
its token. Foreign keys are checked on open, so a dangling token is a DataError naming the table,
the record's token, the key and the missing token — not a KeyError deep inside a frame read.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from core.errors import DataError

__all__ = ["TABLES", "Tables"]

TABLES: tuple[str, ...] = ("attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map",
                           "sample", "sample_annotation", "sample_data", "scene", "sensor", "visibility")

# table -> [(key, target table, may be empty "")]; list-valued keys end in "s" and hold tokens.
_FOREIGN: dict[str, list[tuple[str, str, bool]]] = {
    "calibrated_sensor": [("sensor_token", "sensor", False)],
    "sample_data": [("sample_token", "sample", False), ("ego_pose_token", "ego_pose", False),
                    ("calibrated_sensor_token", "calibrated_sensor", False), ("prev", "sample_data", True),
                    ("next", "sample_data", True)],
    "sample": [("scene_token", "scene", False), ("prev", "sample", True), ("next", "sample", True)],
    "scene": [("log_token", "log", False), ("first_sample_token", "sample", False),
              ("last_sample_token", "sample", False)],
    "sample_annotation": [("sample_token", "sample", False), ("instance_token", "instance", False),
                          ("visibility_token", "visibility", True), ("prev", "sample_annotation", True),
                          ("next", "sample_annotation", True)],
    "instance": [("category_token", "category", False), ("first_annotation_token", "sample_annotation", False),
                 ("last_annotation_token", "sample_annotation", False)],
}
_FOREIGN_LISTS: dict[str, list[tuple[str, str]]] = {
    "sample_annotation": [("attribute_tokens", "attribute")],
    "map": [("log_tokens", "log")],
}


class Tables:
    """All 13 tables of one nuScenes version folder: ``rows[table]`` (list of dicts in file order) and
    ``by_token[table][token] -> record``. Raises DataError for a missing folder/table, bad JSON, a record
    without a token, or a dangling foreign key."""

    def __init__(self, dataroot: str | Path, version: str = "v1.0-mini", *, check: bool = True) -> None:
        self.dataroot = Path(dataroot)
        self.version = version
        self.folder = self.dataroot / version
        if not self.dataroot.is_dir():
            raise DataError("nuScenes dataroot is not a folder", path=self.dataroot)
        if not self.folder.is_dir():
            have = sorted(p.name for p in self.dataroot.iterdir() if p.is_dir() and p.name.startswith("v1.0"))
            raise DataError(f"no table folder {version!r} (found: {have or 'none'})", path=self.dataroot)
        self.rows: dict[str, list[dict[str, Any]]] = {}
        self.by_token: dict[str, dict[str, dict[str, Any]]] = {}
        for name in TABLES:
            self.rows[name] = rows = self._load(name)
            try:
                index = {r["token"]: r for r in rows}
            except (KeyError, TypeError):
                index = None
            if index is None or len(index) != len(rows):
                self._bad_tokens(name, rows)
            self.by_token[name] = index  # type: ignore[assignment]
        if check:
            self.check_foreign_keys()

    def _bad_tokens(self, name: str, rows: list[Any]) -> None:
        seen: set[str] = set()
        for i, r in enumerate(rows):
            tok = r.get("token") if isinstance(r, dict) else None
            if not isinstance(tok, str):
                raise DataError(f"record {i} has no string 'token'", path=self.path(name))
            if tok in seen:
                raise DataError(f"token {tok!r} appears twice (record {i})", path=self.path(name))
            seen.add(tok)

    def path(self, table: str) -> Path:
        return self.folder / f"{table}.json"

    def _load(self, name: str) -> list[dict[str, Any]]:
        p = self.path(name)
        try:
            with open(p, "rb") as f:
                data = json.load(f)
        except FileNotFoundError:
            raise DataError(f"table {name}.json is missing (a nuScenes version folder has all 13: "
                            f"{', '.join(TABLES)})", path=p) from None
        except json.JSONDecodeError as e:
            raise DataError(f"not valid JSON: {e.msg} at line {e.lineno} column {e.colno}", path=p) from None
        except OSError as e:
            raise DataError(f"cannot read table: {e.strerror or e}", path=p) from None
        if not isinstance(data, list):
            raise DataError(f"table must be a JSON list of records, got {type(data).__name__}", path=p)
        return data

    def get(self, table: str, token: str, *, where: str = "") -> dict[str, Any]:
        """The record with this token (DataError naming the table and token when absent)."""
        try:
            return self.by_token[table][token]
        except KeyError:
            raise DataError(f"token {token!r} not found{' (' + where + ')' if where else ''}",
                            path=self.path(table)) from None

    def field(self, table: str, rec: dict[str, Any], key: str) -> Any:
        try:
            return rec[key]
        except KeyError:
            raise DataError(f"record {rec.get('token')!r} has no key {key!r}", path=self.path(table)) from None

    def check_foreign_keys(self) -> None:
        """Every token-valued key resolves (``prev``/``next``/``visibility_token`` may be ""). Set differences
        first (fast); the offending record is looked up only when something is missing."""
        for table, keys in _FOREIGN.items():
            rows = self.rows[table]
            for key, target, may_be_empty in keys:
                index = self.by_token[target]
                try:
                    values = {r[key] for r in rows}
                except KeyError:
                    if key == "visibility_token":
                        values = {r.get(key, "") for r in rows}
                    else:
                        bad = next(r for r in rows if key not in r)
                        raise DataError(f"record {bad['token']!r} has no key {key!r}", path=self.path(table)) from None
                except TypeError:
                    bad = next(r for r in rows if not isinstance(r.get(key), str))
                    raise DataError(f"record {bad['token']!r} has a non-string {key}", path=self.path(table)) from None
                missing = values - index.keys()
                if may_be_empty:
                    missing.discard("")
                if missing:
                    v = sorted(missing)[0]
                    bad = next(r for r in rows if r.get(key, "") == v)
                    raise DataError(f"dangling token: record {bad['token']!r} has {key} = {v!r}, which is not a "
                                    f"token of {target}.json", path=self.path(table))
        for table, keys in _FOREIGN_LISTS.items():
            for key, target in keys:
                index = self.by_token[target]
                for r in self.rows[table]:
                    for v in r.get(key, []) or []:
                        if v not in index:
                            raise DataError(f"dangling token: record {r['token']!r} lists {v!r} in {key}, which is "
                                            f"not a token of {target}.json", path=self.path(table))
