"""Session.load: the schema of session.toml and every way it can be wrong."""

from pathlib import Path

import pytest

from core.errors import DataError
from radarviz.session import Session

GOOD = """
[session]
name = "t"
[source]
kind = "synthetic"
scenario = "urban"
seed = 3
duration_s = 2
[model]
checkpoint = "bundled"
[config.accum]
rcs_min_dbsm = -35
"""


def write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "session.toml").write_text(text)
    return tmp_path


def test_good_session_parses_overrides(tmp_path):
    s = Session.load(write(tmp_path, GOOD))
    assert s.name == "t"
    assert s.source == {"kind": "synthetic", "scenario": "urban", "seed": 3, "duration_s": 2.0}
    assert s.config.accum.rcs_min_dbsm == -35.0
    assert s.config.labels.min_radar_points == 4  # untouched sections keep defaults
    assert s.checkpoint == "bundled" and s.data_problem is None


def test_demo_session_loads():
    s = Session.load(Path(__file__).resolve().parents[2] / "sessions" / "demo")
    assert s.source["kind"] == "synthetic" and s.source["seed"] == 7


@pytest.mark.parametrize("text, match", [
    (GOOD + "\n[extra]\na = 1\n", r"session.toml: unknown key 'extra'"),
    (GOOD.replace('name = "t"', 'name = "t"\ncolour = "red"'), r"unknown key 'session.colour'"),
    (GOOD.replace("seed = 3", "seed = 3\nspeed = 2"), r"unknown key 'source.speed'"),
    (GOOD.replace("seed = 3", 'seed = "three"'), r"key 'source.seed': expected int"),
    (GOOD.replace("seed = 3", "seed = true"), r"key 'source.seed': expected int"),
    (GOOD.replace('scenario = "urban"', 'scenario = "moon"'), r"key 'source.scenario'"),
    (GOOD.replace('kind = "synthetic"', 'kind = "lidar"'), r"key 'source.kind'"),
    (GOOD.replace("rcs_min_dbsm = -35", "rcs_min = -35"), r"unknown key 'config.accum.rcs_min'"),
    (GOOD.replace("rcs_min_dbsm = -35", 'rcs_min_dbsm = "low"'), r"key 'config.accum.rcs_min_dbsm'"),
    (GOOD.replace('checkpoint = "bundled"', 'checkpoint = "nope.pt"'), r"key 'model.checkpoint': file .*nope.pt"),
    (GOOD.replace('checkpoint = "bundled"', "checkpoint = 3"), r"key 'model.checkpoint'"),
    ("[session]\nname = 'x'\n", r"missing table \[source\]"),
    ("[source\n", r"not valid TOML"),
    ('[source]\nkind = "rosbag"\n', r"missing key 'source.path'"),
    ('[source]\nkind = "rosbag"\npath = "a.mcap"\nmapping = "m.toml"\n', r"key 'source.mapping': file"),
    (GOOD.replace("seed = 3", "seed = -1"), r"key 'source.seed': must be in"),
    (GOOD.replace("seed = 3", "seed = 99999999999"), r"key 'source.seed': must be in"),
    (GOOD.replace("duration_s = 2", "duration_s = nan"), r"key 'source.duration_s': must be in"),
    (GOOD.replace("duration_s = 2", "duration_s = 1e300"), r"key 'source.duration_s': must be in"),
    (GOOD.replace("duration_s = 2", "duration_s = -2"), r"key 'source.duration_s': must be in"),
    (GOOD.replace('kind = "synthetic"', 'kind = ["synthetic"]'), r"key 'source.kind'"),
    (GOOD.replace('name = "t"', 'name = " "'), r"key 'session.name': must not be empty"),
    (GOOD.replace('name = "t"', 'name = "a\\u0000b"'), r"key 'session.name': contains a NUL"),
    ('[source]\nkind = "rosbag"\npath = "a\\u0000.mcap"\n', r"key 'source.path': contains a NUL"),
    ('[source]\nkind = "rosbag"\npath = ""\n', r"key 'source.path': must not be empty"),
    (GOOD.replace("rcs_min_dbsm = -35", "rcs_min_dbsm = nan"), r"config.accum.rcs_min_dbsm"),
    (GOOD + "\n[config.accum.x]\n", r"config.accum"),
    (GOOD + "\n[config.grid]\nsize_px = 0\n", r"config.grid.size_px"),
    (GOOD + "\n[config.model]\np_occ = 1.5\n", r"config.model.p_occ"),
])
def test_bad_session_toml_names_file_and_key(tmp_path, text, match):
    d = write(tmp_path, text)
    with pytest.raises(DataError, match=match) as e:
        Session.load(d)
    assert "session.toml" in str(e.value)


def test_missing_session_file(tmp_path):
    with pytest.raises(DataError, match="no session.toml"):
        Session.load(tmp_path)


def test_missing_recording_folder_is_a_data_problem_not_an_error(tmp_path):
    s = Session.load(write(tmp_path, '[source]\nkind = "nuscenes"\ndataroot = "gone"\n'))
    assert s.data_problem is not None and "gone" in s.data_problem and "source.dataroot" in s.data_problem
    with pytest.raises(DataError, match="missing"):
        s.open_sequence()


@pytest.mark.parametrize("name", ["labels.journal", "reports", "cache"])
def test_journal_reports_and_cache_must_resolve_inside_the_session(tmp_path, name):
    """A labels.journal, reports/ or cache/ that links out of the session would have edits, kept
    reports or frame caches written elsewhere: refused when the session opens, naming the entry."""
    from radarviz.session.create import new_session

    folder = new_session(tmp_path / "s")
    outside = tmp_path / "elsewhere"
    if name == "labels.journal":
        outside.write_text("")
    else:
        outside.mkdir()
    (folder / name).symlink_to(outside)
    with pytest.raises(DataError, match=f"{name}: {name} resolves to .*elsewhere, outside the session folder"):
        Session.load(folder)
    (folder / name).unlink()
    inside = folder / f"real-{name}"
    inside.mkdir() if name != "labels.journal" else inside.write_text("")
    (folder / name).symlink_to(inside)  # a link that stays inside is fine
    assert Session.load(folder).dir == folder.resolve()
