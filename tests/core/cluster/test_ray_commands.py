"""eval, sweep and review with --ray on a local Ray cluster (127.0.0.1, 2 CPUs): the same report.json,
sweep.json and review queue (4 reviews, one per drive) as the local run over 4 short drives; a worker killed mid-task is survived
(its task retried, the report unchanged); without --ray, Ray is never imported."""

from __future__ import annotations

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import core.evaluate as ev
import core.evaluate_ray as evr
import core.runio as runio
import core.sweep.cluster as swc
from core.config import Config, Grid, ModelConfig
from core.errors import DataError
from core.model import NVRadarNet, save_checkpoint
from core.sources.synthetic.tiny import tiny_sequence
from radarviz.cli import main as cli

ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[3]
DRIVES = [f"fake:{k}" for k in range(4)]
FRAMES = "3"  # per drive: 12 frames, 8 tasks (2 per drive: 2 + 1 frames) per run
CFG = Config(grid=Grid(size_px=64, extent_m=32.0),
             model=ModelConfig(width=0.125, input_size=64, score_thresholds=(0.1, 0.1, 0.1)))
# what may differ between a local and a Ray run: when and how it ran, never a metric
TIMING = {"created_utc", "command", "seconds", "latency_ms", "cpu_seconds", "base_pass_seconds", "cluster"}


@pytest.fixture(scope="module")
def cluster():
    """A local Ray cluster for the module (127.0.0.1, 2 CPUs, no dashboard), shut down after it."""
    env = {"PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
           "RAY_USAGE_STATS_ENABLED": "0"}
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
             configure_logging=False, runtime_env={"env_vars": env})
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def world(tmp_path_factory, cluster):
    """A tiny checkpoint that fires on many pixels, and 4 tiny drives served as fake:0..3."""
    tmp = tmp_path_factory.mktemp("ray")
    torch.manual_seed(0)
    net = NVRadarNet(CFG.model)
    with torch.no_grad():
        net.cls_head.bias.zero_()
        net.cls_head.weight.mul_(30.0)
    ckpt = tmp / "tiny.pt"
    save_checkpoint(ckpt, net, CFG)
    seqs = {d: tiny_sequence(1.0, seed=10 + k) for k, d in enumerate(DRIVES)}

    def open_data(spec):
        if spec not in seqs:
            raise DataError("unknown test source", path=spec)
        return seqs[spec], spec
    with pytest.MonkeyPatch.context() as mp:  # the sources travel in the object store: workers never open them
        mp.setattr(ev, "open_data", open_data)
        mp.setattr(runio, "open_data", open_data)
        yield ckpt, tmp


def _strip(doc):
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in TIMING}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


RAY = ["--ray", "local", "--ray-chunk", "2"]


def _predictions(detection):
    return sum(b["tp"] + b["fp"] for c in detection["counts"].values() for b in c.values())


def _eval(ckpt, out, *extra):
    data = [a for d in DRIVES for a in ("--data", d)]
    assert cli(["eval", "--checkpoint", str(ckpt), *data, "--out", str(out), "--frames", FRAMES,
                "--threads", "1", *extra]) == 0
    return json.loads((out / "report.json").read_text())


def test_eval_report_equals_the_local_run(world):
    ckpt, tmp = world
    local, on_ray = _eval(ckpt, tmp / "ev-local"), _eval(ckpt, tmp / "ev-ray", *RAY)
    assert on_ray["cluster"]["address"] == "local" and on_ray["cluster"]["tasks"] == 8
    assert "cluster" not in local
    run = local["runs"][0]
    assert run["n_frames"] == 12 and _predictions(run["detection"]) > 0  # not two empty tables
    assert _strip(on_ray) == _strip(local)


@pytest.mark.parametrize("name,values", [("accum.rcs_min_dbsm", "-40,15"), ("labels.min_radar_points", "0,4")])
def test_sweep_equals_the_local_run(world, name, values):
    ckpt, tmp = world
    data = [a for d in DRIVES for a in ("--data", d)]
    recs = []
    for tag, extra in (("local", []), ("ray", RAY)):
        out = tmp / f"sw-{name}-{tag}"
        assert cli(["sweep", "--checkpoint", str(ckpt), *data, "--param", name, f"--values={values}", "--out",
                    str(out), "--frames", FRAMES, "--threads", "1", *extra]) == 0
        recs.append(json.loads((out / "sweep.json").read_text()))
    tasks = 8 * (2 if name.startswith("accum.") else 1)  # input: a pass per value; labels: one base pass
    assert recs[1]["meta"]["cluster"]["tasks"] == tasks and "cluster" not in recs[0]["meta"]
    assert _strip(recs[1]) == _strip(recs[0])
    assert _predictions(recs[0]["metrics"][0]["detection"]) > 0  # not two empty tables


@pytest.mark.slow  # ~1 min: the firing net's 350 rows per drive are grouped pairwise
def test_review_queue_equals_the_local_run(world):
    ckpt, tmp = world
    for d in DRIVES:
        docs = []
        for tag, extra in (("local", []), ("ray", RAY)):
            out = tmp / f"rv-{d[-1]}-{tag}.json"
            assert cli(["review", "--checkpoint", str(ckpt), "--data", d, "--out", str(out), "--frames", "2",
                        "--threads", "1", "--quiet", *extra, "--ray-chunk", "1"]) == 0
            docs.append(json.loads(out.read_text()))
        assert docs[1]["meta"]["cluster"]["tasks"] == 2
        assert docs[0]["items"] and docs[1]["items"] == docs[0]["items"]  # same rows, same order
        assert _strip(docs[1]["meta"]) == _strip(docs[0]["meta"])


def test_a_killed_worker_is_retried_and_the_report_is_unchanged(world, monkeypatch):
    ckpt, tmp = world
    marker = tmp / "worker-died"
    monkeypatch.setattr(evr, "eval_chunk", functools.partial(
        __import__("tests.ray_faults", fromlist=["die_once"]).die_once,
        target="core.evaluate_ray:eval_chunk", marker=str(marker)))
    on_ray = _eval(ckpt, tmp / "ev-killed", *RAY)
    assert marker.is_file()  # one worker process did end mid-task
    local = json.loads((tmp / "ev-local" / "report.json").read_text()) if (tmp / "ev-local").is_dir() \
        else _eval(ckpt, tmp / "ev-local")
    assert _strip(on_ray) == _strip(local)


def test_resume_takes_the_finished_tasks_of_an_interrupted_run(world, monkeypatch):
    ckpt, tmp = world
    faults = __import__("tests.ray_faults", fromlist=["fail_for_source"])
    with monkeypatch.context() as mp:  # the tasks of the last drive never finish: the run ends midway
        mp.setattr(evr, "eval_chunk", functools.partial(faults.fail_for_source, target="core.evaluate_ray:eval_chunk",
                                                        source=3))
        with pytest.raises(Exception, match="stopped at source 3"):
            _eval(ckpt, tmp / "ev-resumed", *RAY)
    kept = tmp / ".ev-resumed.ray-chunks"
    n_kept = len(list(kept.glob("*.pkl")))
    assert not (tmp / "ev-resumed").exists() and n_kept <= 6  # the two tasks of drive 3 were never kept
    on_ray = _eval(ckpt, tmp / "ev-resumed", *RAY, "--resume")
    assert on_ray["cluster"]["resumed"] == n_kept and on_ray["cluster"]["tasks"] == 8
    assert not kept.exists()  # cleared once the report is in place
    local = json.loads((tmp / "ev-local" / "report.json").read_text()) if (tmp / "ev-local").is_dir() \
        else _eval(ckpt, tmp / "ev-local")
    assert _strip(on_ray) == _strip(local)


def test_an_interrupted_sweep_resumes(world, monkeypatch):
    ckpt, tmp = world
    faults = __import__("tests.ray_faults", fromlist=["fail_for_source"])
    data = [a for d in DRIVES for a in ("--data", d)]
    args = ["sweep", "--checkpoint", str(ckpt), *data, "--param", "accum.rcs_min_dbsm", "--values=-40,15",
            "--frames", FRAMES, "--threads", "1"]
    with monkeypatch.context() as mp:
        mp.setattr(swc, "pass_chunk", functools.partial(faults.fail_for_source, target="core.sweep.cluster:pass_chunk",
                                                        source=0))
        with pytest.raises(Exception, match="stopped at source 0"):
            cli([*args, "--out", str(tmp / "sw-resumed"), *RAY])
    assert cli([*args, "--out", str(tmp / "sw-resumed"), *RAY, "--resume"]) == 0
    rec = json.loads((tmp / "sw-resumed" / "sweep.json").read_text())
    assert rec["meta"]["cluster"]["tasks"] == 16 and rec["meta"]["cluster"]["resumed"] <= 12
    assert not (tmp / ".sw-resumed.ray-chunks").exists()
    assert cli([*args, "--out", str(tmp / "sw-local2")]) == 0
    assert _strip(rec) == _strip(json.loads((tmp / "sw-local2" / "sweep.json").read_text()))


def test_bad_ray_address_is_one_line_exit_2(world, capsys):
    ckpt, tmp = world
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", DRIVES[0], "--out", str(tmp / "bad"),
                "--ray", "nohost"]) == 2
    assert "--ray 'nohost'" in capsys.readouterr().err
    assert cli(["eval", "--checkpoint", str(ckpt), "--data", DRIVES[0], "--out", str(tmp / "bad"), "--resume"]) == 2
    assert "give the same --ray too" in capsys.readouterr().err


NO_RAY = """
import sys
import core.evaluate as ev, core.runio as runio
from core.sources.synthetic.tiny import tiny_sequence
seq = tiny_sequence(1.0, seed=4)
ev.open_data = runio.open_data = lambda spec: (seq, spec)
from radarviz.cli import main
out, ckpt = sys.argv[1], sys.argv[2]
assert main(["eval", "--checkpoint", ckpt, "--data", "fake:a", "--out", out + "/ev", "--frames", "2"]) == 0
assert main(["sweep", "--checkpoint", ckpt, "--data", "fake:a", "--param", "accum.rcs_min_dbsm", "--values=-40",
             "--out", out + "/sw", "--frames", "2"]) == 0
assert main(["review", "--checkpoint", ckpt, "--data", "fake:a", "--out", out + "/rv.json", "--frames", "2"]) == 0
print("ray imported:", "ray" in sys.modules)
"""


def test_without_ray_flag_ray_is_never_imported(tmp_path):
    torch.manual_seed(0)
    ckpt = tmp_path / "tiny.pt"
    save_checkpoint(ckpt, NVRadarNet(CFG.model), CFG)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-c", NO_RAY, str(tmp_path), str(ckpt)], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "ray imported: False" in r.stdout
