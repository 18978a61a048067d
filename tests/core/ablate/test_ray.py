"""``radarviz ablate --ray``: a tiny study on a local Ray cluster (127.0.0.1) gives the runs of the local
scheduler exactly; a worker killed while training is survived with the same result; a driver
interrupted mid-study continues with ``--resume``."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from core.ablate.results import run_dir
from core.ablate.runner import Plan, run_study
from radarviz.bench.ablate import tiny_plan

pytestmark = pytest.mark.slow

RUNS = [("baseline", 0), ("cleanup_8", 0)]


def _plan(**kw) -> Plan:
    return tiny_plan(6, **kw)  # baseline + cleanup_8, one seed, the --quick world at 64 px, 6 steps


def _weights(rd: Path) -> dict:
    import torch

    ck = torch.load(rd / "train" / "model.pt", map_location="cpu", weights_only=True)
    return ck.get("state_dict", ck) if isinstance(ck, dict) else ck


def _same_runs(a: Path, b: Path, keys=RUNS) -> None:
    import torch

    for v, s in keys:
        ra, rb = (json.loads((run_dir(d, v, s) / "result.json").read_text()) for d in (a, b))
        assert ra["metrics"] == rb["metrics"] and ra["n_frames"] == rb["n_frames"] > 0
        wa, wb = _weights(run_dir(a, v, s)), _weights(run_dir(b, v, s))
        assert wa.keys() == wb.keys()
        for k in wa:
            if isinstance(wa[k], torch.Tensor):
                assert torch.equal(wa[k], wb[k]), f"{v} seed {s}: {k} differs"


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray")
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
             configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def local_study(tmp_path_factory):
    """The reference: the same plan on the local scheduler (one-thread child processes, as Ray tasks)."""
    out = tmp_path_factory.mktemp("local") / "study"
    run_study(_plan(parallel=2), out, emit=lambda rec: None, log=lambda s: None)
    return out


def test_ray_study_equals_the_local_one_and_survives_a_worker_killed_while_training(ray_local, local_study,
                                                                                  tmp_path):
    from core.cluster.connect import ClusterSpec

    out = tmp_path / "study"
    victim = run_dir(out, "baseline", 0)
    killed: list[int] = []
    events: list[dict] = []

    done = threading.Event()

    def emit(rec: dict) -> None:
        events.append(rec)

    def killer() -> None:  # kill the baseline's worker right after its first logged step, while it trains
        while not done.is_set():  # (the driver's progress records come too seldom: a quick run ended first)
            if (victim / "attempt.json").is_file() and (victim / "train" / "metrics.jsonl").is_file():
                pid = json.loads((victim / "attempt.json").read_text())["pid"]
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.005)

    watcher = threading.Thread(target=killer, name="test-killer")
    watcher.start()
    try:
        summary = run_study(_plan(cluster=ClusterSpec(None), parallel=2), out, emit=emit, log=lambda s: None)
    finally:
        done.set()
        watcher.join()
    assert killed, "the baseline's worker was never seen training"
    attempt = json.loads((victim / "attempt.json").read_text())
    assert attempt["retry"] is True and attempt["pid"] != killed[0]
    assert "attempt after a worker died" in (victim / "run.log").read_text()
    assert json.loads((victim / "result.json").read_text())["resumed_from_step"] is None  # trained from 0
    _same_runs(local_study, out)
    assert summary["baseline"]["map"]["n"] == 1 and summary["cleanup_8"]["map"]["n"] == 1
    meta = json.loads((out / "report.json").read_text())["meta"]
    assert meta["cluster"] == "local" and meta["runs_done"] == 2
    assert events[-1]["event"] == "done" and events[-1]["runs_done"] == 2


def test_an_interrupted_driver_continues_with_resume(ray_local, tmp_path):
    from core.cluster.connect import ClusterSpec

    out = tmp_path / "study"
    plan = _plan(cluster=ClusterSpec(None), cpus_per_run=2)  # one run at a time on the 2-CPU cluster

    def emit(rec: dict) -> None:  # the driver dies (Ctrl-C) once the first run has finished
        if rec.get("event") == "run" and rec["runs_done"] >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(plan, out, emit=emit, log=lambda s: None)
    first = run_dir(out, *RUNS[0]) / "result.json"
    assert first.is_file() and not (run_dir(out, *RUNS[1]) / "result.json").exists()
    kept = first.stat().st_mtime_ns
    lines: list[str] = []
    ticks: list[int] = []
    run_study(plan, out, resume=True, emit=lambda rec: None, log=lines.append, tick=ticks.append)
    assert "ablate: 1 of 2 runs already done, 1 to run" in lines
    assert first.stat().st_mtime_ns == kept and ticks == [2]
    doc = json.loads((out / "report.json").read_text())
    assert [r["status"] for r in doc["runs"]] == ["done", "done"]
