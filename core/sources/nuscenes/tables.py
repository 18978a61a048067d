"""The 13 nuScenes JSON tables: loading, token indexes, foreign-key and record checks (no devkit).

``Tables(dataroot, version)`` reads ``<dataroot>/<version>/*.json`` once and indexes every record by
its token. Foreign keys are checked on open, so a dangling token is a DataError naming the table,
the record's token, the key and the missing token — not a KeyError deep inside a frame read.

``Tables.check(table, records)`` checks the keys a reader uses against :data:`SCHEMA` (presence,
type, finiteness, physical bounds, unit quaternions) and raises a DataError naming the table file,
the record's token and the key. The reader calls it on every record a scene uses, once, on open.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path, PurePosixPath
from typing import Any

from core.errors import DataError

__all__ = ["TABLES", "Tables", "SCHEMA", "MAX_ABS_POSITION_M", "MAX_SIZE_M", "QUAT_NORM_TOL"]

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


MAX_ABS_POSITION_M = 1e7  # translations (global and extrinsic): far beyond any map, well inside float32
MAX_SIZE_M = 1e3          # box sizes: the largest nuScenes objects (trailers, bendy buses) are ~ 20 m long
QUAT_NORM_TOL = 1e-3      # |‖q‖ - 1| above this is a writer bug, not JSON rounding (nuScenes: ~ 1e-15)
MAX_ABS_TIMESTAMP_US = 2 ** 53  # timestamps stay exact as float64 microseconds

# table -> {key: kind} for the keys the reader uses; a kind ending in "?" may be absent.
# kinds: token (non-empty str), link (str, "" at the ends), str, time (integer us), bool, count (integer),
# path (relative path inside the dataroot), vec3 (finite, |v| <= MAX_ABS_POSITION_M),
# size3 (finite, in (0, MAX_SIZE_M]), quat (w, x, y, z finite with |‖q‖ - 1| <= QUAT_NORM_TOL).
SCHEMA: dict[str, dict[str, str]] = {
    "scene": {"name": "str?"},
    "sample": {"scene_token": "token", "timestamp": "time"},
    "sample_data": {"sample_token": "token", "ego_pose_token": "token", "calibrated_sensor_token": "token",
                    "timestamp": "time", "filename": "path", "is_key_frame": "bool?"},
    "ego_pose": {"translation": "vec3", "rotation": "quat"},
    "calibrated_sensor": {"sensor_token": "token", "translation": "vec3", "rotation": "quat"},
    "sensor": {"channel": "str", "modality": "str"},
    "sample_annotation": {"sample_token": "token", "instance_token": "token", "translation": "vec3",
                          "size": "size3", "rotation": "quat", "prev": "link", "next": "link",
                          "num_lidar_pts": "count?", "num_radar_pts": "count?"},
    "instance": {"category_token": "token"},
    "category": {"name": "str"},
}


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _problem(value: Any, kind: str) -> str | None:
    """What is wrong with one value of this kind (None: fine)."""
    if kind in ("token", "link", "str", "path"):
        if not isinstance(value, str):
            return f"must be a string, got {type(value).__name__}"
        if kind == "token" and not value:
            return "must be a non-empty token"
        if kind == "path":
            pp = PurePosixPath(value.replace("\\", "/"))
            if not value or pp.is_absolute() or ".." in pp.parts:
                return f"must be a relative path inside the dataroot, got {value!r}"
        return None
    if kind == "bool":
        return None if isinstance(value, bool) else f"must be true or false, got {value!r}"
    if kind in ("time", "count"):
        if not _is_int(value):
            return f"must be an integer, got {value!r}"
        if kind == "time" and abs(value) >= MAX_ABS_TIMESTAMP_US:
            return f"timestamp {value} us is out of range"
        if kind == "count" and not -1 <= value < 2 ** 31:
            return f"must be a count (0 .. 2**31 - 1, or -1 for unknown), got {value}"[:200]
        return None
    n = 4 if kind == "quat" else 3
    if not isinstance(value, list) or len(value) != n or not all(_is_num(v) for v in value):
        return f"must be a list of {n} numbers, got {value!r}"[:200]
    try:
        value = [float(v) for v in value]
    except OverflowError:
        return "has a number too large for a float"
    if not all(math.isfinite(v) for v in value):
        return f"has a non-finite number: {value}"
    if kind == "vec3" and max(abs(v) for v in value) > MAX_ABS_POSITION_M:
        return f"is out of range (|value| > {MAX_ABS_POSITION_M:g} m): {value}"
    if kind == "size3" and not all(0.0 < v <= MAX_SIZE_M for v in value):
        return f"must be 3 sizes in (0, {MAX_SIZE_M:g}] m, got {value}"
    if kind == "quat":
        norm = math.sqrt(sum(v * v for v in value))
        if norm == 0.0:
            return "is a zero quaternion (no rotation)"
        if abs(norm - 1.0) > QUAT_NORM_TOL:
            return f"is not a unit quaternion (norm {norm:.6g}): {value}"
    return None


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
        self._checked: dict[str, set[str | None]] = {}  # per table, the tokens of the records checked whole
        self.by_token: dict[str, dict[str, dict[str, Any]]] = {}
        for name in TABLES:
            self.rows[name] = rows = self._load(name)
            try:
                index = {r["token"]: r for r in rows}
            except (KeyError, TypeError):
                index = None
            if index is None or len(index) != len(rows) or not all(isinstance(t, str) for t in index):
                self._bad_tokens(name, rows)  # raises naming the record
                raise DataError("the record tokens are not unique strings", path=self.path(name))
            self.by_token[name] = index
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
        except UnicodeDecodeError as e:
            raise DataError(f"not valid JSON: bytes that are not UTF-8 at byte {e.start}", path=p) from None
        except RecursionError:
            raise DataError("not valid JSON: nested too deeply", path=p) from None
        except ValueError as e:  # e.g. an integer literal longer than Python's int parsing limit
            raise DataError(f"not valid JSON: {e}"[:300], path=p) from None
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

    def check(self, table: str, records: Iterable[dict[str, Any]], keys: Iterable[str] | None = None) -> None:
        """Check the keys of :data:`SCHEMA` (or only ``keys``) of these records of ``table``.

        DataError naming the table file, the record's token and the key: missing, wrong type, non-finite,
        out of physical range, zero or non-unit quaternion.
        """
        spec = SCHEMA[table]
        items = [(k, spec[k]) for k in (spec if keys is None else keys)]
        checked = self._checked.setdefault(table, set())
        for rec in records:
            tok = rec.get("token")
            if tok in checked:
                continue
            for key, kind in items:
                optional = kind.endswith("?")
                kind = kind.rstrip("?")
                if key not in rec:
                    if optional:
                        continue
                    raise DataError(f"record {tok!r} has no key {key!r}", path=self.path(table))
                why = _problem(rec[key], kind)
                if why is not None:
                    raise DataError(f"record {tok!r}: {key} {why}", path=self.path(table))
            if keys is None:
                checked.add(tok)

    def check_foreign_keys(self) -> None:
        """Every token-valued key resolves (``prev``/``next``/``visibility_token`` may be ""). Set differences
        first (fast); the offending record is looked up only when something is missing."""
        for table, keys in _FOREIGN.items():
            rows = self.rows[table]
            for key, target, may_be_empty in keys:
                index = self.by_token[target]
                default = "" if key == "visibility_token" else None
                values = {v for v in (r.get(key, default) for r in rows) if isinstance(v, str)}
                if sum(1 for r in rows if isinstance(r.get(key, default), str)) != len(rows):
                    bad = next(r for r in rows if not isinstance(r.get(key, default), str))
                    if key not in bad:
                        raise DataError(f"record {bad['token']!r} has no key {key!r}", path=self.path(table))
                    raise DataError(f"record {bad['token']!r}: {key} must be a token string, got "
                                    f"{type(bad[key]).__name__}", path=self.path(table))
                missing = values - index.keys()
                if may_be_empty:
                    missing.discard("")
                if missing:
                    v = sorted(missing)[0]
                    bad = next(r for r in rows if r.get(key, "") == v)
                    raise DataError(f"dangling token: record {bad['token']!r} has {key} = {v!r}, which is not a "
                                    f"token of {target}.json", path=self.path(table))
        for table, list_keys in _FOREIGN_LISTS.items():
            for key, target in list_keys:
                index = self.by_token[target]
                for r in self.rows[table]:
                    vals = r.get(key, [])
                    if not isinstance(vals, list) or not all(isinstance(v, str) for v in vals):
                        raise DataError(f"record {r['token']!r}: {key} must be a list of token strings",
                                        path=self.path(table))
                    for v in vals:
                        if v not in index:
                            raise DataError(f"dangling token: record {r['token']!r} lists {v!r} in {key}, which is "
                                            f"not a token of {target}.json", path=self.path(table))
