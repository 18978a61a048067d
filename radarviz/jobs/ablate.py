"""The ablation job kind: launch ``radarviz ablate`` on the session's data (GUI-free; the Jobs tab's
"Ablation" folder, radarviz.panels.ablation, starts it and shows its table when it is done).

The job folder (``<session>/jobs/<id>/``) holds the job's config.toml and log; the study itself goes to
``<session>/ablations/<id>/`` so the runs' own ``metrics.jsonl`` files do not stand in for the study's
progress (the runner reads ``PROGRESS`` lines with the study's step count from the log instead).

Presets: ``quick test`` (``--quick``: every variant for a few steps on a tiny world, a minute or two)
and ``small study`` (docs/ablations.md's recipe on the session's data: 256 px over +-50 m, width 0.25,
800 steps of batch 4 on the whole grid, 3 seeds; about 220 CPU s a run measured, so the 36 runs of
every variant take about 70 minutes of two free cores besides the frame preparation).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from radarviz.jobs import Job, JobError, JobRunner, python_argv, source_spec_text

__all__ = ["ABLATE_PRESETS", "KIND", "prepare_ablate", "study_dir", "held_out_spec"]

ABLATE_PRESETS = ("quick test", "small study")
KIND = "ablate"


def held_out_spec(source: dict[str, Any]) -> str:
    """A held-out drive for a synthetic session (the same scenario, seed + 100); '' for recordings."""
    if source.get("kind") != "synthetic":
        return ""
    held = dict(source, seed=int(source.get("seed", 0)) + 100)
    return source_spec_text(held)


def _study_config(base, preset: str):
    if preset == "quick test":
        return base
    return base.replace(
        grid=dataclasses.replace(base.grid, size_px=256, extent_m=50.0),
        model=dataclasses.replace(base.model, width=0.25, input_size=256),
        train=dataclasses.replace(base.train, steps=800, batch_size=4, lr=3e-3, warmup_steps=30, precision="fp32",
                                  workers=0, ckpt_every=200, log_every=20))


def prepare_ablate(runner: JobRunner, *, base_config, source: dict[str, Any], val: str, preset: str,
                   variants: str = "") -> Job:
    """Write the job's config.toml and queue ``radarviz ablate`` (JobError for bad input)."""
    if preset not in ABLATE_PRESETS:
        raise JobError(f"unknown ablation preset {preset!r} (one of: {', '.join(ABLATE_PRESETS)})")
    if not val.strip() and preset != "quick test":
        raise JobError("give a held-out data spec (e.g. synthetic:urban:seed=101) to evaluate the runs on")
    from core.ablate import parse_variants
    from core.sources import parse_spec

    parse_variants(variants or None)  # an unknown name is refused before anything is written
    if val.strip():
        parse_spec(val.strip())
    cfg = _study_config(base_config, preset)
    cfg.validate()
    jid, d = runner.new_job_dir(KIND)
    cfg.save(d / "config.toml")
    out = runner.session_dir / "ablations" / jid
    argv = python_argv("ablate", "--config", str(d / "config.toml"), "--out", str(out))
    if variants.strip():
        argv += ["--variants", variants.strip()]
    if preset == "quick test":
        argv += ["--quick"]
    else:
        argv += ["--data", source_spec_text(source), "--val", val.strip(), "--seeds", "3",
                 "--frame-stride", "4", "--val-stride", "4", "--parallel", "2"]
    return runner.submit(KIND, argv, job_id=jid, job_dir=d, preset=preset, env={"OMP_NUM_THREADS": "1"})


def study_dir(job: Job) -> Path | None:
    """The study folder of an ablation job (its ``--out``)."""
    if "--out" in job.argv[:-1]:
        return Path(job.argv[job.argv.index("--out") + 1])
    return None
