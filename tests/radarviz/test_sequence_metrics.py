"""radarviz.sequence_metrics: the app's whole-sequence pass equals ``radarviz eval`` on the same frames
(for A and for a checkpoint B), its running totals are exact for the frames done, a score-threshold
move reruns neither the network nor the pipeline, and a cancelled pass says so."""

import dataclasses
import json
import math
import threading
from pathlib import Path

import pytest
import torch

import core.evaluate as ev
from core.config import Config, Grid, ModelConfig
from core.errors import DataError
from core.metrics.detection import evaluate
from core.metrics.frame_stats import frame_metrics
from core.model import NVRadarNet, save_checkpoint
from core.sources.synthetic.tiny import tiny_sequence
from radarviz.cli import main as cli
from radarviz.pipeline import Params, Pipeline
from radarviz.sequence_metrics import SequenceMetrics, runs_of, with_thresholds

ROOT = Path(__file__).resolve().parents[2]
CFG = Config(grid=Grid(size_px=64, extent_m=32.0),
             model=ModelConfig(width=0.125, input_size=64, score_thresholds=(0.1, 0.1, 0.1)))


def _checkpoint(path, seed: int, gain: float, background: float = 0.0):
    torch.manual_seed(seed)
    net = NVRadarNet(CFG.model)
    with torch.no_grad():  # the init says "background" everywhere; this net fires on many pixels
        net.cls_head.bias.zero_()
        net.cls_head.bias[0] = background
        net.cls_head.weight.mul_(gain)
    save_checkpoint(path, net, CFG)
    return path


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Two tiny checkpoints, a tiny drive, and radarviz eval's report of both on every frame."""
    tmp = tmp_path_factory.mktemp("seqm")
    a, b = _checkpoint(tmp / "a.pt", 0, 30.0), _checkpoint(tmp / "b.pt", 1, 20.0, background=3.0)
    seq = tiny_sequence(1.0, seed=4)

    def open_data(spec):
        if spec != "fake:a":
            raise DataError("unknown test source", path=spec)
        return seq, spec
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ev, "open_data", open_data)
        out = tmp / "rep"
        assert cli(["eval", "--checkpoint", str(a), "--checkpoint", str(b), "--data", "fake:a", "--out", str(out)]) == 0
    runs = json.loads((out / "report.json").read_text())["runs"]
    return seq, str(a), str(b), runs, out


def _close(a, b) -> None:
    """Equal, NaN equal to NaN (report.json writes NaN as null)."""
    if isinstance(a, dict):
        assert {str(k) for k in a} == {str(k) for k in b}
        bs = {str(k): v for k, v in b.items()}
        for k, v in a.items():
            _close(v, bs[str(k)])
    elif isinstance(a, list):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            _close(x, y)
    elif isinstance(a, float) and math.isnan(a):
        assert b is None or (isinstance(b, float) and math.isnan(b))
    else:
        assert a == b, (a, b)


def _check_equal(m: dict, run: dict) -> None:
    d = run["detection"]
    for k in ("ap", "ap_by_threshold", "fscore", "counts", "n_labels", "n_frames", "map"):
        _close(m[k], d[k])


def test_whole_sequence_equals_radarviz_eval_for_a_and_b(world):
    seq, a, b, runs, _ = world
    pipe = Pipeline(seq)
    p = Params(config=CFG, checkpoint=a, precision="torch fp32", compare=(b, "torch fp32"))
    sm = SequenceMetrics(pipe)
    seen, ticks = [], []
    out = sm.run(runs_of(p), every=2, min_interval_s=0.0, on_partial=seen.append,
                 progress=lambda i, n: ticks.append((i, n)))
    assert out is not None and out.final and out.total == runs[0]["n_frames"] == len(sm.labelled())
    _check_equal(out.metrics["A"], runs[0])
    _check_equal(out.metrics["B"], runs[1])
    assert out.metrics["A"]["counts"] != out.metrics["B"]["counts"]  # two different networks
    assert ticks == [(k, out.total) for k in range(1, out.total + 1)]
    # running totals: every 2 frames, each exact for the frames done
    assert [s.done for s in seen] == list(range(2, out.total, 2)) + [out.total]
    idx = sm.labelled()
    for i in idx[:2]:  # the frame's own metrics (the Metrics panel's "this frame") on the same definitions
        for q in (p, p.b_params()):
            _close(pipe.result(i, p).metrics if q is p else pipe.result(i, p).b.metrics,
                   frame_metrics(*sm.parts(i, q), CFG.eval))
    for s in seen[:-1]:
        e = [sm.inputs(i, p) for i in idx[: s.done]]
        want = evaluate([x.preds for x in e], [x.gts for x in e], CFG.eval, score_thresholds=(0.1,) * 3)
        _close(s.metrics["A"], want)


def test_a_threshold_move_reruns_neither_the_network_nor_the_pipeline(world):
    seq, a, _, _, _ = world
    pipe = Pipeline(seq)
    p = Params(config=CFG, checkpoint=a, precision="torch fp32")
    sm = SequenceMetrics(pipe)
    first = sm.run(runs_of(p))
    calls, nets = sm.pipeline_calls, pipe.counts["network"]
    assert calls == first.total and nets == first.total
    pipe.clear()  # not even the pipeline's cache is needed
    q = with_thresholds(p, (0.3, 0.2, 0.15))
    second = sm.run(runs_of(q))
    assert sm.pipeline_calls == calls and pipe.counts["network"] == nets
    e = [sm.inputs(i, q) for i in sm.labelled()]
    _close(second.metrics["A"], evaluate([x.preds for x in e], [x.gts for x in e], CFG.eval,
                                         score_thresholds=(0.3, 0.2, 0.15)))
    assert second.metrics["A"]["counts"] != first.metrics["A"]["counts"]
    assert second.metrics["A"]["ap"] == first.metrics["A"]["ap"]
    # p_occ changes no detection key either; the RCS cut does (that frame goes through the pipeline)
    sm.run(runs_of(q.with_config(model=dataclasses.replace(q.config.model, p_occ=0.7))))
    assert sm.pipeline_calls == calls
    sm.run(runs_of(q.with_config(accum=dataclasses.replace(q.config.accum, rcs_min_dbsm=-10.0))))
    assert sm.pipeline_calls == 2 * calls


def test_cancel_and_no_network(world):
    seq, a, _, _, _ = world
    sm = SequenceMetrics(Pipeline(seq))
    cancel = threading.Event()
    cancel.set()
    p = Params(config=CFG, checkpoint=a, precision="torch fp32")
    assert sm.run(runs_of(p), cancel=cancel) is None
    assert sm.run(runs_of(dataclasses.replace(p, inference=False))) is None


@pytest.mark.slow
def test_demo_model_on_demo_frames_equals_eval():
    """The bundled model on the first demo frames (800 px): AP and counts well above zero, equal to
    core.runio.evaluate_frames (what radarviz eval runs) on the same frames."""
    from core.runio import evaluate_frames, load_model, make_forward, prepared_frames
    from radarviz.session import Session

    session = Session.load(ROOT / "sessions" / "demo")
    seq = session.open_sequence()
    model, cfg, path = load_model(str(session.checkpoint_path()))
    idx = list(range(6))
    want = evaluate_frames(make_forward(model, "fp32"), prepared_frames(seq, cfg, idx), cfg)["detection"]
    p = Params(config=cfg, checkpoint=str(path), precision="torch fp32")
    out = SequenceMetrics(Pipeline(seq)).run(runs_of(p), indices=idx)
    assert want["ap"]["vehicle"] > 0.3 and sum(v["tp"] for v in want["counts"]["vehicle"].values()) > 50
    _close(out.metrics["A"], want)


def test_report_view_shows_one_column_per_checkpoint(world, tmp_path):
    """The Jobs tab's report view renders report.md: with B chosen, the evaluation job scores A and B
    (two --checkpoint) and each table has a column per checkpoint."""
    from radarviz.jobs.presets import prepare_eval
    from radarviz.panels.jobs import report_markdown

    _, a, b, _, out = world
    md = report_markdown(out / "report.md")
    header = next(line for line in md.splitlines() if line.startswith("| Class |") and "mAP" in line)
    assert "mAP, a 64x64" in header and "mAP, b 64x64" in header

    class Runner:  # records what would be started
        def new_job_dir(self, kind):
            return "j1", tmp_path

        def submit(self, kind, argv, **kw):
            return argv

    argv = prepare_eval(Runner(), checkpoint=a, session_dir=tmp_path, preset="quick demo", n_frames=4, compare=b)
    assert [argv[k + 1] for k, x in enumerate(argv) if x == "--checkpoint"] == [a, b]
    with pytest.raises(DataError, match="checkpoint B"):
        prepare_eval(Runner(), checkpoint=a, session_dir=tmp_path, preset="quick demo", n_frames=4,
                     compare=str(tmp_path / "missing.pt"))
