"""radarviz sweep --labels FILE: corrected labels reach the sweep's counts (and its --cache key)."""

import numpy as np
import pytest
import torch

import core.evaluate as ev
from core.config import Config, Grid, LabelConfig, ModelConfig
from core.errors import DataError
from core.model import NVRadarNet, save_checkpoint
from core.sources.relabel import FrameCorrection, corrections_doc, write_corrections
from core.sources.synthetic.tiny import tiny_sequence
from core.sweep import read_sweep
from radarviz.cli import main as cli

N_FRAMES = 2
CFG = Config(grid=Grid(size_px=64, extent_m=32.0), labels=LabelConfig(min_radar_points=0),  # every label evaluated
             model=ModelConfig(width=0.125, input_size=64, score_thresholds=(0.1, 0.1, 0.1)))


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny checkpoint whose net fires on many pixels and a tiny drive served as "fake:a"."""
    tmp = tmp_path_factory.mktemp("sweep-labels")
    torch.manual_seed(0)
    ckpt = tmp / "tiny.pt"
    net = NVRadarNet(CFG.model)
    with torch.no_grad():
        net.cls_head.bias.zero_()
        net.cls_head.weight.mul_(30.0)
    save_checkpoint(ckpt, net, CFG)
    return ckpt, tiny_sequence(1.0, seed=4)


@pytest.fixture
def fake_data(world, monkeypatch):
    seq = world[1]

    def open_data(spec):
        if spec != "fake:a":
            raise DataError("unknown test source", path=spec)
        return seq, spec
    monkeypatch.setattr(ev, "open_data", open_data)
    return seq


def _labels_file(path, seq, boxes_of):
    """A radarviz-labels/1 file whose frames 0..N_FRAMES-1 carry ``boxes_of(frame index)``."""
    frames = []
    for i in range(N_FRAMES):
        b = boxes_of(i)
        frames.append(FrameCorrection(i, float(seq[i].t), seq[i].world_from_rig, b,
                                      [f"f{i}:b{j}" for j in range(len(b))], [False] * len(b)))
    doc = corrections_doc(frames, session="s", sequence=seq.name, deleted=[], journal_warnings=[])
    return write_corrections(path, doc)


def _sweep(tmp_path, ckpt, name, values, tag, *extra):
    out = tmp_path / f"sw-{tag}"
    assert cli(["sweep", "--checkpoint", str(ckpt), "--data", "fake:a", "--param", name, f"--values={values}",
                "--out", str(out), "--frames", str(N_FRAMES), *extra]) == 0
    return read_sweep(out)


def _counts(run):
    """(true positives, false positives, misses) of a sweep run over classes and range bins."""
    c = [b for cls in run["detection"]["counts"].values() for b in cls.values()]
    return sum(b["tp"] for b in c), sum(b["fp"] for b in c), sum(b["fn"] for b in c)


def test_a_deleted_label_leaves_the_label_counts(tmp_path, world, fake_data):
    ckpt, seq = world
    n0 = len(seq[0].boxes)
    assert n0 >= 2
    labels = _labels_file(tmp_path / "fix.json", seq,
                          lambda i: seq[i].boxes.select(slice(1, None)) if i == 0 else seq[i].boxes)
    plain = _sweep(tmp_path, ckpt, "labels.min_radar_points", "0,4", "plain")
    fixed = _sweep(tmp_path, ckpt, "labels.min_radar_points", "0,4", "fixed", "--labels", str(labels))
    assert fixed["meta"]["labels"] == str(labels) and plain["meta"]["labels"] is None
    for a, b in zip(plain["metrics"], fixed["metrics"]):
        assert b["labels"]["total"] == a["labels"]["total"] - 1  # the one box deleted from frame 0
    # at min_radar_points 0 every label is kept, so the deleted one is one fewer label evaluated
    tp_a, _, fn_a = _counts(plain["metrics"][0])
    assert tp_a + fn_a == plain["metrics"][0]["labels"]["total"]
    tp_b, _, fn_b = _counts(fixed["metrics"][0])
    assert tp_b + fn_b == tp_a + fn_a - 1


def test_no_labels_left_makes_every_prediction_a_false_positive(tmp_path, world, fake_data):
    ckpt, seq = world
    labels = _labels_file(tmp_path / "none.json", seq, lambda i: seq[i].boxes.select(np.zeros(0, int)))
    plain = _sweep(tmp_path, ckpt, "model.score_thresholds.vehicle", "0.05,0.1", "plain")
    fixed = _sweep(tmp_path, ckpt, "model.score_thresholds.vehicle", "0.05,0.1", "fixed", "--labels", str(labels))
    for a, b in zip(plain["metrics"], fixed["metrics"]):
        tp, fp, fn = _counts(a)
        assert tp + fn > 0 and tp + fp > 0  # the plain sweep had labels and predictions to count
        assert _counts(b) == (0, tp + fp, 0)  # the same predictions, none with a label left


def test_corrected_labels_are_another_cached_pass(tmp_path, world, fake_data):
    ckpt, seq = world
    labels = _labels_file(tmp_path / "none.json", seq, lambda i: seq[i].boxes.select(np.zeros(0, int)))
    cache = tmp_path / "cache"
    plain = _sweep(tmp_path, ckpt, "model.score_thresholds.vehicle", "0.1", "plain", "--cache", str(cache))
    fixed = _sweep(tmp_path, ckpt, "model.score_thresholds.vehicle", "0.1", "fixed", "--cache", str(cache),
                   "--labels", str(labels))
    assert fixed["meta"]["base_pass_cached"] is False and _counts(fixed["metrics"][0])[0] == 0
    again = _sweep(tmp_path, ckpt, "model.score_thresholds.vehicle", "0.1", "again", "--cache", str(cache))
    assert again["meta"]["base_pass_cached"] is True
    assert again["metrics"][0]["detection"] == plain["metrics"][0]["detection"]


def test_labels_with_two_sources_is_one_line_exit_2(tmp_path, world, fake_data, capsys):
    ckpt, seq = world
    labels = _labels_file(tmp_path / "fix.json", seq, lambda i: seq[i].boxes)
    rc = cli(["sweep", "--checkpoint", str(ckpt), "--data", "fake:a", "--data", "fake:a", "--param",
              "model.p_occ", "--values", "0.5", "--out", str(tmp_path / "o"), "--labels", str(labels)])
    err = capsys.readouterr().err
    assert rc == 2 and "exactly one --data source" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
