"""Outputs: what --overwrite may replace (the marker's kind), and read-only, full or missing places.

Removal checks the kind in radarviz's ``.radarviz-output`` marker: a report replaces only a report, a
training run is never removed by another command, a folder holding anything (dot-entries included)
is never adopted, and a file output radarviz did not write is refused. A read-only place (a tmpfs
mounted read-only under tmp_path; root only, skipped with the reason elsewhere), a full one (a small
tmpfs filled up) or a missing folder is one line on stderr and exit 2, with no temporary file or
empty folder left behind.
"""

from __future__ import annotations

import os
import subprocess

import pytest
import tomli_w

from core.config import Config, Grid, ModelConfig, TrainConfig, to_dict
from core.errors import DataError
from core.fsio import OWNED_MARKER, atomic_dir, check_file_replaceable, mark_owned, remove_owned_tree
from radarviz.cli import main as cli


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


@pytest.fixture
def run_folder(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    mark_owned(run, "run")
    (run / "checkpoint.pt").write_bytes(b"weights")
    (run / "model.pt").write_bytes(b"weights")
    return run


def _tiny_config(tmp_path) -> str:
    cfg = Config(grid=Grid(size_px=64, extent_m=32.0), model=ModelConfig(input_size=64, width=0.25),
                 train=TrainConfig(steps=1, batch_size=1, workers=0, duration_s=1.0, train_seeds=(1,), val_seeds=(2,),
                                   scenarios=("urban",), precision="fp32"))
    p = tmp_path / "tiny.toml"
    p.write_text(tomli_w.dumps(to_dict(cfg)))
    return str(p)


# -- kinds ------------------------------------------------------------------------------------------
def test_a_report_replaces_only_a_report_and_nothing_removes_a_run(tmp_path, run_folder):
    sweep = tmp_path / "sweep"
    with atomic_dir(sweep, overwrite=False, kind="sweep") as d:
        (d / "sweep.json").write_text("{}")
    with pytest.raises(DataError, match="is a sweep folder radarviz wrote, not a report folder"):
        with atomic_dir(sweep, overwrite=True, kind="report"):
            pass
    with atomic_dir(sweep, overwrite=True, kind="sweep") as d:  # the same kind is replaced
        (d / "sweep.json").write_text('{"v": 2}')
    for kind in ("report", "sweep", "export", None):
        with pytest.raises(DataError, match="training run radarviz wrote"):
            remove_owned_tree(run_folder, kind)
    assert (run_folder / "checkpoint.pt").read_bytes() == b"weights"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "sweep"]  # no temp folder left


@pytest.mark.parametrize("argv", [
    ["eval", "--checkpoint", "none.pt", "--data", "synthetic:urban:seed=1", "--out", "{run}", "--overwrite"],
    ["sweep", "--checkpoint", "none.pt", "--data", "synthetic:urban:seed=1", "--param", "model.p_occ",
     "--values", "0.4,0.5", "--out", "{run}", "--overwrite"],
    ["export-labels", "{session}", "--format", "nuscenes", "--output", "{run}", "--overwrite"],
])
def test_overwrite_never_deletes_a_training_run(tmp_path, run_folder, capsys, argv):
    from radarviz.session.create import new_session

    session = new_session(tmp_path / "s")
    rc = cli([a.format(run=run_folder, session=session) for a in argv])
    assert rc == 2 and "is a training run radarviz wrote" in _one_line(capsys)
    assert {p.name for p in run_folder.iterdir()} == {OWNED_MARKER, "checkpoint.pt", "model.pt"}


def test_train_never_adopts_a_folder_with_dot_entries_or_another_kind(tmp_path, capsys):
    repo = tmp_path / "repo"
    (repo / ".git").mkdir(parents=True)
    (repo / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    rc = cli(["train", "--config", _tiny_config(tmp_path), "--out", str(repo), "--steps", "1", "--no-progress"])
    assert rc == 2 and ".git" in _one_line(capsys)
    assert sorted(p.name for p in repo.iterdir()) == [".git"]
    report = tmp_path / "report"
    report.mkdir()
    mark_owned(report, "report")
    rc = cli(["train", "--config", _tiny_config(tmp_path), "--out", str(report), "--steps", "1", "--no-progress"])
    assert rc == 2 and "not a training run" in _one_line(capsys)
    assert sorted(p.name for p in report.iterdir()) == [OWNED_MARKER]


def test_file_outputs_radarviz_did_not_write_are_refused(tmp_path, capsys):
    theirs = tmp_path / "queue.json"
    theirs.write_text('{"format": "someone-else/1"}')
    rc = cli(["review", "--checkpoint", "none.pt", "--data", "synthetic:urban:seed=1", "--out", str(theirs),
              "--overwrite"])
    assert rc == 2 and "not a review queue radarviz wrote" in _one_line(capsys)
    assert theirs.read_text() == '{"format": "someone-else/1"}'
    ours = tmp_path / "ours.json"
    ours.write_text('{"format": "radarviz-review/1", "items": []}')
    check_file_replaceable(ours, True, lambda p: True, "review queue")  # would be replaced
    with pytest.raises(DataError, match="pass --overwrite"):
        check_file_replaceable(ours, False, lambda p: True, "review queue")


def test_inspect_bag_write_mapping_missing_folder_and_existing_file(tmp_path, capsys):
    bag = str(tmp_path / "no-such.bag")  # the output is checked before the bag is read
    rc = cli(["inspect-bag", bag, "--write-mapping", str(tmp_path / "nope" / "m.toml")])
    err = _one_line(capsys)
    assert rc == 2 and "the folder" in err and "does not exist" in err
    mine = tmp_path / "m.toml"
    mine.write_text("[radar]\n# my careful mapping\n")
    rc = cli(["inspect-bag", bag, "--write-mapping", str(mine)])
    assert rc == 2 and "--overwrite" in _one_line(capsys)
    rc = cli(["inspect-bag", bag, "--write-mapping", str(mine), "--overwrite"])
    assert rc == 2 and "not a mapping file radarviz wrote" in _one_line(capsys)
    assert mine.read_text() == "[radar]\n# my careful mapping\n"


# -- read-only and full places ----------------------------------------------------------------------
def _mount(path, *opts: str):
    path.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (this test runs as uid %d)" % os.geteuid())
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", ",".join(opts), "tmpfs", str(path)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip() or r.returncode}")


def _umount(path) -> None:
    if subprocess.run(["umount", str(path)], capture_output=True).returncode != 0:
        subprocess.run(["umount", "-l", str(path)], check=False)


@pytest.fixture
def read_only(tmp_path):
    mnt = tmp_path / "ro"
    _mount(mnt, "size=1m", "ro")
    try:
        yield mnt
    finally:
        _umount(mnt)


@pytest.fixture
def full(tmp_path):
    mnt = tmp_path / "full"
    _mount(mnt, "size=64k")
    try:
        st = os.statvfs(mnt)
        (mnt / "filler").write_bytes(b"\0" * (st.f_bavail * st.f_frsize))  # every block taken
        yield mnt
    finally:
        _umount(mnt)


def _commands(tmp_path, place):
    from radarviz.session.create import new_session

    session = tmp_path / "sess"
    if not session.exists():
        new_session(session, source=SMALL)
    return {
        "train": ["train", "--config", _tiny_config(tmp_path), "--out", f"{place}/run", "--steps", "1", "--no-progress"],
        "eval": ["eval", "--checkpoint", "none.pt", "--data", "synthetic:urban:seed=1", "--out", f"{place}/rep"],
        "sweep": ["sweep", "--checkpoint", "none.pt", "--data", "synthetic:urban:seed=1", "--param", "model.p_occ",
                  "--values", "0.4", "--out", f"{place}/sw"],
        "export-labels json": ["export-labels", str(session), "--format", "json", "--output", f"{place}/l.json"],
        "export-labels nuscenes": ["export-labels", str(session), "--format", "nuscenes", "--output", f"{place}/nus"],
        "import": ["import", "rosbag", str(tmp_path / "no-such.bag"), "--out", f"{place}/imp"],
        "session new": ["session", "new", f"{place}/s2"],
        "inspect-bag": ["inspect-bag", str(tmp_path / "no-such.bag"), "--write-mapping", f"{place}/m.toml"],
    }


SMALL = {"kind": "synthetic", "scenario": "urban", "seed": 1, "duration_s": 1.0, "rig": "nuscenes5", "lidar_beams": 32}
COMMANDS = ["train", "eval", "sweep", "export-labels json", "export-labels nuscenes", "import", "session new",
            "inspect-bag"]


@pytest.mark.parametrize("name", COMMANDS)
def test_a_read_only_place_is_one_line_before_any_work(tmp_path, read_only, capsys, name):
    rc = cli(_commands(tmp_path, read_only)[name])
    assert rc == 2 and "read-only file system" in _one_line(capsys)
    assert list(read_only.iterdir()) == []


@pytest.mark.parametrize("name", ["train", "session new", "export-labels json", "export-labels nuscenes"])
def test_a_full_place_is_one_line_and_leaves_nothing(tmp_path, full, capsys, name):
    rc = cli(_commands(tmp_path, full)[name])
    assert rc == 2 and "No space left on device" in _one_line(capsys)
    assert [p.name for p in full.iterdir()] == ["filler"]  # no temp file, no empty folder
