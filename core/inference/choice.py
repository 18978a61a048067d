"""Which backend and precision to run a checkpoint at: the fastest that passes parity.

``radarviz eval --backend ... --precision ... --parity-out FILE`` writes a *parity record*
(``radarviz-parity/1`` JSON): per (backend, precision) the median forward latency (ms) measured on
the evaluated frames, the vehicle AP, the pooled vehicle F-score and the free-space IoU, their
differences to PyTorch fp32 of the same run, and ``passes``: every difference within the tolerance
(:data:`TOLERANCE`, 0.01). The app reads ``<checkpoint stem>.parity.json`` beside a checkpoint and
runs the fastest passing setting this machine offers; without a record, or with one made for other
weights (the record keeps the SHA-256 of the checkpoint file it measured), it runs PyTorch fp32.

Accuracy carries over between machines, speed does not: :func:`choose_here` takes the passing settings
of the record that this CPU runs natively (:func:`core.inference.machine.not_native`: no bf16 without
AVX512_BF16 / AMX, no int8 without VNNI / AMX) and times each on this machine (cached per checkpoint,
CPU and backend versions, :func:`core.inference.machine.timings_here`); the fastest of them is the
default. The record's own latencies (from the machine that made it) are only used when no timings
are given (:func:`choose` without ``timings``).

One default, decided once: the fastest by less than :data:`MARGIN` (15 %) does not win over a more
exact setting (fp32 before bf16 before int8; torch before openvino before onnxruntime), so timing
noise cannot flip it; the decision is kept in the speed file beside the timings it was made from
(per checkpoint, CPU and library versions) and every later call -- the app, ``radarviz review``,
``sweep``, ``export-demo`` and ``eval`` -- reads it (:func:`default_for`) until the user picks another
setting (:func:`keep_default`, the Model panel), which is then kept the same way.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Iterable

from core.errors import DataError
from core.fsio import atomic_write
from core.inference.machine import (
    CpuInfo,
    Timer,
    cpu_info,
    not_native,
    speed_path,
    store_default,
    stored_default,
    timings_here,
)

__all__ = ["TOLERANCE", "UNTIMED", "MARGIN", "DEFAULT_BACKENDS", "record_path", "write_record", "read_record",
           "record_for", "choose", "choose_here", "candidates", "passes", "checkpoint_digest", "pick_with_margin",
           "default_for", "keep_default"]

UNTIMED = "not timed on this CPU yet"  # how a why from choose_here(measure=False) starts when it timed nothing
MARGIN = 0.15  # a setting must be this much faster than a more exact one to be the default
_EXACTNESS = {"fp32": 0, "fp16": 1, "bf16": 2, "int8": 3}
_BACKEND_ORDER = {"torch": 0, "openvino": 1, "onnxruntime": 2}
DEFAULT_BACKENDS = ("torch", "openvino")  # what a default may run on (ONNX Runtime: export / benchmarks only)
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
    cpu = cpu_info()  # where the latencies (and the int8 / bf16 arithmetic) were measured
    payload = {"format": FORMAT, "checkpoint": Path(checkpoint).name,
               "checkpoint_sha256": checkpoint_digest(checkpoint) if Path(checkpoint).is_file() else None,
               "tolerance": TOLERANCE, "cpu": cpu.model, "cpu_flags": sorted(cpu.flags), **(meta or {}),
               "entries": out}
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


def candidates(record: dict, offered: Iterable[tuple[str, str]], cpu: CpuInfo, cuda: bool = False
               ) -> tuple[list[tuple[str, str]], dict[str, str]]:
    """(settings that pass parity in ``record``, are ``offered`` here and run natively on ``cpu``, in
    record order; {"backend precision": why not} for the passing ones that are offered but emulated)."""
    offered = set(offered)
    ok: list[tuple[str, str]] = []
    emulated: dict[str, str] = {}
    for e in record["entries"]:
        key = (str(e["backend"]), str(e["precision"]))
        if not e.get("passes") or key not in offered or key in ok:
            continue
        why = not_native(*key, cpu, cuda)
        if why is None:
            ok.append(key)
        else:
            emulated[f"{key[0]} {key[1]}"] = why
    return ok, emulated


def choose(record: dict | None, offered: Iterable[tuple[str, str]], *, timings: dict[tuple[str, str], float] | None = None,
           cpu: CpuInfo | None = None, cuda: bool | None = None) -> tuple[str, str, str]:
    """(backend, precision, why): the fastest entry of ``record`` that passes parity, is ``offered``
    here and runs natively on ``cpu`` (default: this machine's); PyTorch fp32 when there is no record
    or nothing else qualifies. ``timings`` (ms per setting, measured on this machine): the fastest
    of those; without them the record's latencies decide (measured where the record was made)."""
    if record is None:
        return "torch", "fp32", "no parity record for this checkpoint"
    cpu = cpu or cpu_info()
    ok, emulated = candidates(record, offered, cpu, _cuda() if cuda is None else cuda)
    skipped = _skipped(emulated)
    if timings is not None:
        timed = [k for k in ok if k in timings]
        if not timed:
            return "torch", "fp32", "no passing setting could be timed on this CPU" + skipped
        best = pick_with_margin({k: timings[k] for k in timed})
        listed = ", ".join(f"{b} {p} {timings[(b, p)]:.0f} ms" for b, p in sorted(timed, key=lambda k: timings[k]))
        why = (f"fastest of {len(timed)} passing setting{'s' if len(timed) > 1 else ''} timed on this CPU "
               f"(the most exact within {MARGIN:.0%} of the fastest): {listed}")
        return best[0], best[1], why + skipped
    by_key = {(e["backend"], e["precision"]): e for e in record["entries"]}
    measured = [k for k in ok if by_key[k].get("latency_ms") is not None]
    if not measured:
        return "torch", "fp32", "nothing faster passes parity here" + skipped
    best = min(measured, key=lambda k: float(by_key[k]["latency_ms"]))
    e = by_key[best]
    why = (f"fastest passing parity ({float(e['latency_ms']):.0f} ms forward in radarviz eval, on the record's "
           f"machine; vehicle AP {_signed(e.get('d_vehicle_ap'))}, F {_signed(e.get('d_vehicle_f'))} vs torch fp32)")
    return best[0], best[1], why + skipped


def pick_with_margin(ms: dict[tuple[str, str], float], margin: float = MARGIN) -> tuple[str, str]:
    """The most exact (backend, precision) of those within ``margin`` of the fastest (ms per setting):
    timing noise below the margin cannot change the pick."""
    fastest = min(ms.values())
    near = [k for k, v in ms.items() if v <= fastest * (1.0 + margin)]
    return min(near, key=lambda k: (_EXACTNESS.get(k[1], 9), _BACKEND_ORDER.get(k[0], 9), k))


def _record_stamp(checkpoint: str | Path) -> str:
    """SHA-256 of the checkpoint's parity record file ("" without one): a kept decision is the record's."""
    p = record_path(checkpoint)
    try:
        return hashlib.sha256(p.read_bytes()).hexdigest()
    except OSError:
        return ""


def default_for(checkpoint: str | Path | None, *, offered: Iterable[tuple[str, str]] | None = None,
                measure: bool = True, directory: str | Path | None = None, cpu: CpuInfo | None = None,
                **kw: Any) -> tuple[str, str, str]:
    """(backend, precision, why): *the* default setting of ``checkpoint`` on this machine, the one every
    command uses. A decision kept in the speed file -- picked by the user, or decided from the timings
    with the parity record as it is now -- is returned as it is; else :func:`choose_here` decides
    (timing here unless ``measure`` is False) and, once every candidate is timed, the decision is kept.
    ``offered``: default the :data:`DEFAULT_BACKENDS`' settings available here. No checkpoint: PyTorch fp32."""
    if checkpoint is None:
        return "torch", "fp32", "no checkpoint"
    if offered is None:
        from core.inference import available

        offered = [(b, p) for b, p in available() if b in DEFAULT_BACKENDS]
    offered = list(offered)
    cpu = cpu or cpu_info()
    path = speed_path(checkpoint_digest(checkpoint), cpu, kw.get("versions"), directory)
    kept = stored_default(path)
    stamp = _record_stamp(checkpoint)
    if kept is not None and (kept.get("by") == "user" or kept.get("record") == stamp):
        b, p = kept["setting"].split()
        if (b, p) in offered:
            who = "picked here" if kept.get("by") == "user" else "decided on this machine"
            return b, p, f"{who} {kept.get('decided_utc', '')}, kept until another is picked: {kept.get('why', '')}"
    b, p, why = choose_here(checkpoint, offered, measure=measure, directory=directory, cpu=cpu, **kw)
    if stamp and not why.startswith(UNTIMED) and record_for(checkpoint)[0] is not None:  # decided: keep it
        store_default(path, f"{b} {p}", why, "timings", record=stamp)
    return b, p, why


def keep_default(checkpoint: str | Path, backend: str, precision: str, *, why: str = "picked in the app",
                 directory: str | Path | None = None, cpu: CpuInfo | None = None, **kw: Any) -> None:
    """The user picked ``backend precision`` for ``checkpoint``: keep it as the default on this machine
    (every command uses it from now on, until another is picked)."""
    path = speed_path(checkpoint_digest(checkpoint), cpu or cpu_info(), kw.get("versions"), directory)
    store_default(path, f"{backend} {precision}", why, "user")


def choose_here(checkpoint: str | Path, offered: Iterable[tuple[str, str]], *, timer: Timer | None = None,
                cpu: CpuInfo | None = None, directory: str | Path | None = None, cuda: bool | None = None,
                versions: dict[str, str] | None = None, measure: bool = True) -> tuple[str, str, str]:
    """(backend, precision, why) for ``checkpoint`` on this machine: the fastest of the settings that
    pass parity in its record and run natively here, timed here (``timer``; cached in ``directory``,
    see :func:`core.inference.machine.timings_here`). Without a (matching) record: PyTorch fp32.
    ``measure=False`` runs nothing: with every candidate in the cache it is the same choice; otherwise
    the record's latencies order the native candidates and the why says they are not timed here yet.
    A malformed record -> DataError."""
    record, stale = record_for(checkpoint)
    if record is None:
        return "torch", "fp32", stale
    cpu = cpu or cpu_info()
    cuda = _cuda() if cuda is None else cuda
    offered = list(offered)
    ok, emulated = candidates(record, offered, cpu, cuda)
    if len(ok) <= 1:  # nothing to compare: no need to time anything
        b, p = ok[0] if ok else ("torch", "fp32")
        return b, p, ("the only passing setting this CPU runs natively" if ok else "nothing passes parity here") + \
            _skipped(emulated)
    by_key = {(e["backend"], e["precision"]): e.get("latency_ms") for e in record["entries"]}
    ok.sort(key=lambda k: float(by_key.get(k) or "inf"))  # likely fastest first: the slower ones stop early
    ms, failed = timings_here(checkpoint, str(record.get("checkpoint_sha256")), ok, timer=timer, cpu=cpu,
                              directory=directory, versions=versions, measure=measure)
    if not measure and len(ms) < len(ok):
        b, p = ok[0]
        return b, p, (f"{UNTIMED}: the first of {len(ok)} passing native settings by the record's "
                      f"latencies ({', '.join(f'{b} {p}' for b, p in ok)})") + _skipped(emulated)
    b, p, why = choose(record, offered, timings=ms, cpu=cpu, cuda=cuda)
    if failed:
        why += "; could not run here: " + ", ".join(f"{k} ({v})" for k, v in failed.items())
    return b, p, why


def _skipped(emulated: dict[str, str]) -> str:
    """"; listed, not chosen: torch bf16, openvino bf16 (no AVX512_BF16 ...)" grouped by reason."""
    if not emulated:
        return ""
    by_why: dict[str, list[str]] = {}
    for name, why in emulated.items():
        by_why.setdefault(why, []).append(name)
    return "; listed, not chosen: " + "; ".join(f"{', '.join(n)} ({w})" for w, n in by_why.items())


def _cuda() -> bool:
    import torch

    return bool(torch.cuda.is_available())


def _signed(v: float | None) -> str:
    return "?" if v is None else f"{float(v):+.3f}"
