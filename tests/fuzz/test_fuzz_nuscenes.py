"""Fuzz the nuScenes reader with mutated tables and point files.

One scene is written once with :func:`core.sources.nuscenes.write` from a short synthetic drive (LiDAR
thinned to keep cases fast). Every case copies the 13 tables (point files linked, not copied), mutates
one JSON record (drop a key; NaN / inf / huge numbers; wrong types; zero or non-unit quaternions;
dangling tokens), a table's bytes (truncation, bit flips) or one point file, loads the scene and
walks every frame and all the radar. It must end in a DataError, a reported skip
(:class:`core.errors.SkippedRecordWarning`) or finite data.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from core.errors import DataError
from core.sources import nuscenes
from core.sources.nuscenes.tables import SCHEMA, TABLES
from core.sources.synthetic import make_sequence
from core.types import Frame, LidarSweep, SequenceView

SETTINGS = settings(max_examples=250, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
BAD_VALUES: list[Any] = [None, "", "x", 7, -1, 1.5, True, [], {}, [1.0], [0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 0.0],
                         [float("nan"), 0.0, 0.0], [0.0, float("inf"), 0.0], [1e300, 0.0, 0.0],
                         [0.0, 0.0, 0.0], [-1.0, 2.0, 1.0], ["1", "2", "3"], float("nan"), 1e300, 2 ** 60,
                         "0" * 32, [float("nan"), 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, float("inf")], 10 ** 400,
                         [10 ** 400, 0, 0], [1, 0, 0, 10 ** 400]]


class _Thin(SequenceView):
    """Every 100th LiDAR point: the tables and the radar are what matter here."""

    def frame(self, i: int) -> Frame:
        f = self.base[i]
        lid = f.lidar.select(slice(None, None, 100))
        return Frame(index=f.index, t=f.t, world_from_rig=f.world_from_rig,
                     lidar=LidarSweep(xyz=lid.xyz, intensity=lid.intensity, ring=lid.ring, t=f.t),
                     boxes=f.boxes, drivable=f.drivable)


class _Dataset(tuple):
    """(root, {table: bytes}) with a short repr (hypothesis prints the arguments of a failing case)."""

    def __repr__(self) -> str:
        return f"dataset({self[0]})"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> tuple[Path, dict[str, bytes]]:
    root = tmp_path_factory.mktemp("fuzz_nusc")
    nuscenes.write(_Thin(make_sequence("urban", seed=2, duration_s=1.0, rig="nuscenes5")), root,
                   scene_name="scene-fuzz")
    tables = {t: (root / "v1.0-mini" / f"{t}.json").read_bytes() for t in TABLES}
    return _Dataset((root, tables))


def walk(seq: nuscenes.NuScenesSequence) -> list[Any]:
    """Everything a consumer reads: every frame, all radar, the poses and extrinsics."""
    out: list[Any] = [seq[i] for i in range(len(seq))]
    if len(seq.times):
        out.append(seq.radar_between(float(seq.times[0]) - 10.0, float(seq.times[-1]) + 10.0))
        out.append(seq.pose_at(np.asarray(seq.times)))
    out += [s.rig_from_sensor for s in seq.sensors] + [np.asarray(seq.times)]
    return out


def _case_dir(root: Path) -> Path:
    case = Path(tempfile.mkdtemp(dir=root.parent))
    (case / "v1.0-mini").mkdir()
    for entry in root.iterdir():
        if entry.name != "v1.0-mini":
            os.symlink(entry, case / entry.name)
    return case


def _run_case(fuzz, root: Path, tables: dict[str, bytes], edit) -> str:
    case = _case_dir(root)
    try:
        for t, data in tables.items():
            (case / "v1.0-mini" / f"{t}.json").write_bytes(data)
        edit(case)
        return fuzz("nuscenes", lambda: (nuscenes.scenes(case), walk(nuscenes.load(case))))
    finally:
        shutil.rmtree(case)


@SETTINGS
@given(table=st.sampled_from(sorted(SCHEMA) + ["map", "log", "scene"]), pick=st.floats(0, 1),
       op=st.sampled_from(["drop", "set", "dangling", "unit", "delete_record", "duplicate"]),
       key_pick=st.integers(0, 20), value=st.sampled_from(BAD_VALUES))
def test_fuzz_table_records(dataset, fuzz, table, pick, op, key_pick, value):
    root, tables = dataset

    def edit(case: Path) -> None:
        p = case / "v1.0-mini" / f"{table}.json"
        rows = json.loads(p.read_bytes())
        if not rows:
            return
        rec = rows[min(int(pick * len(rows)), len(rows) - 1)]
        keys = sorted(rec)
        key = keys[key_pick % len(keys)]
        if op == "drop":
            rec.pop(key)
        elif op == "set":
            rec[key] = value
        elif op == "dangling":
            tok_keys = [k for k in keys if k.endswith("token") or k in ("prev", "next")] or ["token"]
            rec[tok_keys[key_pick % len(tok_keys)]] = "f" * 32
        elif op == "unit":  # a quaternion scaled off the unit sphere, or nearly unit (accepted)
            qk = [k for k in keys if k == "rotation"]
            if qk:
                scale = [0.0, 0.5, 1.0 + 1e-6, 1.01, 1e6][key_pick % 5]
                rec["rotation"] = [scale * v for v in rec["rotation"]]
        elif op == "delete_record":
            rows.remove(rec)
        else:
            rows.append(dict(rec))
        p.write_text(json.dumps(rows))

    _run_case(fuzz, root, tables, edit)


@SETTINGS
@given(table=st.sampled_from(list(TABLES)), how=st.sampled_from(["truncate", "flip", "empty", "not_list"]),
       pos=st.floats(0, 1), bit=st.integers(0, 7))
def test_fuzz_table_bytes(dataset, fuzz, table, how, pos, bit):
    root, tables = dataset

    def edit(case: Path) -> None:
        p = case / "v1.0-mini" / f"{table}.json"
        b = bytearray(p.read_bytes())
        i = min(int(pos * len(b)), len(b) - 1)
        if how == "truncate":
            b = b[:i]
        elif how == "flip":
            b[i] ^= 1 << bit
        elif how == "empty":
            b = bytearray(b"[]")
        else:
            b = bytearray(b'{"token": "x"}')
        p.write_bytes(bytes(b))

    _run_case(fuzz, root, tables, edit)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(pick=st.floats(0, 1), how=st.sampled_from(["truncate", "flip", "delete", "nan"]), pos=st.floats(0, 1),
       bit=st.integers(0, 7))
def test_fuzz_point_files_of_the_scene(dataset, fuzz, pick, how, pos, bit):
    root, tables = dataset
    files = [sd["filename"] for sd in json.loads(tables["sample_data"])]
    name = files[min(int(pick * len(files)), len(files) - 1)]

    def edit(case: Path) -> None:
        # replace the linked folder by a copy holding the one mutated file
        top = name.split("/")[0]
        os.unlink(case / top)
        shutil.copytree(root / top, case / top, copy_function=os.link)
        p = case / name
        b = bytearray(p.read_bytes())
        p.unlink()
        if how == "delete":
            return
        i = min(int(pos * len(b)), max(len(b) - 1, 0))
        if how == "truncate":
            b = b[:i]
        elif how == "flip" and b:
            b[i] ^= 1 << bit
        elif how == "nan" and len(b) >= 8:
            j = len(b) - 44 if name.endswith(".pcd") else (i // 4) * 4
            b[j:j + 4] = b"\x00\x00\xc0\x7f"
        p.write_bytes(bytes(b))

    kind = _run_case(fuzz, root, tables, edit)
    assert kind in ("skip", "data")  # a bad sweep is skipped and reported, never the whole scene


def test_issue_cases_name_the_table_and_token(dataset, tmp_path):
    """NaN / zero quaternion in an annotation, ego_pose without rotation, NaN in an ego_pose translation."""
    root, tables = dataset
    cases = [("sample_annotation", "translation", [float("nan"), 0.0, 0.0], "translation has a non-finite number"),
             ("sample_annotation", "rotation", [0.0, 0.0, 0.0, 0.0], "rotation is a zero quaternion"),
             ("ego_pose", "rotation", None, "has no key 'rotation'"),
             ("ego_pose", "translation", [float("nan"), 0.0, 0.0], "translation has a non-finite number"),
             ("calibrated_sensor", "rotation", [0.5, 0.0, 0.0, 0.0], r"rotation is not a unit quaternion \(norm 0.5\)")]
    for table, key, value, msg in cases:
        case = _case_dir(root)
        for t, data in tables.items():
            (case / "v1.0-mini" / f"{t}.json").write_bytes(data)
        rows = json.loads(tables[table])
        if value is None:
            rows[0].pop(key)
        else:
            rows[0][key] = value
        (case / "v1.0-mini" / f"{table}.json").write_text(json.dumps(rows))
        with pytest.raises(DataError, match=rf"{table}\.json: record '{rows[0]['token']}'.*{msg}"):
            nuscenes.load(case)
        shutil.rmtree(case)
