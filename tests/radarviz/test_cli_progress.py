"""Progress of the commands (core.progress): at a terminal one bar on stderr and no per-frame lines; for
a program (stdout not a terminal, as the app's jobs run them) the progress lines it always read."""

from __future__ import annotations

import io
import json
import re
import sys

import pytest
import torch
from fakes import serve_fake_source

from core.config import Config, Grid, ModelConfig
from core.model import NVRadarNet, save_checkpoint
from radarviz.cli import main as cli
from radarviz.jobs.protocol import parse_progress_line

N_FRAMES = 6
CFG = Config(grid=Grid(size_px=64, extent_m=32.0), model=ModelConfig(width=0.125, input_size=64))


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    path = tmp_path_factory.mktemp("progress") / "tiny.pt"
    torch.manual_seed(0)
    save_checkpoint(path, NVRadarNet(CFG.model), CFG)
    return path


@pytest.fixture
def fake_data(monkeypatch):
    serve_fake_source(monkeypatch)


def _run(monkeypatch, argv, out, err):
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.setattr(sys, "stderr", err)
    monkeypatch.delenv("RADARVIZ_PROGRESS", raising=False)
    rc = cli(argv)
    monkeypatch.undo()
    assert rc == 0, err.getvalue()
    return out.getvalue(), err.getvalue()


def _eval_argv(ckpt, tmp_path):
    return ["eval", "--checkpoint", str(ckpt), "--data", "fake:a", "--out", str(tmp_path / "rep"),
            "--frames", str(N_FRAMES)]


def _sweep_argv(ckpt, tmp_path):
    return ["sweep", "--checkpoint", str(ckpt), "--data", "fake:a", "--param", "model.p_occ",
            "--values", "0.3,0.5,0.7", "--out", str(tmp_path / "sw"), "--frames", str(N_FRAMES)]


def _bar_lines(err: str, desc: str) -> list[str]:
    return [line for line in err.split("\n") if desc in line]


@pytest.mark.parametrize("argv, desc", [(_eval_argv, "eval"), (_sweep_argv, "sweep")])
def test_at_a_terminal_one_bar_and_no_progress_lines(tmp_path, ckpt, fake_data, monkeypatch, argv, desc):
    out, err = _run(monkeypatch, argv(ckpt, tmp_path), _Terminal(), _Terminal())
    assert not re.search(r"^progress: \d+/\d+", out, re.M), out  # no line per frame
    bars = _bar_lines(err, desc)
    assert len(bars) == 1, err  # one bar, refreshed in place (carriage returns)
    last = bars[0].split("\r")[-1]
    m = re.search(r"(\d+)/(\d+)", last)
    assert m and m.group(1) == m.group(2) and int(m.group(2)) >= N_FRAMES, last  # it ended full
    assert err.count("\n") <= len(bars) + 1  # nothing else broke the line


@pytest.mark.parametrize("argv", [_eval_argv, _sweep_argv])
def test_for_a_program_the_progress_lines_are_unchanged(tmp_path, ckpt, fake_data, monkeypatch, argv):
    out, err = _run(monkeypatch, argv(ckpt, tmp_path), io.StringIO(), io.StringIO())
    lines = [line for line in out.splitlines() if line.startswith("progress: ")]
    assert len(lines) >= N_FRAMES and "\r" not in err  # no bar in a log
    values = [parse_progress_line(line) for line in lines]
    assert None not in values and values == sorted(values) and values[-1] == 1.0
    if argv is _eval_argv:  # eval names the run on each line
        assert all(re.fullmatch(r"progress: \d+/\d+ tiny 64x64", line) for line in lines), lines


def test_ablate_keeps_its_progress_records_and_draws_a_bar_per_phase(monkeypatch):
    from core.progress import PhaseProgress
    from radarviz.commands.ablate import _progress

    records = [{"event": "prepare", "progress": 0.0, "frames": 4, "configs": 2}]
    records += [{"event": "prepare", "progress": 0.0, "prepared": k, "frames": 4} for k in (2, 4)]
    records += [{"event": "run", "run": "baseline/seed0", "step": k, "steps": 6, "runs_done": 0, "runs": 2,
                 "eta_s": None} for k in range(7)]
    records += [{"event": "done", "step": 6, "steps": 6, "runs_done": 2, "runs": 2}]
    for terminal in (True, False):
        out, err = (_Terminal(), _Terminal()) if terminal else (io.StringIO(), io.StringIO())
        bars = PhaseProgress("ablate", units={"prepare": "frame", "run": "step"}, mode="auto", stdout=out, stderr=err)
        for rec in records:
            _progress(bars, rec)
        bars.close()
        if terminal:
            assert out.getvalue() == ""
            assert len(_bar_lines(err.getvalue(), "ablate prepare")) == 1
            assert len(_bar_lines(err.getvalue(), "ablate run")) == 1
        else:
            assert err.getvalue() == ""
            assert [json.loads(line[len("PROGRESS "):]) for line in out.getvalue().splitlines()] == records
