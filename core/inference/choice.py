"""Which backend and precision to run a checkpoint at: the fastest that passes parity.

``radarviz eval --backend ... --precision ... --parity-out FILE`` writes a *parity record*
(``radarviz-parity/1`` JSON): per (backend, precision) the median forward latency (ms) measured on
the evaluated frames, the vehicle AP, the pooled vehicle F-score and the free-space IoU, their
differences to PyTorch fp32 of the same run, and ``passes``: every difference within the tolerance
(:data:`TOLERANCE`, 0.01). The app reads ``<checkpoint stem>.parity.json`` beside a checkpoint and
runs the fastest passing setting this machine offers; without a record, or with one made for other
weights (the record keeps the SHA-256 of the checkpoint file it measured), it runs PyTorch fp32.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Iterable

from core.errors import DataError
from core.fsio import atomic_write

__all__ = ["TOLERANCE", "record_path", "write_record", "read_record", "record_for", "choose", "passes",
           "checkpoint_digest"]

TOLERANCE = 0.01  # absolute, on vehicle AP, vehicle F-score and free-space IoU
FORMAT = "radarviz-parity/1"


def record_path(checkpoint: str | Path) -> Path:
    """Where the app looks for a checkpoint's parity record: ``<stem>.parity.json`` beside it."""
    p = Path(checkpoint)
    return p.with_name(p.stem + ".parity.json")


def checkpoint_digest(checkpoint: str | Path) -> str:
    """SHA-256 (hex) of a checkpoint file's bytes: what a parity record was measured on."""
    h = hashlib.sha256()
    with open(checkpoint, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def passes(entry: dict, ref: dict, tol: float = TOLERANCE) -> bool:
    """Whether ``entry``'s vehicle AP, vehicle F and free-space IoU are within ``tol`` of ``ref``'s
    (a metric that is NaN in both, e.g. no vehicle labels, counts as equal)."""
    def missing(v: Any) -> bool:
        return v is None or v != v

    for k in ("vehicle_ap", "vehicle_f", "freespace_iou"):
        a, b = entry.get(k), ref.get(k)
        if missing(a) and missing(b):
            continue
        if a is None or b is None or missing(a) or missing(b) or abs(float(a) - float(b)) > tol:
            return False
    return True


def write_record(path: str | Path, checkpoint: str, entries: list[dict], meta: dict | None = None) -> Path:
    """Write a parity record; entries: dicts with backend, precision, latency_ms, vehicle_ap,
    vehicle_f, freespace_iou (the torch fp32 one is the reference)."""
    from core.metrics.report import to_jsonable

    ref = next((e for e in entries if (e["backend"], e["precision"]) == ("torch", "fp32")), None)
    if ref is None:
        raise DataError("a parity record needs the torch fp32 run as its reference (add it to --backend / --precision)")
    out = []
    for e in entries:
        e = dict(e)
        for k in ("vehicle_ap", "vehicle_f", "freespace_iou"):
            a, b = e.get(k), ref.get(k)
            e[f"d_{k}"] = None if a is None or b is None else float(a) - float(b)
        e["passes"] = passes(e, ref)
        out.append(e)
    payload = {"format": FORMAT, "checkpoint": Path(checkpoint).name,
               "checkpoint_sha256": checkpoint_digest(checkpoint) if Path(checkpoint).is_file() else None,
               "tolerance": TOLERANCE, **(meta or {}), "entries": out}
    path = Path(path)
    atomic_write(path, json.dumps(to_jsonable(payload), indent=1, allow_nan=False) + "\n")
    return path


def read_record(path: str | Path) -> dict | None:
    """The parity record at ``path`` (None when there is none); a malformed one -> DataError."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise DataError(f"cannot read parity record: {e}", path=path) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("entries"), list):
        raise DataError(f"not a {FORMAT} record", path=path)
    for entry in data["entries"]:
        if not isinstance(entry, dict) or not {"backend", "precision", "passes"} <= set(entry):
            raise DataError("an entry lacks backend / precision / passes", path=path)
    return data


def record_for(checkpoint: str | Path) -> tuple[dict | None, str]:
    """(record, why) for ``checkpoint``: its parity record when one exists and was measured on these
    exact weights, else (None, the reason). A malformed record -> DataError."""
    record = read_record(record_path(checkpoint))
    if record is None:
        return None, "no parity record for this checkpoint"
    if record.get("checkpoint_sha256") != checkpoint_digest(checkpoint):
        return None, f"{record_path(checkpoint).name} was measured on other weights"
    return record, ""


def choose(record: dict | None, offered: Iterable[tuple[str, str]]) -> tuple[str, str, str]:
    """(backend, precision, why) for the fastest passing entry of ``record`` that is ``offered``
    here; PyTorch fp32 when there is no record or nothing else passes."""
    offered = set(offered)
    if record is None:
        return "torch", "fp32", "no parity record for this checkpoint"
    ok = [e for e in record["entries"] if e.get("passes") and (e["backend"], e["precision"]) in offered
          and e.get("latency_ms") is not None]
    if not ok:
        return "torch", "fp32", "nothing faster passes parity here"
    best = min(ok, key=lambda e: float(e["latency_ms"]))
    why = (f"fastest passing parity ({float(best['latency_ms']):.0f} ms forward in radarviz eval; vehicle AP "
           f"{_signed(best.get('d_vehicle_ap'))}, F {_signed(best.get('d_vehicle_f'))} vs torch fp32)")
    return best["backend"], best["precision"], why


def _signed(v: float | None) -> str:
    return "?" if v is None else f"{float(v):+.3f}"
