"""Parity of a session against a reference (PyTorch fp32) on the same frames, head by head.

For each head (cls, reg, occ) over all frames: ``max_abs`` the largest |got - ref|, ``rel`` that
divided by the largest |ref| (so 1e-2 means errors up to 1 % of the head's range), ``mean_abs``.
The decisions that matter are compared too: ``cls_prob_max_abs`` (foreground class probability) and
``p_occ_max_abs`` (occupied probability). Whether a precision is good enough is decided on the
metrics (detection AP / F-score, free-space IoU; see core.evaluate), not on these numbers.
"""

from __future__ import annotations

from typing import Iterable

import numpy as np

from core.inference.deploy import OUTPUTS
from core.inference.outputs import softmax

__all__ = ["ParityAccumulator", "compare"]


class ParityAccumulator:
    """Accumulates output differences frame by frame (``process``) and reduces them (``result``)."""

    def __init__(self) -> None:
        self.max_abs = {k: 0.0 for k in OUTPUTS}
        self.ref_max = {k: 0.0 for k in OUTPUTS}
        self.sum_abs = {k: 0.0 for k in OUTPUTS}
        self.count = {k: 0 for k in OUTPUTS}
        self.prob_max_abs = 0.0
        self.p_occ_max_abs = 0.0
        self.n = 0
        self.frame_sums: list[dict[str, float]] = []  # per frame: sum |got - ref| per head (for merge)

    def merge(self, other: "ParityAccumulator") -> None:
        """Add the frames of ``other`` (another part of the same frames, e.g. a Ray task's) after these:
        maxima and counts combine, the float sums are re-added frame by frame, so merging consecutive
        parts in order gives the one-pass result exactly."""
        for k in OUTPUTS:
            self.max_abs[k] = max(self.max_abs[k], other.max_abs[k])
            self.ref_max[k] = max(self.ref_max[k], other.ref_max[k])
            self.count[k] += other.count[k]
        for sums in other.frame_sums:
            for k in OUTPUTS:
                self.sum_abs[k] += sums[k]
        self.frame_sums.extend(other.frame_sums)
        self.prob_max_abs = max(self.prob_max_abs, other.prob_max_abs)
        self.p_occ_max_abs = max(self.p_occ_max_abs, other.p_occ_max_abs)
        self.n += other.n

    def process(self, ref: dict[str, np.ndarray], got: dict[str, np.ndarray]) -> None:
        sums: dict[str, float] = {}
        for k in OUTPUTS:
            r, g = np.asarray(ref[k], np.float32), np.asarray(got[k], np.float32)
            d = np.abs(g - r)
            self.max_abs[k] = max(self.max_abs[k], float(d.max()))
            self.ref_max[k] = max(self.ref_max[k], float(np.abs(r).max()))
            sums[k] = float(d.sum(dtype=np.float64))
            self.sum_abs[k] += sums[k]
            self.count[k] += d.size
        pr = softmax(np.asarray(ref["cls"], np.float32), axis=1)[:, 1:]
        pg = softmax(np.asarray(got["cls"], np.float32), axis=1)[:, 1:]
        self.prob_max_abs = max(self.prob_max_abs, float(np.abs(pg - pr).max()))
        occ_r, occ_g = np.asarray(ref["occ"], np.float32), np.asarray(got["occ"], np.float32)
        po_r = 1.0 / (1.0 + np.exp(occ_r[:, 0] - occ_r[:, 1]))
        po_g = 1.0 / (1.0 + np.exp(occ_g[:, 0] - occ_g[:, 1]))
        self.p_occ_max_abs = max(self.p_occ_max_abs, float(np.abs(po_g - po_r).max()))
        self.n += 1
        self.frame_sums.append(sums)

    def result(self) -> dict:
        heads = {k: {"max_abs": self.max_abs[k], "rel": self.max_abs[k] / max(self.ref_max[k], 1e-12),
                     "mean_abs": self.sum_abs[k] / max(self.count[k], 1)} for k in OUTPUTS}
        return {"heads": heads, "cls_prob_max_abs": self.prob_max_abs, "p_occ_max_abs": self.p_occ_max_abs,
                "n_frames": self.n}


def compare(ref_outputs: Iterable[dict[str, np.ndarray]], outputs: Iterable[dict[str, np.ndarray]]) -> dict:
    """Parity of paired outputs (see the module docstring)."""
    acc = ParityAccumulator()
    for r, g in zip(ref_outputs, outputs):
        acc.process(r, g)
    return acc.result()
