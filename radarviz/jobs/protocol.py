"""The job progress protocol: what a job child reports and how the app reads it, in one place.

* ``metrics.jsonl`` anywhere under the job folder (core.train writes one per logged step, see
  docs/model.md): ``step`` and ``steps`` (or ``total``) give the progress; ``progress`` (0..1)
  overrides; every other numeric key except ``NOT_CURVES`` is a curve (``loss``, the per-head losses
  ``cls`` / ``reg`` / ``occ``, the task weights ``w_cls`` ...); ``checkpoint`` / ``report`` name files.
* otherwise lines of job.log: ``PROGRESS {json}`` (core.train), ``progress: 12/300 name``
  (core.evaluate), ``step 12/300``, ``progress 0.4`` or ``40%``.

:func:`readable_line` turns a log line into what the Jobs panel shows.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from core.errors import DataError
from core.parsers import loads_json

__all__ = ["PROGRESS_PREFIX", "NOT_CURVES", "parse_progress_line", "progress_of", "readable_line", "read_metrics"]

PROGRESS_PREFIX = "PROGRESS "  # core.train's structured progress lines

# numeric metrics.jsonl keys that are not loss / task-weight curves
NOT_CURVES = frozenset({"step", "steps", "total", "total_steps", "progress", "time", "epoch", "n_pos", "lr",
                        "samples_per_s", "eta_s"})


_STEP_RE = re.compile(r"(?:^|\bstep\s*[:=]?\s*|\s)(\d+)\s*/\s*(\d+)\b", re.I)
_PCT_RE = re.compile(r"(\d+(?:\.\d+)?)\s*%")
_PROG_RE = re.compile(r"\bprogress\s*[:=]?\s*(\d*\.?\d+)", re.I)


def parse_progress_line(line: str) -> float | None:
    """Progress 0..1 from one log line (``step 3/10``, ``3/10``, ``progress 0.3``, ``30%``) or None."""
    if line.startswith(PROGRESS_PREFIX + "{"):  # core.train: PROGRESS {"step": .., "steps": ..}
        try:
            obj = loads_json(line[len(PROGRESS_PREFIX):])
        except DataError:
            obj = None
        if isinstance(obj, dict):
            return progress_of(obj)
    m = _STEP_RE.search(line)
    if m and int(m.group(2)) > 0:
        return min(1.0, int(m.group(1)) / int(m.group(2)))
    m = _PROG_RE.search(line)
    if m:
        v = float(m.group(1))
        return min(1.0, v / 100.0 if v > 1.0 else v)
    m = _PCT_RE.search(line)
    if m:
        return min(1.0, float(m.group(1)) / 100.0)
    return None


def readable_line(line: str) -> str:
    """A job log line for people: a ``PROGRESS {json}`` line as ``step 3/20 · loss 0.812 · ETA 12 s``
    (``done`` / ``stopped`` events name the step and the checkpoint); any other line as it is."""
    if not line.startswith(PROGRESS_PREFIX + "{"):
        return line
    try:
        obj = loads_json(line[len(PROGRESS_PREFIX):])
    except DataError:
        return line
    if not isinstance(obj, dict):
        return line
    step, total = obj.get("step"), obj.get("steps", obj.get("total"))
    where = f"step {step}/{total}" if step is not None and total is not None else "progress"
    event = obj.get("event")
    if event in ("done", "stopped"):
        out = obj.get("model") or obj.get("checkpoint")
        return f"{event} at {where}" + (f": {Path(str(out)).name}" if out else "")
    parts = [where] + [f"{k} {obj[k]:.3g}" for k in ("loss", "cls", "reg", "occ")
                       if isinstance(obj.get(k), (int, float))]
    if isinstance(obj.get("eta_s"), (int, float)):
        parts.append(f"ETA {obj['eta_s']:.0f} s")
    return " · ".join(parts)


def progress_of(obj: dict[str, Any]) -> float | None:
    """Progress 0..1 of one report (``progress``, or ``step`` / ``steps``), None when it has none."""
    if isinstance(obj.get("progress"), (int, float)):
        return float(min(1.0, max(0.0, obj["progress"])))
    step = obj.get("step")
    total = obj.get("total", obj.get("steps", obj.get("total_steps")))
    if isinstance(step, (int, float)) and isinstance(total, (int, float)) and total > 0:
        return float(min(1.0, max(0.0, step / total)))
    return None


def read_metrics(path: Path, start: int = 0) -> tuple[list[dict[str, Any]], int]:
    """JSON objects from a metrics.jsonl from byte ``start`` on; a last partial line is left for later."""
    try:
        with open(path, "rb") as f:
            f.seek(start)
            data = f.read()
    except OSError:
        return [], start
    end = data.rfind(b"\n")
    if end < 0:
        return [], start
    out = []
    for line in data[:end].split(b"\n"):
        try:
            obj = loads_json(line, path)
        except DataError:
            continue
        if isinstance(obj, dict):
            out.append(obj)
    return out, start + end + 1
