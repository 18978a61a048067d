"""``radarviz ablate``: bad input, a quick study end to end, resume, a failing run reported."""

import json
import subprocess
import sys

import pytest

import core.ablate.worker as worker
from core.ablate.metrics import METRICS
from radarviz.cli import main

CONFIG_TEXT = """
[grid]
size_px = 400
extent_m = 50.0
[model]
width = 0.25
input_size = 400
[train]
steps = 100
"""


def _config(tmp_path):
    path = tmp_path / "config.toml"
    if not path.is_file():
        path.write_text(CONFIG_TEXT)
    return str(path)


def _ablate(tmp_path, *extra):
    return main(["ablate", "--config", _config(tmp_path), "--out", str(tmp_path / "study"), *extra])


@pytest.mark.parametrize("args, message", [
    (["--variants", "cleanup_8,bogus", "--quick"], "unknown variant 'bogus'"),
    (["--steps", "0", "--quick"], "--steps must be at least 1"),
    (["--seeds", "0", "--quick"], "--seeds must be at least 1"),
    (["--data", "synthetic:urban:seed=1"], "--val: give at least one held-out source"),
    (["--val", "synthetic:urban:seed=2"], "--data: give at least one training source"),
    (["--data", "martian:x", "--val", "synthetic:urban:seed=2"], "kind must be one of"),
    (["--crop", "100", "--quick"], "--crop 100 must be a multiple of 16"),
    (["--ray", "headnode", "--quick"], "--ray 'headnode': expected local, auto, HOST:PORT"),
    (["--ray", "auto", "--ray-cpus", "2", "--quick"], "--ray-cpus caps the cluster of --ray local only"),
    (["--cpus-per-run", "0", "--quick"], "--cpus-per-run must be at least 1"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    assert _ablate(tmp_path, *args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and err.startswith("radarviz ablate: error:")
    assert not (tmp_path / "study").exists()


def test_an_existing_folder_needs_resume_and_a_foreign_one_is_refused(tmp_path, capsys):
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "mine.txt").write_text("x")
    assert _ablate(tmp_path, "--quick") == 2
    assert "pass --resume" in capsys.readouterr().err
    assert _ablate(tmp_path, "--quick", "--resume") == 2
    assert "not an ablation study radarviz wrote" in capsys.readouterr().err
    assert (tmp_path / "study" / "mine.txt").read_text() == "x"


def test_report_only_needs_resume_and_an_existing_study(tmp_path, capsys):
    assert _ablate(tmp_path, "--quick", "--report-only") == 2
    assert "pass --resume with it" in capsys.readouterr().err
    assert _ablate(tmp_path, "--quick", "--report-only", "--resume") == 2
    assert "holds no ablation study" in capsys.readouterr().err
    assert not (tmp_path / "study").exists()


def test_without_ray_nothing_imports_it():
    code = ("import sys, core.ablate, core.ablate.executors, core.ablate.prepare, core.export, radarviz.commands.ablate, "
            "radarviz.jobs.cluster; assert 'ray' not in sys.modules, 'ray imported'")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


def test_missing_config_file_is_exit_2_from_a_real_process(tmp_path):
    p = subprocess.run([sys.executable, "-m", "radarviz.cli", "ablate", "--config", str(tmp_path / "no.toml"),
                        "--out", str(tmp_path / "o"), "--quick"], capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "no.toml" in p.stderr


@pytest.mark.slow
def test_quick_study_reports_a_failing_run_and_resume_redoes_only_that_one(tmp_path, capsys, monkeypatch):
    real = worker.run_one

    def flaky(run_dir, **kw):
        if "cleanup_8" in str(run_dir):
            raise RuntimeError("injected failure")
        return real(run_dir, **kw)

    monkeypatch.setattr(worker, "run_one", flaky)
    assert _ablate(tmp_path, "--quick", "--variants", "cleanup_8,dense_positives") == 0
    captured = capsys.readouterr()
    study = tmp_path / "study"
    doc = json.loads((study / "report.json").read_text())
    status = {(r["variant"], r["seed"]): r["status"] for r in doc["runs"]}
    assert status == {("baseline", 0): "done", ("cleanup_8", 0): "failed", ("dense_positives", 0): "done"}
    failed = next(r for r in doc["runs"] if r["status"] == "failed")
    assert "injected failure" in failed["error"] and "injected failure" in (study / "report.md").read_text()
    assert "runs missing or failed for cleanup_8" in captured.err
    progress = [json.loads(x[len("PROGRESS "):]) for x in captured.out.splitlines() if x.startswith("PROGRESS ")]
    assert progress[-1]["event"] == "done" and progress[-1]["runs_done"] == 2 and progress[-1]["runs"] == 3
    base = doc["runs"][0]
    assert set(base["metrics"]) == set(METRICS) and base["n_frames"] > 0 and base["wall_s"] > 0
    assert base["cpu_s"] > 0 and 0 < base["train_cpu_s"] <= base["cpu_s"] and 0 < base["eval_cpu_s"] <= base["cpu_s"]
    assert "CPU s" in (study / "report.md").read_text() and doc["meta"]["runs_cpu_s_sum"] > 0
    kept = (study / "runs" / "baseline" / "seed0" / "result.json").stat().st_mtime_ns

    monkeypatch.setattr(worker, "run_one", real)
    assert _ablate(tmp_path, "--quick", "--variants", "cleanup_8,dense_positives", "--resume") == 0
    assert "2 of 3 runs already done, 1 to run" in capsys.readouterr().err
    assert (study / "runs" / "baseline" / "seed0" / "result.json").stat().st_mtime_ns == kept
    doc = json.loads((study / "report.json").read_text())
    assert [r["status"] for r in doc["runs"]] == ["done"] * 3
    assert _ablate(tmp_path, "--quick", "--variants", "cleanup_8", "--resume") == 2  # another plan
    assert "other settings (variants differ)" in capsys.readouterr().err

    # --report-only: the report of what finished, nothing run (a run without a result is listed as pending)
    (study / "runs" / "cleanup_8" / "seed0" / "result.json").unlink()
    (study / "report.md").unlink()
    assert _ablate(tmp_path, "--quick", "--variants", "cleanup_8,dense_positives", "--resume", "--report-only") == 0
    assert "report of 2 finished runs of 3" in capsys.readouterr().out
    assert (study / "runs" / "baseline" / "seed0" / "result.json").stat().st_mtime_ns == kept
    assert not (study / "runs" / "cleanup_8" / "seed0" / "result.json").exists()
    doc = json.loads((study / "report.json").read_text())
    assert [r["status"] for r in doc["runs"]] == ["done", "pending", "done"]
    assert doc["summary"]["cleanup_8"]["map"]["n"] == 0 and doc["meta"]["runs_done"] == 2
    assert "## Runs not finished" in (study / "report.md").read_text()


@pytest.mark.slow
def test_a_run_killed_while_training_continues_from_its_checkpoint(tmp_path):
    import dataclasses

    from core.ablate.prepare import prepare_frames
    from core.ablate.results import run_dir
    from core.ablate.runner import Plan, write_run_json
    from core.config import Config
    from core.sources import parse_spec
    from radarviz.commands.ablate import QUICK_DATA, QUICK_VAL

    cfg = Config.load(_config(tmp_path))
    cfg = cfg.replace(grid=dataclasses.replace(cfg.grid, size_px=64, extent_m=16.0),
                      model=dataclasses.replace(cfg.model, width=0.125, input_size=64),
                      train=dataclasses.replace(cfg.train, batch_size=1, precision="fp32", ckpt_every=2,
                                                log_every=1, warmup_steps=1, channels_last=False))
    plan = Plan(config=cfg, variants=["baseline"], seeds=1, steps=4, data=[parse_spec(s) for s in QUICK_DATA],
                val=[parse_spec(s) for s in QUICK_VAL], frame_stride=5, val_stride=5, parallel=0)
    out = tmp_path / "s"
    out.mkdir()
    prepare_frames(plan, out / "cache", lambda rec: None, 0)
    write_run_json(plan, out, "baseline", 0, out / "cache")
    rd = run_dir(out, "baseline", 0)
    from core.train import train

    spec = json.loads((rd / "run.json").read_text())
    train(cfg, rd / "train", steps=2, cache_dir=out / "cache", data_specs=spec["data"], frame_stride=5,
          progress=False)  # as if killed after the checkpoint at step 2: no model.pt of the 4-step run
    (rd / "train" / "model.pt").unlink()
    rec = worker.run_one(rd)
    assert rec["resumed_from_step"] == 2 and rec["status"] == "done"
    steps = [json.loads(x)["step"] for x in (rd / "train" / "metrics.jsonl").read_text().splitlines()]
    assert steps[-1] == 4 and steps.count(3) == 1
