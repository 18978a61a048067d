"""A memory estimate of the config's memory-sized settings, checked before work starts.

``grid.size_px`` is bounded to 16384 by core.config, but a 16384 px grid passed validation and the
kernel killed the process at 21 GB after 91 s of work. Every setting whose memory grows with its value
(the grid, ``model.width``, ``train.batch_size``, ``train.workers``, ``freespace.n_rays`` /
``subsamples`` / ``ground_azimuth_bins``, ``eval.rdm_angles``) enters one estimate, which
:func:`check_memory` compares with this machine's memory (the smaller of its RAM and the cgroup's
limit): an estimate that cannot fit is one DataError naming the settings, the estimate and the memory.

The coefficients are peak resident sizes measured on this CPU build of torch (fp32; one process, one
thread), rounded up: training (forward + backward) at 512 and 768 px grew by about (80 + 630 x width)
bytes per input pixel and sample, inference by about (30 + 110 x width); weights are 11.4 M parameters
at width 1 (growing with width squared), four copies when training (weights, gradients, two AdamW
moments). Frame preparation holds the five input channels and the count map (24 bytes a pixel), and
the free-space target's sub-samples (4 bytes each, ``subsamples`` squared per cell of the half-resolution
head). The estimate is for refusing what cannot fit, not a promise that what passes fits.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from core.config import Config
from core.errors import DataError

__all__ = ["MemoryEstimate", "estimate", "machine_memory", "check_memory", "PURPOSES"]

PURPOSES = ("train", "eval", "app")
_BASE = 400 * 2**20  # the interpreter, torch and the libraries before any data (measured ~275 MiB)
_PARAMS_W1 = 11.4e6  # parameters at model.width = 1
_TRAIN_PX = (100.0, 800.0)  # bytes per input pixel and sample: a + b x width (measured 80 + 630)
_INFER_PX = (40.0, 140.0)  # ... inference (measured 30 + 110)
_PREP_PX = 24.0  # five f32 input channels and an i32 count map per pixel
_SUB_SAMPLE = 4.0  # bytes per free-space sub-sample (subsamples^2 per cell of the 1/2 head)
_RAY_SAMPLE = 16.0  # bytes per sample of a free-space ray (one per pixel along it)
_RDM_SAMPLE = 64.0  # bytes per entry of the RDM index table (rays sampled at 1/8 pixel)
GIB = 2.0**30


@dataclass(frozen=True)
class MemoryEstimate:
    """Peak resident bytes of one process (``total``) and its parts by name, for ``purpose``."""

    purpose: str
    parts: dict[str, float]

    @property
    def total(self) -> float:
        return float(sum(self.parts.values()))


def _prep_bytes(cfg: Config) -> float:
    n = cfg.grid.size_px
    fs = cfg.freespace
    half = max(1, n // 2)
    return (_PREP_PX * n * n + _SUB_SAMPLE * (half * fs.subsamples) ** 2 + _RAY_SAMPLE * fs.n_rays * n
            + 8.0 * fs.ground_azimuth_bins * 128)


def estimate(cfg: Config, purpose: str, input_px: int | None = None) -> MemoryEstimate:
    """The estimate for ``purpose``: "train" (a batch forward and backward plus DataLoader workers
    preparing frames), "eval" (one frame's forward, preparation, metrics' RDM table) or "app" (the
    same as eval; the app's frame caches are bounded separately by --cache-mb). ``input_px``: the side
    of the network's input where it is not the grid's (training on ``--crop`` windows)."""
    if purpose not in PURPOSES:
        raise ValueError(f"purpose must be one of {PURPOSES}, got {purpose!r}")
    n, w = cfg.grid.size_px, cfg.model.width
    params = _PARAMS_W1 * w * w * 4.0  # f32 bytes
    rdm = _RDM_SAMPLE * cfg.eval.rdm_angles * max(1, n // 2)
    parts: dict[str, float] = {"libraries": float(_BASE)}
    if purpose == "train":
        b = cfg.train.batch_size
        parts["weights, gradients and optimiser"] = 4.0 * params
        side = input_px or n
        parts["activations"] = b * side * side * (_TRAIN_PX[0] + _TRAIN_PX[1] * w)
        parts["frame preparation"] = (1 + cfg.train.workers) * _prep_bytes(cfg)
    else:
        parts["weights"] = params
        parts["activations"] = n * n * (_INFER_PX[0] + _INFER_PX[1] * w)
        parts["frame preparation"] = _prep_bytes(cfg)
        parts["RDM table"] = rdm
    return MemoryEstimate(purpose, parts)


def _cgroup_limit() -> float | None:
    for p in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(p).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 2**60:
            return float(text)
    return None


def machine_memory() -> float:
    """This machine's memory in bytes: physical RAM, or the cgroup's limit where it is smaller."""
    try:
        ram = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError):
        ram = float("inf")
    limit = _cgroup_limit()
    return min(ram, limit) if limit is not None else ram


def _fmt(b: float) -> str:
    return f"{b / GIB:,.1f} GiB" if b >= GIB / 10 else f"{b / 2**20:,.0f} MiB"


def check_memory(cfg: Config, purpose: str, where: str | Path | None = None, *, input_px: int | None = None,
                 available: float | None = None) -> MemoryEstimate:
    """DataError (one line, naming ``where``) when the estimate for ``purpose`` exceeds this machine's
    memory (``available`` overrides it, for tests); else the estimate."""
    est = estimate(cfg, purpose, input_px)
    have = machine_memory() if available is None else float(available)
    if est.total > have:
        big = max((k for k in est.parts if k != "libraries"), key=lambda k: est.parts[k])
        t = cfg.train
        settings = (f"grid.size_px = {cfg.grid.size_px}, model.width = {cfg.model.width:g}"
                    + (f", train.batch_size = {t.batch_size}, train.workers = {t.workers}" if purpose == "train" else "")
                    + f", freespace.subsamples = {cfg.freespace.subsamples}, freespace.n_rays = {cfg.freespace.n_rays}"
                    + ("" if purpose == "train" else f", eval.rdm_angles = {cfg.eval.rdm_angles}"))
        raise DataError(f"needs about {_fmt(est.total)} of memory for {purpose} ({settings}; most of it "
                        f"{big}: {_fmt(est.parts[big])}), but this machine has {_fmt(have)}; lower grid.size_px "
                        "or the settings named", path=where)
    return est
