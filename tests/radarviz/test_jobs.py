import os
import sys
import time
from pathlib import Path

import pytest

from core.config import Config, Grid, ModelConfig
from core.errors import DataError
from radarviz.jobs import JobError, JobRunner, check_config, parse_progress_line, preset_overrides

CHILD = str(Path(__file__).with_name("fake_child.py"))


def argv(mode, steps=5, delay=0.02):
    return [sys.executable, CHILD, mode, str(steps), str(delay)]


@pytest.fixture
def runner(tmp_path):
    r = JobRunner(tmp_path, poll_s=0.05, grace_s=0.5, train_grace_s=0.5)
    yield r
    r.close()


def test_job_runs_reports_progress_and_checkpoint(runner):
    events = []
    runner.on_change(lambda j: events.append((j.status, j.progress)))
    finished = []
    runner.on_finish(lambda j: finished.append(j.id))
    job = runner.submit("train", argv("ok", steps=6, delay=0.05))
    job = runner.wait(job.id, 30)
    assert job.status == "done", job.error
    assert job.progress == 1.0
    assert job.checkpoint and job.checkpoint.endswith("final.pt") and os.path.exists(job.checkpoint)
    assert [v for _, v in job.curves["loss"]] == pytest.approx([1.0 / s for s in range(1, 7)])
    assert "weight_cls" in job.curves and "loss_cls" in job.curves
    assert finished == [job.id]
    assert ("running", 1.0) in events or any(s == "done" for s, _ in events)
    assert "working 6" in "\n".join(job.log_tail)
    assert (job.dir / "job.json").exists() and (job.dir / "job.log").exists()


def test_progress_from_log_lines(runner):
    job = runner.wait(runner.submit("eval", argv("logonly", steps=4, delay=0.05)).id, 30)
    assert job.status == "done" and job.progress == 1.0


@pytest.mark.parametrize("line,p", [("step 3/12", 0.25), ("12/48 it", 0.25), ("progress 0.5", 0.5),
                                    ("progress: 40", 0.4), ("progress: 3/12 run", 0.25), ('PROGRESS {"step": 5, "steps": 20}', 0.25), ("epoch done 30%", 0.3), ("nothing here", None)])
def test_parse_progress_line(line, p):
    assert parse_progress_line(line) == (None if p is None else pytest.approx(p))


def test_crash_leaves_readable_error(runner):
    job = runner.wait(runner.submit("train", argv("crash")).id, 30)
    assert job.status == "failed"
    assert "boom: the fake trainer failed" in job.error and "exit code 1" in job.error


def test_missing_program_fails_cleanly(runner, tmp_path):
    job = runner.wait(runner.submit("train", [str(tmp_path / "no-such-binary")]).id, 10)
    assert job.status == "failed" and "cannot start" in job.error


def test_cancel_sigterm_then_sigkill(runner):
    job = runner.submit("train", argv("ignore-term", steps=1, delay=0.0))
    t_end = time.time() + 20
    while runner.get(job.id).status != "running" and time.time() < t_end:
        time.sleep(0.02)
    time.sleep(0.3)  # let it install its handler
    pid = job._proc.pid
    assert runner.cancel(job.id)
    job = runner.wait(job.id, 20)
    assert job.status == "cancelled"
    with pytest.raises(ProcessLookupError):
        os.killpg(pid, 0)  # the whole group is gone


def test_one_at_a_time_and_queue(runner):
    a = runner.submit("train", argv("ok", steps=3, delay=0.1))
    b = runner.submit("eval", argv("ok", steps=2, delay=0.01))
    c = runner.submit("eval", argv("ok", steps=2, delay=0.01))
    assert runner.cancel(c.id) and c.status == "cancelled"  # a queued job is dropped at once
    seen_both_running = False
    t_end = time.time() + 30
    while not runner.get(b.id).finished and time.time() < t_end:
        seen_both_running |= runner.get(a.id).status == "running" and runner.get(b.id).status == "running"
        time.sleep(0.01)
    assert not seen_both_running
    a, b = runner.get(a.id), runner.get(b.id)
    assert a.status == b.status == "done"
    assert b.started >= a.ended
    assert c._proc is None


def test_refuse_bad_configs():
    with pytest.raises(DataError, match=r"model\.input_size: .*not divisible by 16"):  # refused by the config
        ModelConfig(input_size=100)
    cfg = Config(grid=Grid(size_px=100, extent_m=50.0))  # a grid to view, not one the network takes
    with pytest.raises(JobError, match="not divisible by 16"):
        check_config(cfg, 10)
    cfg = Config(grid=Grid(size_px=64, extent_m=50.0), model=ModelConfig(input_size=800))
    with pytest.raises(JobError, match="differs from grid.size_px"):
        check_config(cfg, 10)
    with pytest.raises(JobError, match="no labelled frames"):
        check_config(Config(), 0)
    with pytest.raises(JobError, match="unknown preset"):
        preset_overrides("huge")
    check_config(Config(), 3)


def test_a_registered_job_kind_starts_like_train_and_eval(runner, tmp_path):
    from radarviz.jobs import KINDS, JobKind, JobRequest, prepare, register_kind

    register_kind("echo", JobKind("Start echo", lambda r: r.runner.submit("echo", argv("ok", 2), preset=r.preset)))
    try:
        req = JobRequest(runner=runner, preset="quick demo", base_config=Config(), source={}, session_dir=tmp_path,
                         checkpoint=None, n_frames=3)
        job = runner.wait(prepare("echo", req).id, 30)
        assert job.status == "done" and job.kind == "echo" and job.preset == "quick demo"
        with pytest.raises(JobError, match="unknown job kind 'nope'"):
            prepare("nope", req)
    finally:
        KINDS.pop("echo")


def test_readable_log_lines():
    from radarviz.jobs import readable_line

    line = 'PROGRESS {"step": 3, "steps": 20, "loss": 0.81234, "cls": 0.3, "eta_s": 12.4}'
    assert readable_line(line) == "step 3/20 · loss 0.812 · cls 0.3 · ETA 12 s"
    done = 'PROGRESS {"event": "done", "step": 20, "steps": 20, "model": "/r/out/model.pt"}'
    assert readable_line(done) == "done at step 20/20: model.pt"
    assert readable_line("progress: 3/12 run") == "progress: 3/12 run"
    assert readable_line("PROGRESS {torn") == "PROGRESS {torn"
