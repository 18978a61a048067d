"""Corrected labels reach jobs: edits -> export-labels JSON -> core.sources.relabel -> train / eval --labels."""

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from core.config import Config, Grid, ModelConfig, TrainConfig
from core.data import FrameDataset, prepare_frame
from core.errors import DataError
from core.labels.propagate import Reason, propagate
from core.labels.targets import make_targets
from core.sources import open_source, parse_spec
from core.sources.relabel import FORMAT_ID, load_corrected_labels, with_labels
from radarviz import cli, jobs
from radarviz.labelling import export as ex
from radarviz.labelling.journal import LabelStore

SPEC = "synthetic:highway:seed=1,duration_s=1.0"  # 10 frames, ~0.3 s to generate
CFG = Config(grid=Grid(size_px=64, extent_m=32.0), model=ModelConfig(width=0.125, input_size=64),
             train=TrainConfig(batch_size=1, workers=0, log_every=1, ckpt_every=1000, warmup_steps=1,
                               precision="fp32", channels_last=False))


@pytest.fixture(scope="module")
def seq():
    return open_source(parse_spec(SPEC))


def _near_box(boxes, extent=30.0):
    """Index of a box inside the 64 px grid with some radar support (a box the targets can see)."""
    d = np.abs(boxes.center[:, :2]).max(axis=1)
    return int(np.argmin(np.where(d < extent, -boxes.num_radar_pts, 1e9)))


@pytest.fixture
def edited(tmp_path, seq):
    """A session folder with a journal: frame 0 box j ignored, frame 1 box 0 resized, frame 2 box 0 deleted."""
    store = LabelStore(tmp_path / "session", ex.frame_source(seq))
    j = _near_box(seq[0].boxes)
    store.flag("ignore", 0, f"f0:b{j}")
    store.resize(1, "f1:b0", [6.5, 2.4, 1.9])
    store.flag("delete", 2, "f2:b0")
    doc = ex.to_json_doc("s", seq, store)
    store.close()
    path = tmp_path / "labels.json"
    path.write_text(json.dumps(doc))
    return SimpleNamespace(path=path, doc=doc, j=j, store_dir=tmp_path / "session")


def test_roundtrip_edits_to_labelled_sequence(seq, edited):
    labels = load_corrected_labels(edited.path)
    assert ex.load_labels_json(edited.path).keys() == labels.keys() == set(range(len(seq)))
    assert labels.sequence == seq.name
    ls = with_labels(seq, labels)
    assert len(ls) == len(seq) and ls.name == seq.name and ls.sensors is seq.sensors
    np.testing.assert_array_equal(ls.times, seq.times)
    r0, r1 = seq.radar_between(0.0, 0.5), ls.radar_between(0.0, 0.5)
    np.testing.assert_array_equal(r0.xyz, r1.xyz)
    b0 = ls[0].boxes
    assert b0.ignore.tolist() == [k == edited.j for k in range(len(seq[0].boxes))]
    assert not seq[0].boxes.ignore.any()  # the source itself is untouched
    np.testing.assert_allclose(ls[1].boxes.size[0], [6.5, 2.4, 1.9], atol=1e-6)
    assert not np.allclose(seq[1].boxes.size[0], [6.5, 2.4, 1.9])
    assert len(ls[2].boxes) == len(seq[2].boxes) - 1
    np.testing.assert_allclose(ls[2].boxes.center, seq[2].boxes.center[1:], atol=1e-5)
    np.testing.assert_allclose(ls[3].boxes.center, seq[3].boxes.center, atol=1e-5)


def test_ignored_label_is_an_ignore_region_not_a_target(seq, edited):
    ls = with_labels(seq, load_corrected_labels(edited.path))
    d = prepare_frame(ls, 0, CFG)
    j = edited.j
    assert d["boxes_ignore"][j] and not d["kept"][j]
    from core.preprocess import accumulate
    prop = propagate(ls[0].boxes, accumulate(ls, 0, CFG.accum), CFG.labels)
    assert prop.reason[j] == Reason.IGNORED
    from core.data import _boxes_from
    t = make_targets(_boxes_from(d), CFG.grid, freespace=d["occ"], kept=d["kept"])
    r, c = CFG.grid.xy_to_rc(*ls[0].boxes.center[j, :2])
    r, c = int(r) // 4, int(c) // 4
    assert t.ignore[r, c] and t.obj[r, c] < 0
    e = prepare_frame(seq, 0, CFG)
    t_src = make_targets(_boxes_from(e), CFG.grid, freespace=e["occ"], kept=e["kept"])
    assert not t_src.ignore[r, c]  # without the mark the same place is not ignored


def test_frame_cache_keys_on_the_corrected_boxes(seq, tmp_path, edited):
    doc = dict(edited.doc, frames=edited.doc["frames"][:1])  # only frame 0 relabelled
    p = tmp_path / "one.json"
    p.write_text(json.dumps(doc))
    plain = FrameDataset([seq], CFG, cache_dir=tmp_path / "c")
    a = FrameDataset([seq], CFG, cache_dir=tmp_path / "c", labels={0: load_corrected_labels(p)})
    assert a.cache_path(0) != plain.cache_path(0)
    assert a.cache_path(1) == plain.cache_path(1)  # unlisted frames reuse the plain cache
    doc["frames"][0]["boxes"][0]["size"] = [9.0, 3.0, 2.0]
    p.write_text(json.dumps(doc))
    b = FrameDataset([seq], CFG, cache_dir=tmp_path / "c", labels={0: load_corrected_labels(p)})
    assert b.cache_path(0) not in (a.cache_path(0), plain.cache_path(0))
    assert b[0]["targets"] is not None and b.raw(0)["boxes_size"][0].tolist() == [9.0, 3.0, 2.0]


def test_train_and_eval_jobs_pass_labels(tmp_path, edited, monkeypatch):
    """The app's job argv (jobs.prepare_train / prepare_eval) run in-process: --labels is used."""
    (sd := tmp_path / "sess").mkdir()
    (sd / "session.toml").write_text('[session]\nname = "s"\n[source]\nkind = "synthetic"\nscenario = "highway"\n'
                                     'seed = 1\nduration_s = 1.0\n')
    submitted = []

    class Runner:
        session_dir = sd

        def new_job_dir(self, kind):
            d = sd / kind
            d.mkdir()
            return kind, d

        def submit(self, kind, argv, **kw):
            submitted.append(argv)
            return argv

    src = {"kind": "synthetic", "scenario": "highway", "seed": 1, "duration_s": 1.0}
    argv = jobs.prepare_train(Runner(), base_config=CFG, source=src, preset="quick demo", labels_doc=edited.doc,
                              n_frames=10, steps=2)
    assert argv[argv.index("--labels") + 1] == str(sd / "train" / "labels.json")
    seen = []
    orig = FrameDataset.raw

    def spy(self, i):
        d = orig(self, i)
        seen.append((self.items[i], d["boxes_ignore"].copy()))
        return d
    monkeypatch.setattr(FrameDataset, "raw", spy)
    assert cli.main(argv[3:]) == 0  # python -m radarviz.cli <argv>
    model = sd / "train" / "out" / "model.pt"
    assert model.is_file()
    assert any(fi == 0 and ign[edited.j] for (si, fi), ign in seen)  # frame 0 trained with the ignore mark

    import core.evaluate as ev
    frames_seen = []
    orig_eval = ev.evaluate_frames

    def spy_eval(forward, frames, cfg, **kw):
        frames = list(frames)
        frames_seen.extend(frames)
        return orig_eval(forward, frames, cfg, **kw)
    monkeypatch.setattr(ev, "evaluate_frames", spy_eval)
    argv = jobs.prepare_eval(Runner(), checkpoint=str(model), session_dir=sd, preset="quick demo", n_frames=10,
                             labels_doc=edited.doc)
    assert "--labels" in argv
    assert cli.main(argv[3:]) == 0
    assert (sd / "eval" / "report" / "report.json").is_file()
    f0 = [f for f in frames_seen if f.index == 0]
    assert f0 and f0[0].gts.ignore.sum() >= 1
    src_boxes = open_source(src)[0].boxes
    # the marked box is among the ignored labels (as is whatever propagation dropped)
    assert any(np.allclose(c, src_boxes.center[edited.j, :2], atol=1.0) for c in f0[0].gts.center[f0[0].gts.ignore, :2])


def _write(p: Path, obj) -> Path:
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


@pytest.mark.parametrize("doc, match", [
    ("{", "bad.json: not valid JSON"),
    ({"format": "other"}, "not a radarviz-label-corrections/1 file"),
    ({"format": FORMAT_ID, "frames": {}}, "'frames' must be a list"),
    ({"format": FORMAT_ID, "frames": [{"boxes": []}]}, r"frames\[0\]: 'index' must be"),
    ({"format": FORMAT_ID, "frames": [{"index": 1, "boxes": []}, {"index": 1, "boxes": []}]},
     "listed twice"),
    ({"format": FORMAT_ID, "frames": [{"index": 0}]}, "missing key 'boxes'"),
    ({"format": FORMAT_ID, "frames": [{"index": 0, "boxes": [{"center": [0, 0, 0], "yaw": 0,
                                                                         "label": "car"}]}]},
     r"boxes\[0\]: missing key 'size'"),
    ({"format": FORMAT_ID, "frames": [{"index": 0, "boxes": [{"center": [0, 0, 0], "size": [1, 1, 1],
                                                                         "yaw": 0, "label": "car"}]}]},
     "label 'car' is not one of"),
    ({"format": FORMAT_ID, "frames": [{"index": 0, "boxes": [{"center": [0, 0], "size": [1, 1, 1],
                                                                         "yaw": 0, "label_id": 0}]}]},
     "'center' must be 3 numbers"),
    ({"format": FORMAT_ID, "frames": [{"index": 0, "boxes": [{"center": [0, 0, 0], "size": [1, 1, 1],
                                                                         "yaw": 0, "label_id": 0,
                                                                         "ignore": "yes"}]}]},
     "'ignore' must be true or false"),
])
def test_bad_label_files(tmp_path, doc, match):
    with pytest.raises(DataError, match=match):
        load_corrected_labels(_write(tmp_path / "bad.json", doc))


def test_labels_that_do_not_fit_the_sequence(tmp_path, seq, edited):
    doc = edited.doc
    with pytest.raises(DataError, match="labels.json: the labels are for sequence"):
        with_labels(seq, load_corrected_labels(_write(tmp_path / "labels.json", dict(doc, sequence="other"))))
    far = dict(doc, frames=[dict(doc["frames"][0], index=len(seq), t=99.0)])
    with pytest.raises(DataError, match="past the end"):
        with_labels(seq, load_corrected_labels(_write(tmp_path / "labels.json", far)))
    with pytest.raises(DataError, match="past the end"):
        FrameDataset([parse_spec(SPEC)], CFG, labels={0: load_corrected_labels(tmp_path / "labels.json")})
    shifted = dict(doc, frames=[dict(doc["frames"][1], t=doc["frames"][1]["t"] + 0.05)])
    with pytest.raises(DataError, match="frame 1 has t ="):
        with_labels(seq, load_corrected_labels(_write(tmp_path / "labels.json", shifted)))


def test_cli_refuses_bad_or_ambiguous_labels(tmp_path, edited, capsys):
    cfg = tmp_path / "c.toml"
    CFG.save(cfg)
    bad = _write(tmp_path / "bad.json", "{")
    base = ["train", "--config", str(cfg), "--out", str(tmp_path / "o"), "--steps", "1", "--no-progress"]
    assert cli.main(base + ["--data", SPEC, "--labels", str(bad)]) == 2
    assert "bad.json: not valid JSON" in capsys.readouterr().err
    assert cli.main(base + ["--data", SPEC, "--data", "synthetic:urban:seed=2,duration_s=1.0",
                            "--labels", str(edited.path)]) == 2
    assert "exactly one --data source, got 2" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    ev = ["eval", "--checkpoint", "bundled", "--out", str(tmp_path / "r"), "--data", SPEC]
    assert cli.main(ev + ["--labels", str(bad)]) == 2
    assert "bad.json: not valid JSON" in capsys.readouterr().err
    assert cli.main(ev + ["--data", SPEC, "--labels", str(edited.path)]) == 2
    assert "exactly one --data source, got 2" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
