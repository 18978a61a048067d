import os

import pytest

from core.errors import DataError
from radarviz.labelling.journal import LabelStore
from radarviz.session import create as sc
from radarviz.session import state as ss


def test_state_roundtrip(tmp_path):
    st = ss.StateFile(tmp_path)
    st.update(frame=4, checkpoint="bundled")
    st.update_section("thresholds", p_occ=0.4)
    st.update_section("layers", radar={"visible": False})
    assert ss.load_state(tmp_path) == {"frame": 4, "checkpoint": "bundled", "thresholds": {"p_occ": 0.4},
                                       "layers": {"radar": {"visible": False}}}


def test_crash_between_write_and_replace_keeps_old_file(tmp_path, monkeypatch):
    ss.save_state(tmp_path, {"frame": 1})

    def boom(a, b):
        raise OSError(5, "simulated crash")

    monkeypatch.setattr(ss.os, "replace", boom)
    with pytest.raises(DataError, match="cannot write"):
        ss.save_state(tmp_path, {"frame": 2})
    monkeypatch.undo()
    assert ss.load_state(tmp_path) == {"frame": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["state.toml"]  # no temp left behind


def test_leftover_temp_is_ignored(tmp_path):
    ss.save_state(tmp_path, {"frame": 3})
    (tmp_path / ".state.toml.999.1.tmp").write_text("frame = ")  # a torn temp from a killed process
    assert ss.load_state(tmp_path) == {"frame": 3}
    ss.save_state(tmp_path, {"frame": 5})
    assert ss.load_state(tmp_path)["frame"] == 5


def test_fsync_before_replace(tmp_path, monkeypatch):
    calls = []
    real_fsync, real_replace = os.fsync, os.replace
    monkeypatch.setattr(ss.os, "fsync", lambda fd: (calls.append("fsync"), real_fsync(fd))[1])
    monkeypatch.setattr(ss.os, "replace", lambda a, b: (calls.append("replace"), real_replace(a, b))[1])
    ss.save_state(tmp_path, {"frame": 1})
    assert calls.index("fsync") < calls.index("replace")


def test_bad_state_files(tmp_path):
    (tmp_path / "state.toml").write_text("frame = [")
    with pytest.raises(DataError, match="state.toml: not valid TOML"):
        ss.load_state(tmp_path)
    (tmp_path / "state.toml").write_text("bogus = 1")
    with pytest.raises(DataError, match="unknown key 'bogus'"):
        ss.load_state(tmp_path)
    (tmp_path / "state.toml").write_text('frame = "x"')
    with pytest.raises(DataError, match="key 'frame': expected int"):
        ss.load_state(tmp_path)


def test_new_and_save_as(tmp_path, world):
    a = sc.new_session(tmp_path / "a", source={"kind": "rosbag", "path": "bag.mcap"})
    (a / "bag.mcap").write_text("x")
    with pytest.raises(DataError, match="already exists"):
        sc.new_session(a)
    (a / "runs" / "j1").mkdir(parents=True)
    (a / "runs" / "j1" / "model.pt").write_text("w")
    ss.save_state(a, {"frame": 2, "checkpoint": "runs/j1/model.pt"})
    s = LabelStore(a, world)
    s.resize(0, "f0:b0", [2, 2, 2])
    s.close()
    b = sc.save_as(a, tmp_path / "sub" / "b")
    import tomllib
    doc = tomllib.loads((b / "session.toml").read_text())
    assert doc["session"]["name"] == "b"
    assert (b / doc["source"]["path"]).resolve() == (a / "bag.mcap").resolve()
    st = ss.load_state(b)
    assert (b / st["checkpoint"]).resolve() == (a / "runs/j1/model.pt").resolve()
    s2 = LabelStore(b, world)
    assert s2.corrected(0).boxes.size[0].tolist() == [2, 2, 2]
    with pytest.raises(DataError, match="already exists"):
        sc.save_as(a, b)
    with pytest.raises(DataError, match="not a session folder"):
        sc.save_as(tmp_path / "nothing", tmp_path / "c")


def test_sessions_root_refuses_paths_that_escape(tmp_path):
    root = tmp_path / "root"
    a = sc.new_session(root / "a")
    outside = tmp_path / "outside"
    outside.mkdir()
    (root / "link").symlink_to(outside)
    for bad in ("../escaped", str(tmp_path / "elsewhere"), "link/x", "a/../../escaped", "", str(root)):
        with pytest.raises(DataError, match="sessions root|no folder given"):
            sc.new_session_dest(root, bad)
        with pytest.raises(DataError, match="sessions root|no folder given"):
            sc.save_as(a, bad, root=root)
        with pytest.raises(DataError, match="sessions root|no folder given"):
            sc.new_session(bad, root=root)
        with pytest.raises(DataError, match="sessions root|no folder given"):
            sc.existing_session(root, bad)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["outside", "root"]
    assert list(outside.iterdir()) == []
    # inside the root: relative names are taken from the root, `..` that stays inside is fine
    assert sc.new_session_dest(root, "b") == (root / "b").resolve()
    assert sc.save_as(a, "a/../b", root=root) == (root / "b").resolve()
    assert sc.existing_session(root, str(root / "b")) == (root / "b").resolve()


def test_sessions_root_refuses_existing_non_session_folders(tmp_path):
    root = tmp_path
    a = sc.new_session(root / "a")
    (root / "thesis").mkdir()
    (root / "thesis" / "ch1.tex").write_text("keep")
    with pytest.raises(DataError, match="exists and is not a session folder"):
        sc.save_as(a, "thesis", root=root)
    with pytest.raises(DataError, match="exists and is not a session folder"):
        sc.new_session("thesis", root=root)
    with pytest.raises(DataError, match="is not a session folder"):
        sc.existing_session(root, "thesis")
    with pytest.raises(DataError, match="does not exist"):
        sc.existing_session(root, "nothing")
    with pytest.raises(DataError, match="a session already exists here"):
        sc.new_session_dest(root, "a")
    assert [p.name for p in (root / "thesis").iterdir()] == ["ch1.tex"]


@pytest.mark.parametrize("text, key", [
    ("[thresholds]\n\"accum.window_s\" = -1.0\n", "thresholds.accum.window_s"),
    ("[thresholds]\n\"model.p_occ\" = nan\n", "thresholds.model.p_occ"),
    ("[thresholds]\n\"model.p_occ\" = \"high\"\n", "thresholds.model.p_occ"),
    ("[thresholds]\n\"model.free_split\" = [0.9, 0.1, 3.0]\n", "thresholds.model.free_split"),
    ("[thresholds]\n\"grid.size_px\" = 0\n", "thresholds.grid.size_px"),
    ("frame = 99\n", "frame"),
    ("frame = -1\n", "frame"),
    ("[layers.radar]\nopacity = 2.0\n", "layers.radar.opacity"),
    ("[layers.radar]\nvisible = 1\n", "layers.radar.visible"),
    ("[layers.radar]\ncolor_by = \"smell\"\n", "layers.radar.color_by"),
    ("[layers]\nradar = 3\n", "layers.radar"),
])
def test_check_state_names_file_and_key(tmp_path, text, key):
    from core.config import Config

    (tmp_path / "state.toml").write_text(text)
    with pytest.raises(DataError, match=f"state.toml: .*{key}"):
        data = ss.load_state(tmp_path)
        ss.check_state(data, tmp_path / "state.toml", Config(), n_frames=10,
                       layers={"radar": {"visible": bool, "opacity": float, "color_by": ("sensor", "doppler")}})


def test_check_state_applies_good_thresholds(tmp_path):
    from core.config import Config

    (tmp_path / "state.toml").write_text('frame = 3\n[thresholds]\n"accum.window_s" = 0.8\n'
                                         '"model.score_thresholds" = [0.3, 0.4, 0.5]\n'
                                         '[layers.unknown_layer]\nvisible = false\n')
    cfg = ss.check_state(ss.load_state(tmp_path), tmp_path / "state.toml", Config(), n_frames=10, layers={})
    assert cfg.accum.window_s == 0.8 and cfg.model.score_thresholds == (0.3, 0.4, 0.5)


def test_keep_bad_state_never_replaces_a_file(tmp_path):
    (tmp_path / "state.toml").write_text("frame = [")
    first = ss.keep_bad_state(tmp_path)
    assert first.name.startswith("state.toml.bad-") and first.read_text() == "frame = ["
    (tmp_path / "state.toml").write_text("frame = {")
    second = ss.keep_bad_state(tmp_path)
    assert second != first and second.read_text() == "frame = {" and first.read_text() == "frame = ["
    assert not (tmp_path / "state.toml").exists()
