"""Durable training: SIGTERM writes a final checkpoint at a step boundary, a killed run resumes with
each metrics step once and its stale temp files removed, and the run folder is marked as radarviz's."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
import torch.multiprocessing as mp

from core.errors import DataError
from core.fsio import OWNED_MARKER, is_owned
from core.train import STOPPED_EXIT_CODE, _prepare_out, _truncate_metrics, train

CONFIG = """\
[grid]
size_px = 64
extent_m = 16.0
[model]
width = 0.125
input_size = 64
[train]
batch_size = 1
workers = {workers}
log_every = 1
ckpt_every = {ckpt_every}
warmup_steps = 1
precision = "fp32"
channels_last = false
scenarios = ["urban"]
train_seeds = [1]
duration_s = 2.0
"""
ROOT = Path(__file__).resolve().parents[2]


def _start(tmp_path: Path, out: Path, steps: int, *extra: str, workers: int = 0, ckpt_every: int = 1000):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG.format(workers=workers, ckpt_every=ckpt_every))
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    argv = [sys.executable, "-m", "core.train", "--config", str(cfg), "--out", str(out), "--steps", str(steps),
            "--no-progress", "--cache", str(tmp_path / "cache"), *extra]
    # a session of its own, as the app's job runner starts it (Cancel signals the process group)
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)


def _steps(out: Path) -> list[int]:
    p = out / "metrics.jsonl"
    if not p.exists():
        return []
    return [json.loads(line)["step"] for line in p.read_text().splitlines() if line.endswith("}")]


def _wait_until(proc, cond, timeout: float = 240.0) -> None:
    t0 = time.monotonic()
    while not cond():
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"training ended early (rc {proc.returncode}): {err[-2000:]}")
        if time.monotonic() - t0 > timeout:
            os.killpg(proc.pid, signal.SIGKILL)
            raise AssertionError("training made no progress")
        time.sleep(0.05)


def test_sigterm_writes_a_final_checkpoint_and_exits_cleanly_then_resumes(tmp_path):
    out = tmp_path / "run"
    proc = _start(tmp_path, out, 100000, workers=1)  # a DataLoader worker in the process group too
    _wait_until(proc, lambda: len(_steps(out)) >= 3)
    os.killpg(proc.pid, signal.SIGTERM)  # what the app's Cancel sends
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == STOPPED_EXIT_CODE == 143, err
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("train: stopped by SIGTERM at step "), err
    stopped = int(lines[0].split("at step ")[1].split(";")[0])
    ck = torch.load(out / "checkpoint.pt", weights_only=True)
    assert ck["step"] == stopped == _steps(out)[-1] >= 3  # the work up to the stop is kept
    assert not (out / "model.pt").exists()  # the run did not finish
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [OWNED_MARKER]  # no temp left
    # resume: the steps after the stop, each step in metrics.jsonl once
    proc = _start(tmp_path, out, stopped + 2, "--resume", str(out / "checkpoint.pt"))
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert _steps(out) == list(range(1, stopped + 3))
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] == stopped + 2
    assert (out / "model.pt").exists()


def test_resume_after_a_kill_cleans_temps_and_logs_each_step_once(tmp_path):
    out = tmp_path / "run"
    proc = _start(tmp_path, out, 100000, ckpt_every=2)
    # killed right after an odd step is logged: checkpoints are written at even steps, so the last one
    # is behind the log (killed at any moment, the log and the checkpoint could both have reached step 6)
    _wait_until(proc, lambda: (out / "checkpoint.pt").exists() and len(s := _steps(out)) >= 5 and s[-1] % 2 == 1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    logged = _steps(out)
    at = torch.load(out / "checkpoint.pt", weights_only=True)["step"]
    assert logged[-1] > at  # steps were logged after the last checkpoint: a resume repeats them
    # what a kill during torch.save leaves: core.fsio's temp of the dead process (and the old name)
    stale = out / f".checkpoint.pt.{proc.pid}.140000000000.tmp"
    stale.write_bytes(b"")
    (out / "checkpoint.pt.tmp").write_bytes(b"")
    proc = _start(tmp_path, out, logged[-1] + 2, "--resume", str(out / "checkpoint.pt"))
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert _steps(out) == list(range(1, logged[-1] + 3))
    assert not stale.exists() and not (out / "checkpoint.pt.tmp").exists()


def test_truncate_metrics_keeps_steps_up_to_the_resumed_one(tmp_path):
    p = tmp_path / "metrics.jsonl"
    p.write_text("".join(json.dumps({"step": s, "loss": 1.0}) + "\n" for s in (1, 2, 3, 4, 5)))
    _truncate_metrics(p, 3)
    assert [json.loads(x)["step"] for x in p.read_text().splitlines()] == [1, 2, 3]
    p.write_text('{"step": 1}\n{"step": 2}\n{"step": 3, "lo')  # torn last line of a killed run
    _truncate_metrics(p, 7)
    assert p.read_text() == '{"step": 1}\n{"step": 2}\n'
    _truncate_metrics(p, 0)  # a fresh start in the same folder
    assert p.read_text() == ""


def test_run_folder_is_marked_and_a_foreign_folder_refused(tmp_path):
    new = tmp_path / "new"
    _prepare_out(new)
    assert is_owned(new)
    legacy = tmp_path / "legacy"  # a run of an earlier radarviz: only its own files, no marker
    legacy.mkdir()
    (legacy / "checkpoint.pt").write_bytes(b"x")
    (legacy / "metrics.jsonl").write_text("")
    _prepare_out(legacy)
    assert is_owned(legacy)
    thesis = tmp_path / "thesis"
    thesis.mkdir()
    (thesis / "chapter1.tex").write_text("precious")
    with pytest.raises(DataError, match=r"thesis: is not a training folder radarviz wrote .*chapter1\.tex"):
        _prepare_out(thesis)
    assert not (thesis / OWNED_MARKER).exists() and (thesis / "chapter1.tex").read_text() == "precious"


def test_cli_refuses_a_foreign_out_folder_in_one_line(tmp_path, capsys):
    from radarviz.cli import main

    (tmp_path / "c.toml").write_text(CONFIG.format(workers=0, ckpt_every=10))
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    assert main(["train", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "mine")]) == 2
    err = capsys.readouterr().err
    assert "mine: is not a training folder radarviz wrote" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == ["notes.txt"]


# ------------------------------------------------------------------------------ DDP: rank 0 writes

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _SignalledScenes(torch.utils.data.Dataset):
    """FakeScenes whose rank 1 sends itself SIGTERM while fetching its 3rd item (a real signal)."""

    def __init__(self, base, rank: int):
        self.base, self.rank, self.calls = base, rank, 0

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        self.calls += 1
        if self.rank == 1 and self.calls == 3:
            os.kill(os.getpid(), signal.SIGTERM)
        return self.base[i]


def _ddp_stop_worker(rank: int, world: int, port: int, out: str) -> None:
    from test_train import FakeScenes, small_cfg

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    cfg = small_cfg(batch_size=1, ckpt_every=1000)
    ds = _SignalledScenes(FakeScenes(cfg.grid, n=8), rank)
    module = train(cfg, out, steps=1000, dataset=ds, progress=False)
    with open(os.path.join(out, f"rank{rank}.json"), "w") as f:
        json.dump({"stopped": module.stopped, "step": module.step}, f)
    torch.distributed.destroy_process_group()


def test_ddp_sigterm_to_one_rank_stops_every_rank_at_the_same_step(tmp_path):
    mp.spawn(_ddp_stop_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    r0 = json.loads((tmp_path / "rank0.json").read_text())
    r1 = json.loads((tmp_path / "rank1.json").read_text())
    assert r0["stopped"] and r1["stopped"] and r0["step"] == r1["step"] < 1000
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["step"] == r0["step"]
    assert _steps(tmp_path) == list(range(1, r0["step"] + 1))  # only rank 0 wrote, each step once
    assert not (tmp_path / "model.pt").exists()


def test_app_cancel_of_a_real_training_job_keeps_its_final_checkpoint(tmp_path):
    """radarviz.jobs' Cancel: SIGTERM to the group, then it waits for core.train's final checkpoint."""
    from radarviz.jobs import JobRunner, python_argv

    (tmp_path / "c.toml").write_text(CONFIG.format(workers=0, ckpt_every=1000))
    runner = JobRunner(tmp_path / "session", poll_s=0.05)
    try:
        jid, d = runner.new_job_dir("train")
        job = runner.submit("train", python_argv("train", "--config", str(tmp_path / "c.toml"), "--out", str(d / "out"),
                                                 "--steps", "100000", "--no-progress",
                                                 "--cache", str(tmp_path / "cache")),
                            job_id=jid, job_dir=d, env={"OMP_NUM_THREADS": "1"})
        t_end = time.monotonic() + 240
        while len(_steps(d / "out")) < 2 and time.monotonic() < t_end and not runner.get(jid).finished:
            time.sleep(0.05)
        assert len(_steps(d / "out")) >= 2, runner.get(jid).log_tail
        assert runner.cancel(jid)
        job = runner.wait(jid, 120)
    finally:
        runner.close()
    assert job.status == "cancelled" and job.returncode == STOPPED_EXIT_CODE, job.log_tail
    assert job.checkpoint == str(d / "out" / "checkpoint.pt")
    assert torch.load(job.checkpoint, weights_only=True)["step"] == _steps(d / "out")[-1]


@pytest.mark.slow
def test_torchrun_sigterm_to_the_group_rank0_writes_the_final_checkpoint(tmp_path):
    """Under torchrun each worker gets SIGTERM twice (the group's, then the agent's); both ranks stop at
    the same step boundary and rank 0 writes the checkpoint before the agent gives up on them."""
    (tmp_path / "c.toml").write_text(CONFIG.format(workers=0, ckpt_every=1000))
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    argv = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", f"--master_port={_free_port()}",
            "-m", "core.train", "--config", str(tmp_path / "c.toml"), "--out", str(out), "--steps", "100000",
            "--no-progress", "--cache", str(tmp_path / "cache")]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    _wait_until(proc, lambda: len(_steps(out)) >= 3)
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    ours = [ln for ln in err.splitlines() if ln.startswith("train: stopped by SIGTERM at step ")]
    assert len(ours) == 1, err[-3000:]  # rank 0 only
    step = int(ours[0].split("at step ")[1].split(";")[0])
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] == step
    assert _steps(out) == list(range(1, step + 1))
    assert not (out / "model.pt").exists()
    assert sorted(p.name for p in out.iterdir() if p.name.startswith(".")) == [OWNED_MARKER]
