"""The label journal on a full file system: every confirmed edit comes back, no refused one does.

A small tmpfs is mounted under tmp_path (root only; skipped with the reason where mounting is not
allowed), a filler file takes most of it, and edits are made until the disk is full and a few more
after. tmpfs writes what fits and returns a short count, which a single ``os.write`` took for a whole
line (the edit was confirmed, the journal ended in a torn line, and a reopen lost it).
"""

from __future__ import annotations

import os
import subprocess

import pytest

from radarviz.labelling.edits import EditError
from radarviz.labelling.journal import JOURNAL_NAME, NOT_SAVED, LabelStore

SIZE_KB = 64


@pytest.fixture
def small_fs(tmp_path):
    mnt = tmp_path / "full"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (this test runs as uid %d)" % os.geteuid())
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={SIZE_KB}k", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")
    try:
        yield mnt
    finally:  # lazy: a file a failed test left open must not keep the mount after the test
        if subprocess.run(["umount", str(mnt)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(mnt)], check=False)


def _fill(path, leave: int) -> None:
    """Write a filler file until about ``leave`` bytes of the file system are free."""
    st = os.statvfs(path.parent)
    free = st.f_bavail * st.f_frsize
    path.write_bytes(b"\0" * max(0, free - leave))


def test_full_disk_loses_no_confirmed_edit(small_fs, world, capsys):
    _fill(small_fs / "filler", leave=6000)
    store = LabelStore(small_fs, world)
    confirmed: list = []
    refused: list[str] = []
    for k in range(400):
        frame, box = k % 3, k % 3
        try:
            confirmed.append(store.resize(frame, f"f{frame}:b{box}", [1.0 + 0.001 * k, 2.0, 1.5]))
        except EditError as e:
            refused.append(str(e))
            if len(refused) >= 8:
                break
    assert refused, "the disk never filled up"
    assert all(r.startswith(NOT_SAVED) for r in refused), refused[0]
    assert store.readonly is None  # a full disk refuses the edit, it does not end editing
    n_confirmed = len(confirmed)
    applied = len(store.model.applied)
    store.close()
    raw = (small_fs / JOURNAL_NAME).read_bytes()
    assert raw.endswith(b"\n")  # whole lines only: refused entries were taken back

    reopened = LabelStore(small_fs, world)
    with capsys.disabled():
        print(f"\nfull-disk journal: {n_confirmed} edits confirmed, {len(reopened.model.applied)} read back, "
              f"{len(refused)} refused as not saved")
    assert reopened.warnings == []
    assert len(reopened.model.applied) == n_confirmed == applied
    assert [e.id for e in reopened.model.applied] == [e.id for e in confirmed]

    # space again: the next edit is saved and read back
    (small_fs / "filler").unlink()
    e = reopened.resize(0, "f0:b0", [3.0, 2.0, 1.5])
    reopened.close()
    again = LabelStore(small_fs, world)
    assert again.model.applied[-1].id == e.id and len(again.model.applied) == n_confirmed + 1
    again.close()


def test_short_writes_are_continued(tmp_path, world, monkeypatch):
    """os.write that writes 7 bytes at a time: the entry still ends up whole."""
    from radarviz.labelling import journal as jmod

    real = os.write
    monkeypatch.setattr(jmod.os, "write", lambda fd, data: real(fd, bytes(data[:7])))
    store = LabelStore(tmp_path, world)
    store.resize(0, "f0:b0", [5, 2, 2])
    store.undo()
    store.close()
    again = LabelStore(tmp_path, world)
    assert again.warnings == [] and len(again.model.redo_stack) == 1
    again.close()


def test_eio_on_fsync_takes_the_entry_back(tmp_path, world, monkeypatch):
    from radarviz.labelling import journal as jmod

    store = LabelStore(tmp_path, world)
    store.resize(0, "f0:b0", [5, 2, 2])
    real_fsync = os.fsync

    def failing(fd):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(jmod.os, "fsync", failing)
    with pytest.raises(EditError, match="^not saved: .*Input/output error"):
        store.resize(0, "f0:b1", [1, 1, 1])
    monkeypatch.setattr(jmod.os, "fsync", real_fsync)
    assert len(store.model.applied) == 1 and store.readonly is None
    store.close()
    again = LabelStore(tmp_path, world)
    assert len(again.model.applied) == 1 and again.warnings == []
    again.close()
