"""radarviz eval: the report folder end to end on a tiny drive and tiny models, and the bad-input paths."""

import json
import warnings
from pathlib import Path

import pytest
import torch

import core.evaluate as ev
from core.config import Config, Grid, ModelConfig
from core.errors import DataError, SkippedRecordWarning, SkippedSweepWarning
from core.fsio import OWNED_MARKER
from core.model import NVRadarNet, save_checkpoint
from core.sources.synthetic.tiny import tiny_sequence
from core.types import MemorySequence, SequenceView
from radarviz.cli import main as cli

CFG = Config(grid=Grid(size_px=64, extent_m=32.0), model=ModelConfig(width=0.125, input_size=64))


@pytest.fixture
def ckpt(tmp_path):
    torch.manual_seed(0)
    p = tmp_path / "tiny.pt"
    save_checkpoint(p, NVRadarNet(CFG.model), CFG)
    return p


@pytest.fixture
def drive(monkeypatch):
    seqs = {"fake:a": tiny_sequence(1.0, seed=4)}

    def open_data(spec):
        if spec not in seqs:
            raise DataError("unknown test source", path=spec)
        return seqs[spec], spec
    monkeypatch.setattr(ev, "open_data", open_data)
    return seqs


def _leftovers(parent: Path):
    """Temp / old folders of core.fsio.atomic_dir (hidden names beside the report)."""
    return [p.name for p in parent.iterdir() if p.name.startswith(".") and (".tmp" in p.name or ".old" in p.name)]


def test_report_folder_two_checkpoints(tmp_path, ckpt, drive, capsys):
    torch.manual_seed(1)
    other = tmp_path / "other.pt"
    save_checkpoint(other, NVRadarNet(CFG.model), CFG)
    out = tmp_path / "rep"
    rc = cli(["eval", "--checkpoint", str(ckpt), "--checkpoint", str(other), "--data", "fake:a",
              "--out", str(out), "--frames", "3"])
    assert rc == 0
    stdout = capsys.readouterr().out
    prog = [ln for ln in stdout.splitlines() if ln.startswith("progress: ")]
    assert prog[-1].split()[1] == "6/6"  # 3 frames x 2 checkpoints
    assert f"report: {out}" in stdout
    data = json.loads((out / "report.json").read_text())
    assert [r["name"] for r in data["runs"]] == ["tiny 64x64", "other 64x64"]
    r = data["runs"][0]
    assert r["n_frames"] == 3
    assert set(r["detection"]["ap"]) == {"vehicle", "pedestrian", "cyclist"}
    assert set(r["freespace"]["occnet"]) == {"occupied", "free", "unobserved", "miou"}
    md = (out / "report.md").read_text()
    assert "F-score, tiny 64x64 | F-score, other 64x64" in md
    assert {"pr_curves.png", "fscore_by_range.png", "rdm_error_by_angle.png"} <= {p.name for p in out.iterdir()}
    assert _leftovers(tmp_path) == []


def test_existing_report_needs_overwrite(tmp_path, ckpt, drive, capsys):
    out = tmp_path / "rep"
    rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(out), "--frames", "1"])
    assert rc == 0 and (out / OWNED_MARKER).is_file()  # a report folder is marked as radarviz's
    capsys.readouterr()
    (out / "note.txt").write_text("old")
    rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(out), "--frames", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "exists" in err and "--overwrite" in err and len(err.strip().splitlines()) == 1
    assert (out / "note.txt").read_text() == "old"
    rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(out), "--frames", "1",
              "--overwrite"])
    assert rc == 0 and not (out / "note.txt").exists() and (out / "report.json").exists()
    assert (out / OWNED_MARKER).is_file() and _leftovers(tmp_path) == []


def test_overwrite_refuses_a_folder_radarviz_did_not_write(tmp_path, ckpt, drive, capsys):
    thesis = tmp_path / "thesis"
    (thesis / "chapters").mkdir(parents=True)
    (thesis / "chapters" / "one.tex").write_text("precious")
    rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(thesis), "--frames", "1",
              "--overwrite"])
    err = capsys.readouterr().err
    assert rc == 2 and str(thesis) in err and "not a folder radarviz wrote" in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert (thesis / "chapters" / "one.tex").read_text() == "precious"
    assert sorted(p.name for p in thesis.iterdir()) == ["chapters"] and _leftovers(tmp_path) == []
    target = tmp_path / "elsewhere"
    target.mkdir()
    (tmp_path / "link").symlink_to(target, target_is_directory=True)
    rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(tmp_path / "link"),
              "--frames", "1", "--overwrite"])
    assert rc == 2 and (tmp_path / "link").is_symlink() and target.is_dir()


def test_skipped_records_are_listed_in_the_report(tmp_path, ckpt, drive, capsys):
    base = drive["fake:a"]

    class Skipping(SequenceView):
        def frame(self, i):
            warnings.warn(SkippedSweepWarning(f"radar_front sweep at frame {i % 2}: cannot be read"), stacklevel=1)
            return self.base[i]

    def noisy(spec):
        warnings.warn(SkippedRecordWarning("sample_annotation.json token abc: zero quaternion, skipped"), stacklevel=1)
        warnings.warn(UserWarning("an ordinary warning"), stacklevel=1)
        return Skipping(base), spec

    ev.open_data = noisy  # the drive fixture's monkeypatch restores it
    out = tmp_path / "rep"
    with pytest.warns(UserWarning, match="an ordinary warning"):  # other warnings still reach the caller
        rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(out), "--frames", "3"])
    assert rc == 0
    skipped = json.loads((out / "report.json").read_text())["skipped"]
    n_frame_reads = skipped["count"] - 1
    assert n_frame_reads >= 3
    msgs = {m["message"]: m["count"] for m in skipped["messages"]}
    assert msgs["sample_annotation.json token abc: zero quaternion, skipped"] == 1
    assert set(msgs) == {"sample_annotation.json token abc: zero quaternion, skipped",
                         "radar_front sweep at frame 0: cannot be read",
                         "radar_front sweep at frame 1: cannot be read"}  # deduplicated, each counted
    assert sum(msgs.values()) == skipped["count"]
    md = (out / "report.md").read_text()
    assert f"## Skipped records\n\n{skipped['count']} records were left out" in md
    assert "- `radar_front sweep at frame 0: cannot be read` (" in md
    assert "skipped" in capsys.readouterr().err


def test_report_without_skips_says_so(tmp_path, ckpt, drive):
    out = tmp_path / "rep"
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(out), "--frames", "1"]) == 0
    assert json.loads((out / "report.json").read_text())["skipped"] == {"count": 0, "messages": []}
    assert "No records were skipped while reading the data." in (out / "report.md").read_text()


def test_checkpoint_that_does_not_load(tmp_path, drive, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    out = tmp_path / "rep"
    rc = cli(["eval", "--checkpoint", str(bad), "--data", "fake:a", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "bad.pt" in err
    assert not out.exists() and _leftovers(tmp_path) == []
    with pytest.raises(DataError, match="does not exist"):
        ev.load_model(str(tmp_path / "missing.pt"))


def test_empty_dataset_and_frames_without_labels(tmp_path, ckpt, drive, capsys):
    seq = drive["fake:a"]
    drive["fake:empty"] = MemorySequence("empty", seq.sensors, seq.radar, [], seq.pose_times, seq.pose_matrices)
    frames = [seq[i] for i in range(len(seq))]
    for f in frames:
        f.boxes = None
    drive["fake:nolabels"] = MemorySequence("nolabels", seq.sensors, seq.radar, frames, seq.pose_times,
                                            seq.pose_matrices)
    out = tmp_path / "rep"
    for spec, msg in (("fake:empty", "no frames"), ("fake:nolabels", "has labels")):
        rc = cli(["eval", "--checkpoint", str(ckpt), "--data", spec, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 2 and msg in err, err
        assert not out.exists()
    with pytest.raises(DataError, match="unknown test source"):
        ev.run(_args(ckpt, "fake:nope", out))


def _args(ckpt, data, out, **kw):
    import argparse

    p = argparse.ArgumentParser()
    ev.add_arguments(p)
    argv = ["--checkpoint", str(ckpt), "--data", data, "--out", str(out)]
    for k, v in kw.items():
        argv += [f"--{k.replace('_', '-')}", str(v)]
    return p.parse_args(argv)


def test_failure_midway_leaves_nothing(tmp_path, ckpt, drive, monkeypatch):
    out = tmp_path / "rep"

    def boom(*a, **k):
        raise RuntimeError("disk full")
    monkeypatch.setattr("core.metrics.report.write_report", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        ev.run(_args(ckpt, "fake:a", out, frames=1))
    assert not out.exists() and _leftovers(tmp_path) == []


def test_bad_spec_and_session_folder_errors(tmp_path):
    with pytest.raises(DataError, match="kind must be one of"):
        ev.open_data("bogus:thing")
    d = tmp_path / "sess"
    d.mkdir()
    with pytest.raises(DataError, match="no session.toml"):
        ev.open_data(str(d))
    (d / "session.toml").write_text("[session]\nname = 'x'\n")
    with pytest.raises(DataError, match=r"no \[source\] table"):
        ev.open_data(str(d))


def test_prepared_frames_mark_dropped_labels_ignored(drive):
    seq = drive["fake:a"]
    f = next(ev.prepared_frames(seq, CFG, [len(seq) - 1]))
    assert f.x.shape == (5, 64, 64) and f.target.shape == (32, 32)
    assert f.gts.ignore.dtype == bool and len(f.gts) <= len(seq[len(seq) - 1].boxes)


def test_precisions_give_the_same_output_dict(ckpt, drive):
    model, cfg, _ = ev.load_model(str(ckpt))
    seq = drive["fake:a"]
    frames = list(ev.prepared_frames(seq, cfg, range(len(seq) - 2, len(seq))))
    x = torch.from_numpy(frames[0].x)[None]
    ref = ev.make_forward(model, "fp32")(x)
    for prec in ("bf16", "int8"):
        out = ev.make_forward(model, prec, [f.x for f in frames])(x)
        assert {k: v.shape for k, v in out.items()} == {k: v.shape for k, v in ref.items()}
        assert all(v.dtype == torch.float32 for v in out.values())
    with pytest.raises(DataError, match="calibration"):
        ev.make_forward(model, "int8", [])


def test_precision_list_gives_one_run_each(tmp_path, ckpt, drive, capsys):
    out = tmp_path / "rep"
    rc = cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(out), "--frames", "2",
              "--frame-stride", "3", "--precision", "fp32,int8", "--calib-frames", "2"])
    assert rc == 0
    runs = json.loads((out / "report.json").read_text())["runs"]
    assert [(r["name"], r["precision"]) for r in runs] == [("tiny 64x64 fp32", "fp32"), ("tiny 64x64 int8", "int8")]
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(tmp_path / "r2"),
                "--precision", "fp16"]) == 2
    assert "each must be one of" in capsys.readouterr().err


def test_checkpoint_with_a_bad_stored_config_or_nan_weights_is_exit_2(tmp_path, ckpt, drive, capsys):
    data = torch.load(ckpt, weights_only=True)
    data["config"]["model"]["score_thresholds"] = [0.5, float("nan"), 0.5]
    torch.save(data, tmp_path / "nan_thr.pt")
    data = torch.load(ckpt, weights_only=True)
    data["state_dict"]["stem.0.weight"].view(-1)[0] = float("nan")
    torch.save(data, tmp_path / "nan_w.pt")
    for name, what in (("nan_thr.pt", "model.score_thresholds"), ("nan_w.pt", "not finite")):
        rc = cli(["eval", "--checkpoint", str(tmp_path / name), "--data", "fake:a", "--out", str(tmp_path / "rep")])
        err = capsys.readouterr().err
        assert rc == 2 and name in err and what in err and len(err.strip().splitlines()) == 1, err
        assert not (tmp_path / "rep").exists()
