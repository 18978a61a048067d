"""The ONNX export of a network, made once per weights digest and shared.

The OpenVINO and ONNX Runtime backends start from the ONNX file of the inference form
(:func:`core.inference.deploy.write_onnx`). torch's exporter is not re-entrant -- two exports at
once in one process fail with ``AssertionError: GLOBALS.in_onnx_export must be False`` (the app's
own model load and its background timing of the settings did exactly that) -- and each export of
an 800 px network takes seconds. So :func:`onnx_file` keys the file by a digest of the weights, the
input size, the outputs and the exporter (opset, torch version), keeps it in
``<cache>/onnx/<digest>.onnx`` (:func:`core.inference.machine.cache_dir`), and makes it under a lock:
a process-wide one (every export, :data:`core.inference.deploy.EXPORT_LOCK`) and a file lock on
``<digest>.lock`` so that two processes (the app and ``radarviz eval`` beside it) make it once. The
file appears atomically (temp file + rename), so a reader never sees half of one. A cache folder
that cannot be written: the file is made in a temporary folder instead (still under the lock).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from core.inference.deploy import OPSET, write_onnx
from core.model.net import NVRadarNet

__all__ = ["onnx_file", "weights_digest"]

_LOCKS: dict[str, threading.Lock] = {}
_LOCKS_GUARD = threading.Lock()


def weights_digest(model: NVRadarNet, size: int, probs: bool) -> str:
    """SHA-256 (hex, 24 chars) of the weights (every state-dict tensor, in name order), the input size,
    the outputs and the exporter: two loads of one checkpoint get the same digest."""
    import torch

    h = hashlib.sha256()
    h.update(f"{size}|{probs}|{OPSET}|{torch.__version__}|{getattr(model, 'cfg', '')!r}".encode())
    for name, t in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:24]


@contextlib.contextmanager
def _locked(folder: Path, digest: str) -> Iterator[None]:
    """This digest's lock: the thread lock of this process, then the file lock between processes."""
    with _LOCKS_GUARD:
        lock = _LOCKS.setdefault(digest, threading.Lock())
    with lock:
        try:
            import fcntl

            fd = os.open(folder / f"{digest}.lock", os.O_CREAT | os.O_RDWR, 0o644)
        except (ImportError, OSError):
            yield
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            yield
        finally:
            os.close(fd)  # closing releases the lock


def onnx_file(model: NVRadarNet, size: int, probs: bool = False, directory: str | Path | None = None) -> Path:
    """The ONNX file of ``model``'s inference form at ``size`` px (``probs``: with the probability
    outputs), made on first use and shared by every later call with the same weights (see the module
    docstring). ``directory``: the cache folder (default ``<cache>/onnx``)."""
    from core.inference.machine import cache_dir

    digest = weights_digest(model, int(size), bool(probs))
    folder = Path(directory) if directory is not None else cache_dir() / "onnx"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        writable = os.access(folder, os.W_OK)
    except OSError:
        writable = False
    if not writable:  # a read-only home: one export per call, still one at a time
        tmp = Path(tempfile.mkdtemp(prefix="radarviz-onnx-"))
        with _locked(tmp, digest):
            return write_onnx(model, tmp / "model.onnx", int(size), probs=probs)
    path = folder / f"{digest}.onnx"
    with _locked(folder, digest):
        if path.is_file() and path.stat().st_size > 0:
            return path
        tmp_dir = Path(tempfile.mkdtemp(prefix=f".{digest}-", dir=folder))
        try:
            made = write_onnx(model, tmp_dir / "model.onnx", int(size), probs=probs)
            os.replace(made, path)
        finally:
            shutil.rmtree(tmp_dir, ignore_errors=True)
    return path
