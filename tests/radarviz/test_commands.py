import json
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from core import geometry
from core.errors import DataError
from radarviz import cli
from radarviz.labelling import export as ex


def test_export_json_roundtrip_via_cli(labelled, tmp_path):
    d, seq = labelled
    out = tmp_path / "o" / "labels.json"
    assert cli.main(["export-labels", str(d), "--format", "json", "--output", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "radarviz-label-corrections/1"
    assert doc["deleted"] == ["f0:b2"]
    f2 = doc["frames"][2]["boxes"]
    assert [b["ignore"] for b in f2] == [False, True, False]
    assert all(b["size"] == pytest.approx([5.0, 2.1, 1.7]) for fr in doc["frames"] for b in fr["boxes"]
               if b["track_id"] == 7)
    assert [b["edited"] for b in f2] == [True, True, False]
    back = ex.load_labels_json(out)
    assert len(back[0]) == 2 and len(back[1]) == 3
    assert back[2].ignore.tolist() == [False, True, False]


def test_export_nuscenes_table(labelled, tmp_path):
    d, seq = labelled
    out = tmp_path / "ann.json"
    assert cli.main(["export-labels", str(d), "--format", "nuscenes", "--output", str(out)]) == 0
    rows = json.loads(out.read_text())
    car = [r for r in rows if r["instance_token"] == "fake-track-7"]
    assert len(car) == 4
    assert car[0]["prev"] == "" and car[0]["next"] == car[1]["token"] and car[1]["prev"] == car[0]["token"]
    assert car[0]["size"] == pytest.approx([2.1, 5.0, 1.7])  # width, length, height
    # world-frame translation: the object is fixed in the world
    np.testing.assert_allclose([r["translation"] for r in car], [[20.0, 3.0, 0.8]] * 4, atol=1e-4)
    yaw = [float(geometry.yaw_of(geometry.quat_to_rot(np.array(r["rotation"])))) for r in car]
    np.testing.assert_allclose(yaw, 0.3, atol=1e-5)
    assert car[0]["category_name"] == "vehicle.car"
    assert sum(r["radarviz_ignore"] for r in rows) == 1


def test_load_labels_json_errors(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{")
    with pytest.raises(DataError, match="x.json: not valid JSON"):
        ex.load_labels_json(p)
    p.write_text("{}")
    with pytest.raises(DataError, match="key 'format'"):
        ex.load_labels_json(p)


def test_session_cli_new_and_save_as(tmp_path, capsys):
    a = tmp_path / "a"
    assert cli.main(["session", "new", str(a), "--scenario", "highway", "--seed", "3"]) == 0
    doc = tomllib.loads((a / "session.toml").read_text())
    assert doc["source"] == {"kind": "synthetic", "scenario": "highway", "seed": 3, "duration_s": 20.0,
                             "rig": "paper8", "lidar_beams": 32}
    assert cli.main(["session", "new", str(a)]) == 2
    assert "already exists" in capsys.readouterr().err
    (a / "labels.journal").write_text('{"seq":1,"time":1.0,"kind":"undo"}\n')
    assert cli.main(["session", "save-as", str(a), str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "labels.journal").read_text() == (a / "labels.journal").read_text()
    assert cli.main(["session", "new", str(tmp_path / "c"), "--like", str(a)]) == 0
    c = tomllib.loads((tmp_path / "c" / "session.toml").read_text())
    assert c["source"]["scenario"] == "highway" and c["session"]["name"] == "c"
    assert not (tmp_path / "c" / "labels.journal").exists()
    assert cli.main(["session", "save-as", str(tmp_path / "none"), str(tmp_path / "d")]) == 2


def test_export_onto_existing_output_needs_overwrite_and_our_file(labelled, tmp_path, capsys):
    d, seq = labelled
    theirs = tmp_path / "thesis.json"
    theirs.write_text('{"chapter": 1}')
    for fmt in ("json", "nuscenes"):
        assert cli.main(["export-labels", str(d), "--format", fmt, "--output", str(theirs)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "thesis.json" in err and "--overwrite" in err
        assert cli.main(["export-labels", str(d), "--format", fmt, "--output", str(theirs), "--overwrite"]) == 2
        assert "not a labels file radarviz wrote" in capsys.readouterr().err
        assert theirs.read_text() == '{"chapter": 1}'
    ours = tmp_path / "ours.json"
    assert cli.main(["export-labels", str(d), "--format", "json", "--output", str(ours)]) == 0
    assert cli.main(["export-labels", str(d), "--format", "json", "--output", str(ours)]) == 2
    assert cli.main(["export-labels", str(d), "--format", "json", "--output", str(ours), "--overwrite"]) == 0
    table = tmp_path / "table.json"
    assert cli.main(["export-labels", str(d), "--format", "nuscenes", "--output", str(table)]) == 0
    assert cli.main(["export-labels", str(d), "--format", "nuscenes", "--output", str(table), "--overwrite"]) == 0


def test_export_nuscenes_folder_replaces_only_our_folder(labelled, tmp_path, capsys):
    d, seq = labelled
    theirs = tmp_path / "data"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("keep me")
    assert cli.main(["export-labels", str(d), "--format", "nuscenes", "--output", str(theirs)]) == 2
    assert cli.main(["export-labels", str(d), "--format", "nuscenes", "--output", str(theirs), "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "not a folder radarviz wrote" in err and str(theirs) in err
    assert sorted(p.name for p in theirs.iterdir()) == ["notes.txt"]
    afile = tmp_path / "plain"
    afile.write_text("x")
    assert cli.main(["export-labels", str(d), "--format", "nuscenes", "--output", str(afile)]) == 2
    assert "FileExistsError" not in capsys.readouterr().err and afile.read_text() == "x"


def test_export_refuses_non_finite_labels(labelled, tmp_path, monkeypatch):
    d, seq = labelled
    real = seq.world.__call__

    class Inf:
        n = seq.world.n

        def __call__(self, i):
            b, T = real(i)
            b.center[0, 0] = np.inf
            return b, T

    seq.world = Inf()
    out = tmp_path / "x.json"
    with pytest.raises(DataError, match="frame 0, label f0:b0: a non-finite"):
        ex.write_labels(d, "json", out)
    assert not out.exists()


def test_session_cli_keeps_to_the_sessions_root(tmp_path, capsys):
    a = tmp_path / "root" / "a"
    assert cli.main(["session", "new", str(a)]) == 0
    out = tmp_path / "elsewhere"
    assert cli.main(["session", "save-as", str(a), str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "outside the sessions root" in err and err.count("\n") == 0 and not out.exists()
    assert cli.main(["session", "new", str(out), "--like", str(a)]) == 2
    assert not out.exists()
    assert cli.main(["session", "save-as", str(a), str(out), "--sessions-root", str(tmp_path)]) == 0
    (tmp_path / "root" / "data").mkdir()
    assert cli.main(["session", "new", str(tmp_path / "root" / "data")]) == 2
    assert "not a session folder" in capsys.readouterr().err


def test_serve_passes_sessions_root_to_the_session_tab(tmp_path, monkeypatch):
    import argparse

    from radarviz.commands import serve

    p = argparse.ArgumentParser()
    serve.add_arguments(p)
    assert p.parse_args([]).sessions_root is None
    args = p.parse_args(["--session", str(tmp_path / "s"), "--sessions-root", str(tmp_path)])
    assert args.sessions_root == str(tmp_path)
    seen = {}

    class FakeApp:
        pipeline, problem, url, token, exposure_warning = object(), None, "http://127.0.0.1:0", None, None

        def __init__(self, *a, **kw):
            seen.update(kw)

        def start(self):
            raise KeyboardInterrupt  # stop before serving

        def stop(self):
            pass

    import radarviz.app
    import radarviz.session
    from core.config import Config

    # a loaded session has a config (serve checks its memory estimate before the app is built)
    monkeypatch.setattr(radarviz.session.Session, "load", classmethod(
        lambda cls, d: SimpleNamespace(name="s", dir=d, config=Config(), toml_path=Path(d) / "session.toml")))
    monkeypatch.setattr(radarviz.app, "App", FakeApp)
    with pytest.raises(KeyboardInterrupt):
        serve.run(args)
    assert seen["sessions_root"] == str(tmp_path)


def test_eval_frame_stride_and_its_old_spelling(capsys):
    import argparse

    from core import evaluate

    p = argparse.ArgumentParser()
    evaluate.add_arguments(p)
    base = ["--checkpoint", "bundled", "--data", "fake", "--out", "x"]
    assert p.parse_args(base + ["--frame-stride", "4"]).every == 4
    assert capsys.readouterr().err == ""
    assert p.parse_args(base + ["--every", "3"]).every == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--every is now --frame-stride" in err
