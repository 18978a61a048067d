"""core.fsio: durable atomic writes, stale temps, and removal restricted to folders radarviz wrote."""

from __future__ import annotations

import os

import pytest

from core.errors import DataError
from core.fsio import (
    OWNED_MARKER,
    atomic_dir,
    atomic_path,
    atomic_write,
    check_replaceable,
    clean_stale_temps,
    is_owned,
    mark_owned,
    remove_owned_tree,
)


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "a.txt"
    atomic_write(p, "one")
    atomic_write(p, b"two")
    assert p.read_text() == "two"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.txt"]


def test_atomic_write_read_only_folder_is_data_error(tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root ignores folder permissions")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(DataError, match="cannot write"):
            atomic_write(ro / "x", "y")
    finally:
        ro.chmod(0o700)


def test_atomic_write_into_missing_folder_is_data_error(tmp_path):
    with pytest.raises(DataError, match=r"missing.*cannot write"):
        atomic_write(tmp_path / "missing" / "x", "y")


def test_atomic_path_error_keeps_old_content(tmp_path):
    p = tmp_path / "ckpt"
    atomic_write(p, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed mid-write")
    assert p.read_text() == "old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["ckpt"]


def test_clean_stale_temps_only_removes_dead_writers_of_that_name(tmp_path):
    p = tmp_path / "checkpoint.pt"
    dead_pid = int(open("/proc/sys/kernel/pid_max").read()) + 1  # no process can have it
    stale = tmp_path / f".checkpoint.pt.{dead_pid}.1.tmp"
    stale.write_bytes(b"")
    live = tmp_path / f".checkpoint.pt.{os.getppid()}.1.tmp"     # a running process: kept
    live.write_bytes(b"")
    other = tmp_path / f".notes.txt.{dead_pid}.1.tmp"            # another target: kept
    other.write_bytes(b"")
    mine = tmp_path / "checkpoint.pt.tmp"                        # not our pattern: kept
    mine.write_bytes(b"")
    assert clean_stale_temps(p) == [stale]
    assert live.exists() and other.exists() and mine.exists() and not stale.exists()


def test_remove_owned_tree_refuses_foreign_folders(tmp_path):
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("years of work")
    with pytest.raises(DataError, match="not a folder radarviz wrote"):
        remove_owned_tree(thesis)
    assert (thesis / "chapter1.tex").exists()
    ours = tmp_path / "report"
    ours.mkdir()
    mark_owned(ours, "report")
    remove_owned_tree(ours)
    assert not ours.exists()


def test_symlink_to_owned_folder_is_not_owned(tmp_path):
    ours = tmp_path / "ours"
    ours.mkdir()
    mark_owned(ours, "report")
    link = tmp_path / "link"
    link.symlink_to(ours)
    assert is_owned(ours) and not is_owned(link)
    with pytest.raises(DataError):
        check_replaceable(link, overwrite=True)


def test_atomic_dir_overwrite_only_replaces_our_folders(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out, overwrite=False) as d:
        (d / "report.json").write_text("{}")
    assert is_owned(out) and (out / "report.json").exists()
    with atomic_dir(out, overwrite=True) as d:
        (d / "report.json").write_text('{"v": 2}')
    assert (out / "report.json").read_text() == '{"v": 2}'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("x")
    ran = []
    with pytest.raises(DataError, match=f"no {OWNED_MARKER} marker"):
        with atomic_dir(foreign, overwrite=True):
            ran.append(1)
    assert ran == [] and (foreign / "keep.txt").read_text() == "x"
    with pytest.raises(DataError, match="pass --overwrite"):
        with atomic_dir(out, overwrite=False):
            pass


def test_atomic_dir_error_removes_temp_keeps_old(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out, overwrite=False) as d:
        (d / "a").write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_dir(out, overwrite=True) as d:
            (d / "a").write_text("new")
            raise RuntimeError
    assert (out / "a").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_marker_kind_is_read_and_a_garbled_marker_replaces_nothing_of_a_kind(tmp_path):
    from core.fsio import json_format_of, owned_kind

    ours = tmp_path / "ours"
    ours.mkdir()
    mark_owned(ours, "sweep")
    assert owned_kind(ours) == "sweep" and owned_kind(tmp_path / "none") is None
    (ours / OWNED_MARKER).write_text("[" * 5000)  # garbled (and deep): owned, of no known kind
    assert owned_kind(ours) == ""
    with pytest.raises(DataError, match="a folder of an unknown kind radarviz wrote, not a sweep folder"):
        check_replaceable(ours, overwrite=True, kind="sweep")
    doc = tmp_path / "q.json"
    doc.write_text('{"format": "radarviz-review/1"}')
    assert json_format_of(doc) == "radarviz-review/1"
    doc.write_text('{"format": ' + "[" * 5000 + "]" * 5000 + "}")
    assert json_format_of(doc) is None and json_format_of(tmp_path / "missing.json") is None
