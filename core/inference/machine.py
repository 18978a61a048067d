"""Speed on *this* machine: which precisions its CPU runs natively, and each setting's forward latency
for a checkpoint measured here, cached per user.

Accuracy parity (:mod:`core.inference.choice`, the parity record) carries over between machines;
speed does not: a record made on an AMX CPU says OpenVINO bf16 runs a model in 13 ms, and on an
AVX-512 CPU without AVX512_BF16 the same setting is emulated and 4x slower than fp32. So the choice
of a default times the passing settings here, on the checkpoint at its own grid, and keeps the
result in ``<cache>/speed/<key>.json``, key = SHA-256 of (checkpoint SHA-256, CPU model name, its ISA
flags, backend versions, OpenMP wait policy): the next start reads it instead of timing again.
``<cache>`` is ``$RADARVIZ_CACHE_DIR``, else ``$XDG_CACHE_HOME/radarviz``, else ``~/.cache/radarviz``.

A precision the CPU has no instructions for is *not native* (:func:`not_native`) and is never chosen
by default: bf16 without AVX512_BF16 / AMX-BF16 (converted to f32 around every op), int8 without
VNNI / AMX-INT8 (u8 x s8 products summed in 16-bit pairs, which can saturate: parity measured with
VNNI does not carry over, and fp32 is at least as fast here in practice). They stay selectable.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import statistics
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Iterable

from core.errors import DataError
from core.fsio import atomic_write

__all__ = ["CpuInfo", "cpu_info", "not_native", "backend_versions", "cache_dir", "speed_key", "Timer",
           "measure_forward", "timings_here", "ISA_FLAGS", "NATIVE_FLAGS", "speed_path", "stored_default",
           "store_default"]

# the flags that decide a precision's speed (as /proc/cpuinfo spells them)
ISA_FLAGS = ("avx2", "avx512f", "avx512bw", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_tile", "amx_bf16",
             "amx_int8")
NATIVE_FLAGS = {"bf16": ("avx512_bf16", "amx_bf16"), "int8": ("avx512_vnni", "avx_vnni", "amx_int8")}
FORMAT = "radarviz-speed/1"

Timer = Callable[[str, str], float]  # (backend, precision) -> median forward ms of the checkpoint here


@dataclass(frozen=True)
class CpuInfo:
    """model: the CPU's name; flags: those of :data:`ISA_FLAGS` it has; known: whether the flags
    could be read (False off Linux: then no precision is ruled out)."""

    model: str
    flags: frozenset[str]
    known: bool = True

    def label(self) -> str:
        """"Intel(R) Xeon(R) ... (avx2 avx512bw avx512f; no bf16 / int8 dot-product instructions)"."""
        if not self.known:
            return f"{self.model} (ISA flags unknown)"
        lacks = [p for p, need in NATIVE_FLAGS.items() if not self.flags & set(need)]
        tail = f"; no native {' / '.join(lacks)}" if lacks else ""
        return f"{self.model} ({' '.join(sorted(self.flags)) or 'no AVX2'}{tail})"


def cpu_info(text: str | None = None) -> CpuInfo:
    """This machine's CPU, from ``/proc/cpuinfo`` (or ``text``, its contents)."""
    if text is None:
        try:
            text = Path("/proc/cpuinfo").read_text()
        except OSError:
            return CpuInfo(platform.processor() or platform.machine() or "unknown CPU", frozenset(), known=False)
    model, flags = "", set[str]()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and not model:
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = set(value.split())
    return CpuInfo(model or platform.machine() or "unknown CPU", frozenset(flags & set(ISA_FLAGS)), known=bool(flags))


def not_native(backend: str, precision: str, cpu: CpuInfo, cuda: bool = False) -> str | None:
    """Why ``backend`` / ``precision`` is emulated on ``cpu`` (None when it runs natively). With a
    CUDA device the PyTorch backend runs fp16 / bf16 on the GPU, which is native."""
    if backend == "torch" and cuda and precision in ("fp16", "bf16"):
        return None
    need = NATIVE_FLAGS.get(precision)
    if need is None or not cpu.known or cpu.flags & set(need):
        return None
    if precision == "bf16":
        return "no AVX512_BF16 / AMX on this CPU: bf16 is emulated"
    return "no VNNI / AMX on this CPU: int8 runs on 16-bit pair sums"


def backend_versions() -> dict[str, str]:
    """Installed versions of the packages the backends run on (read from metadata, nothing imported),
    and the OpenMP wait policy (PyTorch's speed on shared cores depends on it: radarviz.cli)."""
    from importlib import metadata

    out = {"OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "")}
    for name in ("torch", "openvino", "nncf", "onnxruntime"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def cache_dir() -> Path:
    """The per-user cache folder (see the module docstring)."""
    if os.environ.get("RADARVIZ_CACHE_DIR"):
        return Path(os.environ["RADARVIZ_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "radarviz"


def speed_key(sha256: str, cpu: CpuInfo, versions: dict[str, str]) -> str:
    """The cache key of one checkpoint's timings on one CPU with one set of backend versions."""
    blob = json.dumps([sha256, cpu.model, sorted(cpu.flags), sorted(versions.items())])
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def speed_path(sha256: str, cpu: CpuInfo | None = None, versions: dict[str, str] | None = None,
               directory: str | Path | None = None) -> Path:
    """The speed file of one checkpoint (SHA-256 of its file) on this CPU with these backend versions."""
    cpu = cpu or cpu_info()
    versions = backend_versions() if versions is None else versions
    return Path(directory or cache_dir()) / "speed" / f"{speed_key(sha256, cpu, versions)}.json"


def stored_default(path: str | Path) -> dict | None:
    """The default setting kept in a speed file ({"setting": "openvino fp32", "why", "by": "timings" |
    "user", "decided_utc", "record": the parity record's SHA-256 it was decided with}), None when none
    was decided yet (or the file is unreadable)."""
    data = _read_all(Path(path))
    d = data.get("default")
    if isinstance(d, dict) and isinstance(d.get("setting"), str) and len(d["setting"].split()) == 2:
        return d
    return None


def store_default(path: str | Path, setting: str, why: str, by: str, record: str = "") -> None:
    """Keep ``setting`` ("backend precision") as the default in the speed file at ``path`` (the timings
    stay); ``by``: "timings" (decided from them) or "user" (picked). A read-only cache: not kept."""
    path = Path(path)
    data = _read_all(path) or {"format": FORMAT, "ms": {}}
    data["default"] = {"setting": setting, "why": why, "by": by, "decided_utc": _now(), "record": record}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(data, indent=1) + "\n")
    except (OSError, DataError):
        pass


def measure_forward(checkpoint: str | Path, repeats: int = 3) -> Timer:
    """A :data:`Timer` for ``checkpoint``: each call builds the session at the checkpoint's grid
    (int8 calibrated on a few sparse synthetic frames: latency does not depend on the values) and
    returns the median of ``repeats`` forward passes after one warm-up, in ms. A setting whose
    fastest pass so far is over 1.5x the best median of the settings timed before stops early (it
    cannot win; what it returns is then its fastest pass)."""
    import numpy as np

    from core.inference import load_session
    from core.model import load_checkpoint

    model, cfg = load_checkpoint(checkpoint)
    model.eval()
    size = int(cfg.model.input_size)
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(3):
        x = np.zeros((1, int(cfg.model.in_channels), size, size), np.float32)
        idx = rng.integers(0, size, (max(200, size * size // 64), 2))
        x[0][:, idx[:, 0], idx[:, 1]] = rng.random((x.shape[1], len(idx)), dtype=np.float32)
        frames.append(x)
    best = [float("inf")]

    def timer(backend: str, precision: str) -> float:
        s = load_session(model, backend=backend, precision=precision, calib=frames if precision == "int8" else None,
                         probs=True)
        s.run(frames[0])
        samples: list[float] = []
        while len(samples) < repeats:
            t0 = time.perf_counter()
            s.run(frames[0])
            samples.append((time.perf_counter() - t0) * 1e3)
            if min(samples) > 1.5 * best[0]:
                return min(samples)
        ms = float(statistics.median(samples))
        best[0] = min(best[0], ms)
        return ms

    return timer


def timings_here(checkpoint: str | Path, sha256: str, settings: Iterable[tuple[str, str]], *,
                 timer: Timer | None = None, cpu: CpuInfo | None = None, directory: str | Path | None = None,
                 versions: dict[str, str] | None = None, measure: bool = True,
                 ) -> tuple[dict[tuple[str, str], float], dict[str, str]]:
    """(median forward ms per setting timed on this machine, why-not per setting that could not be
    timed) for ``settings`` of the checkpoint with SHA-256 ``sha256``. Settings in the cache are read
    from it; the others are timed (``timer``, default :func:`measure_forward`) and added to it.
    ``measure=False``: the cached timings only (nothing runs; the untimed settings are left out)."""
    cpu = cpu or cpu_info()
    versions = backend_versions() if versions is None else versions
    path = speed_path(sha256, cpu, versions, directory)
    cached = _read(path)
    ms: dict[tuple[str, str], float] = {}
    failed: dict[str, str] = {}
    todo = []
    for b, p in settings:
        v = cached.get(f"{b} {p}")
        if isinstance(v, (int, float)) and v > 0:
            ms[(b, p)] = float(v)
        else:
            todo.append((b, p))
    if not todo or not measure:
        return ms, failed
    timer = timer or measure_forward(checkpoint)
    for b, p in todo:
        try:
            ms[(b, p)] = float(timer(b, p))
        except Exception as e:  # noqa: BLE001 - a setting that cannot run here is not chosen; the others still are
            failed[f"{b} {p}"] = f"{type(e).__name__}: {e}"
    payload = {"format": FORMAT, "checkpoint": Path(checkpoint).name, "checkpoint_sha256": sha256, "cpu": cpu.model,
               "flags": sorted(cpu.flags), "versions": versions, "measured_utc": _now(),
               "load_average": _load(), "ms": {**cached, **{f"{b} {p}": v for (b, p), v in ms.items()}}}
    kept = stored_default(path)
    if kept is not None:  # the decision stays with the timings it was made from
        payload["default"] = kept
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(payload, indent=1) + "\n")
    except (OSError, DataError):  # a read-only home: time again next start rather than fail
        pass
    return ms, failed


def _read_all(path: Path) -> dict:
    """A speed file's JSON ({} when there is none or it is not one)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) and data.get("format") == FORMAT else {}


def _read(path: Path) -> dict[str, float]:
    """The cached ``ms`` of a speed file; {} when there is none or it is unreadable (it is re-measured)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("ms"), dict):
        return {}
    return dict(data["ms"])


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:
        return None

