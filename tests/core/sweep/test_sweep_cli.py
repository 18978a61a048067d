"""radarviz sweep: the folder, equality with radarviz eval at the checkpoint's own value per stage,
only the fed stage recomputed, the disk cache, and the bad-input paths."""

import json
import math

import numpy as np
import pytest
import torch

import core.evaluate as ev
from core.config import Config, Grid, ModelConfig
from core.errors import DataError
from core.fsio import OWNED_MARKER
from core.model import NVRadarNet, save_checkpoint
from core.sources.synthetic.tiny import tiny_sequence
from core.sweep import Cancelled, best_of, read_sweep, sweep
from core.types import CLASS_NAMES
from radarviz.cli import main as cli

N_FRAMES = 2
CFG = Config(grid=Grid(size_px=64, extent_m=32.0),
             model=ModelConfig(width=0.125, input_size=64, score_thresholds=(0.1, 0.1, 0.1)))


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A tiny checkpoint, a tiny drive served as "fake:a", and radarviz eval's report run on it."""
    tmp = tmp_path_factory.mktemp("sweep")
    torch.manual_seed(0)
    ckpt = tmp / "tiny.pt"
    net = NVRadarNet(CFG.model)
    with torch.no_grad():  # the init says "background" everywhere; this net fires on many pixels
        net.cls_head.bias.zero_()
        net.cls_head.weight.mul_(30.0)
    save_checkpoint(ckpt, net, CFG)
    seqs = {"fake:a": tiny_sequence(1.0, seed=4)}

    def open_data(spec):
        if spec not in seqs:
            raise DataError("unknown test source", path=spec)
        return seqs[spec], spec
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ev, "open_data", open_data)
        out = tmp / "rep"
        assert cli(["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(out),
                    "--frames", str(N_FRAMES)]) == 0
        yield ckpt, seqs, json.loads((out / "report.json").read_text())["runs"][0]


@pytest.fixture
def ckpt(world):
    return world[0]


@pytest.fixture
def drive(world):
    return world[1]


@pytest.fixture
def eval_run(world):
    return world[2]


def _sweep(tmp_path, ckpt, name, values, *extra):
    out = tmp_path / f"sw-{name}"
    rc = cli(["sweep", "--checkpoint", str(ckpt), "--data", "fake:a", "--param", name, f"--values={values}",
              "--out", str(out), "--frames", str(N_FRAMES), *extra])
    assert rc == 0
    return out, read_sweep(out)


@pytest.mark.parametrize("name,values,own", [
    ("model.score_thresholds.vehicle", "0.07,0.1,0.3", 0.1),
    ("labels.min_radar_points", "0,4,9", 4),
    ("model.p_occ", "0.3,0.5", 0.5),
    ("accum.rcs_min_dbsm", "-40,-5", -40.0),
])
def test_own_value_equals_eval(tmp_path, ckpt, drive, eval_run, capsys, name, values, own):
    out, rec = _sweep(tmp_path, ckpt, name, values)
    assert rec["format"] == "radarviz-sweep/1" and rec["param"] == name and rec["current"] == own
    assert (out / "sweep.png").stat().st_size > 1000 and (out / OWNED_MARKER).is_file()
    assert f"sweep: {out}" in capsys.readouterr().out
    at = rec["metrics"][rec["values"].index(own)]
    assert set(eval_run) <= set(at)  # the keys of an eval report run (plus "value")
    n_pred = sum(b["tp"] + b["fp"] for c in eval_run["detection"]["counts"].values() for b in c.values())
    assert n_pred > 0  # not a comparison of two empty tables
    assert at["detection"] == eval_run["detection"]
    assert at["freespace"] == eval_run["freespace"]
    assert at["n_frames"] == eval_run["n_frames"] == N_FRAMES
    best = rec["best"]
    assert best["metric_name"] and (best["value"] in rec["values"] or (best["value"] is None and best["metric"] is None))


def test_values_change_what_they_feed(ckpt, drive):
    model, cfg, _ = ev.load_model(str(ckpt))
    plan, fwd = _plan(drive["fake:a"]), ev.make_forward(model)
    _, cache = sweep(fwd, plan, cfg, "labels.min_radar_points", [4], min_score=0.05)
    labels = np.concatenate([p.label for p in cache.preds])
    k = int(np.bincount(labels, minlength=3).argmax())  # the class the untrained net predicts most
    scores = np.concatenate([p.score[p.label == k] for p in cache.preds])
    assert len(scores) > 10 and len(np.unique(scores)) > 10
    values = [float(v) for v in np.quantile(scores, [0.1, 0.5, 0.9])]
    cls = CLASS_NAMES[k]
    runs, _ = sweep(fwd, plan, cfg, f"model.score_thresholds.{cls}", values, min_score=0.05, cache=cache)
    kept = [sum(c["tp"] + c["fp"] for c in r["detection"]["counts"][cls].values()) for r in runs]
    assert kept == sorted(kept, reverse=True) and kept[0] > kept[-1]
    # AP and free space do not depend on the operating point
    assert len({json.dumps(r["detection"]["ap"]) for r in runs}) == 1
    assert all(r["freespace"] is cache.freespace for r in runs)
    runs, _ = sweep(fwd, plan, cfg, "labels.min_radar_points", [0, 2, 50], min_score=0.05, cache=cache)
    k = [r["labels"]["kept"] for r in runs]
    assert k == sorted(k, reverse=True) and k[0] > k[-1]
    assert all(r["labels"]["kept"] + r["labels"]["dropped"] == r["labels"]["total"] for r in runs)
    runs, _ = sweep(fwd, plan, cfg, "model.p_occ", [0.05, 0.95], min_score=0.05)
    assert runs[0]["freespace"]["rdm_mae"] != runs[1]["freespace"]["rdm_mae"]
    assert json.dumps(runs[0]["detection"]) == json.dumps(runs[1]["detection"])  # NaN != NaN in a dict compare


def _plan(seq, n=N_FRAMES):
    return [(seq, "fake:a", [i for i in range(n) if seq[i].boxes is not None])]


def _counting_forward(model):
    fwd = ev.make_forward(model)
    calls = []

    def f(x):
        calls.append(1)
        return fwd(x)
    return f, calls


def test_only_the_fed_stage_reruns_the_network(ckpt, drive):
    model, cfg, _ = ev.load_model(str(ckpt))
    plan = _plan(drive["fake:a"], 1)
    n = len(plan[0][2])
    for name, values, expected in [("model.score_thresholds.cyclist", [0.2, 0.4, 0.6], n),
                                   ("labels.filter_range_m", [5.0, 70.0], n),
                                   ("model.p_occ", [0.4, 0.6], n),
                                   ("accum.window_s", [0.2, 0.5], 2 * n)]:
        f, calls = _counting_forward(model)
        runs, _ = sweep(f, plan, cfg, name, values, min_score=0.05)
        assert len(calls) == expected, name
        assert [r["value"] for r in runs] == values
    # a cache from an earlier pass is reused as is: no network at all
    f, calls = _counting_forward(model)
    _, cache = sweep(f, plan, cfg, "model.score_thresholds.vehicle", [0.3], min_score=0.05)
    f2, calls2 = _counting_forward(model)
    runs, _ = sweep(f2, plan, cfg, "model.score_thresholds.vehicle", [0.3], min_score=0.05, cache=cache)
    assert calls2 == [] and len(runs) == 1


def test_cancel_and_progress(ckpt, drive):
    model, cfg, _ = ev.load_model(str(ckpt))
    seen = []
    with pytest.raises(Cancelled):
        sweep(ev.make_forward(model), _plan(drive["fake:a"], 1), cfg, "accum.rcs_min_dbsm", [-40.0, -10.0],
              min_score=0.05, progress=lambda i, n: seen.append((i, n)), cancel=lambda: len(seen) >= 2)
    assert seen == [(0, 2), (1, 2)]


def test_disk_cache_reuses_the_network_pass(tmp_path, ckpt, drive, capsys, monkeypatch):
    cache = tmp_path / "cache"
    _, first = _sweep(tmp_path, ckpt, "model.score_thresholds.pedestrian", "0.3,0.5", "--cache", str(cache))
    assert len(list(cache.glob("*.npz"))) == 1 and first["meta"]["base_pass_cached"] is False
    with np.load(next(cache.glob("*.npz"))) as z:  # the one matching the thresholds are counted from
        assert {f"match{c}_pred_score" for c in range(len(CLASS_NAMES))} <= set(z.files)
    real, calls, made = ev.make_forward, [], []

    def counting(*a, **k):
        made.append(1)
        fwd = real(*a, **k)

        def f(x):
            calls.append(1)
            return fwd(x)
        f.session = fwd.session
        return f
    monkeypatch.setattr(ev, "make_forward", counting)
    seq, reads = drive["fake:a"], []
    real_item = type(seq).__getitem__
    monkeypatch.setattr(type(seq), "__getitem__", lambda self, i: reads.append(i) or real_item(self, i))
    (tmp_path / "sw-model.score_thresholds.pedestrian").rename(tmp_path / "first")
    _, again = _sweep(tmp_path, ckpt, "model.score_thresholds.pedestrian", "0.3,0.5", "--cache", str(cache))
    assert again["meta"]["base_pass_cached"] is True and calls == []
    # nor is the network session loaded, and the runs still name the one that made the pass
    assert made == [] and again["metrics"][0]["session"] == first["metrics"][0]["session"] != ""
    assert reads == [] and again["metrics"][0]["frames"] == first["metrics"][0]["frames"]  # no frame read
    for a, b in zip(first["metrics"], again["metrics"]):
        assert a["detection"] == b["detection"] and a["freespace"] == b["freespace"]
    # a label sweep needs the accumulated detections too: the entry lacks them, so it is recomputed
    # and replaced by one that serves both kinds of sweep
    _sweep(tmp_path, ckpt, "labels.min_radar_points", "2,4", "--cache", str(cache))
    assert len(calls) == N_FRAMES and len(list(cache.glob("*.npz"))) == 1
    (tmp_path / "sw-model.score_thresholds.pedestrian").rename(tmp_path / "second")
    _, third = _sweep(tmp_path, ckpt, "model.score_thresholds.pedestrian", "0.3,0.5", "--cache", str(cache))
    assert len(calls) == N_FRAMES and third["metrics"][1]["detection"] == first["metrics"][1]["detection"]


@pytest.mark.parametrize("args,msg", [
    (["--param", "model.width", "--values", "1"], "is not one of"),
    (["--param", "model.score_thresholds.vehicle", "--values", "0.5,1.5"], "out of range"),
    (["--param", "labels.min_radar_points", "--values", "a"], "not a valid int"),
    (["--param", "accum.window_s", "--values", "0.5,0.5"], "appears twice"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, ckpt, drive, capsys, args, msg):
    rc = cli(["sweep", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(tmp_path / "o"), *args])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_existing_folder_needs_overwrite_and_must_be_ours(tmp_path, ckpt, drive, capsys):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("x")
    rc = cli(["sweep", "--checkpoint", str(ckpt), "--data", "fake:a", "--param", "model.p_occ", "--values", "0.5",
              "--out", str(foreign), "--overwrite", "--frames", "1"])
    assert rc == 2 and "not a folder radarviz wrote" in capsys.readouterr().err
    assert (foreign / "keep.txt").read_text() == "x"


def test_best_of_skips_nan_and_follows_the_goal():
    def run(v, f_tp, mae):
        c = {"0-10": {"tp": f_tp, "fp": 1, "fn": 1}}
        return {"value": v, "detection": {"counts": {"vehicle": c}}, "freespace": {"rdm_mae": mae}}
    runs = [run(0.1, 1, 3.0), run(0.2, 5, math.nan), run(0.3, 2, 1.0)]
    assert best_of("model.score_thresholds.vehicle", runs)["value"] == 0.2
    b = best_of("model.p_occ", runs)
    assert b["value"] == 0.3 and b["goal"] == "min" and b["metric"] == 1.0
    assert np.isnan(best_of("model.p_occ", [run(0.1, 1, math.nan)])["metric"])
