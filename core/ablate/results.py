"""A study folder's run results and its report: what :func:`core.ablate.runner.run_study` writes at
the end, and what ``radarviz ablate --resume --report-only`` writes at any time (of the runs finished
so far, while the study runs or after it stopped), without running anything.

Run folder: ``DIR/runs/<variant>/seed<k>/``; a run counts as finished when its ``result.json`` says
``"status": "done"``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from core.ablate.runner import Plan

__all__ = ["run_dir", "load_result", "study_meta", "write_study_report", "PENDING"]

PENDING = "pending"  # the status of a run not finished when a --report-only report was written


def run_dir(out: Path, variant: str, seed: int) -> Path:
    """The folder of one run of the study in ``out``."""
    return Path(out) / "runs" / variant / f"seed{seed}"


def load_result(rd: Path) -> dict | None:
    """The finished run's result.json, or None (missing, damaged or not done)."""
    try:
        rec = json.loads((rd / "result.json").read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and rec.get("status") == "done" else None


def study_meta(plan: "Plan", runs: list[dict], wall_s: float) -> dict:
    """report.json's ``meta``: the plan, the study's wall time (this start) and the sums of the
    finished runs' wall and CPU seconds."""
    done = [r for r in runs if r.get("status") == "done"]
    return {"created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "command": plan.command,
            "config": plan.config_text, "steps": plan.steps, "seeds": plan.seeds,
            "crop": plan.crop, "flip": plan.flip, "frame_stride": plan.frame_stride, "val_stride": plan.val_stride,
            "data": plan.data_text or [json.dumps(d) for d in plan.data],
            "val": plan.val_text or [json.dumps(d) for d in plan.val],
            "parallel": plan.parallel, "cluster": plan.cluster.label if plan.cluster is not None else None,
            "cpus_per_run": plan.cpus_per_run, "wall_s": round(wall_s, 1),
            "runs_done": len(done), "runs": len(runs),
            "runs_wall_s_sum": round(sum(r.get("wall_s", 0.0) for r in done), 1),
            "runs_cpu_s_sum": round(sum(r.get("cpu_s", 0.0) for r in done), 1)}


def write_study_report(plan: "Plan", out: Path, todo: list[tuple[str, int]], results: dict[tuple[str, int], dict],
                       missing: Callable[[str, int], dict], wall_s: float) -> dict:
    """Write report.md / report.json / the plots of ``results`` (the finished runs) in the order of
    ``todo``; ``missing(variant, seed)`` gives the record of a run without a result. Returns the summary."""
    from core.ablate.report import write_report

    runs = [results[(v, s)] if (v, s) in results else missing(v, s) for v, s in todo]
    return write_report(out, study_meta(plan, runs, wall_s), runs, plan.variants)
