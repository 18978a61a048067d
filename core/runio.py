"""Run-level I/O shared by ``radarviz eval`` and ``radarviz export``: open a data source, load a checkpoint,
prepare labelled frames as for training, run a forward over them into metrics, and write a report folder.

Frames are prepared by :func:`core.data.prepare_frame` (rig frame, the checkpoint's own Config); forwards
take (B,5,H,W) float tensors and return the {"cls", "reg", "occ"} logits as float32 tensors.
"""

from __future__ import annotations

import contextlib
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterable, Iterator

import numpy as np

from core.config import Config, read_toml
from core.errors import DataError, SkippedRecordWarning
from core.fsio import atomic_dir
from core.types import Boxes, Sequence

if TYPE_CHECKING:
    import torch

    from core.inference import InferenceSession
    from core.inference.parity import ParityAccumulator
    from core.metrics.detection import DetectionEvaluator
    from core.metrics.freespace import FreespaceEvaluator
    from core.model.net import NVRadarNet

__all__ = ["PRECISIONS", "DEFAULT_MIN_SCORE", "PreparedFrame", "open_data", "load_model", "prepared_frames",
           "make_forward", "compared_forward", "evaluate_frames", "process_frames", "pooled_f", "Skips", "collect_skips",
           "write_report_dir", "SessionForward"]

PRECISIONS = ("fp32", "bf16", "int8")
DEFAULT_MIN_SCORE = 0.05


@dataclass
class PreparedFrame:
    """One evaluation sample: network input (5,H,W) f32, labels (rig frame, ignore set), target states."""

    x: np.ndarray
    gts: Boxes
    target: np.ndarray
    source: str
    index: int


def open_data(spec_text: str) -> tuple[Sequence, str]:
    """A ``--data`` argument -> (Sequence, display name). Session folders read their session.toml."""
    from core.sources import open_source, parse_spec

    p = Path(spec_text)
    try:
        if p.is_dir():
            toml = p / "session.toml"
            if not toml.is_file():
                raise DataError("is a folder but has no session.toml", path=p)
            data = read_toml(toml)
            src = data.get("source")
            if not isinstance(src, dict):
                raise DataError("no [source] table", path=toml)
            return open_source(src, base_dir=p, cache_dir=p / "cache", where=toml), str(p)
        return open_source(parse_spec(spec_text), where=spec_text), spec_text
    except DataError:
        raise
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DataError(f"cannot open data source: {type(e).__name__}: {e}", path=spec_text) from None


class SessionForward:
    """x (B,5,H,W) float tensor -> {output name: float32 tensor}, run by ``session`` (its name goes in reports)."""

    def __init__(self, fn: Callable[[torch.Tensor], dict[str, torch.Tensor]], session: InferenceSession) -> None:
        self._fn, self.session = fn, session

    def __call__(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        return self._fn(x)


def load_model(ckpt: str) -> tuple[NVRadarNet, Config, Path]:
    """(model, Config, path) for a checkpoint path or 'bundled'; DataError if it does not load."""
    from core.model import bundled_checkpoint, load_checkpoint

    path = bundled_checkpoint() if ckpt == "bundled" else Path(ckpt)
    try:
        model, cfg = load_checkpoint(path)
    except DataError:
        raise
    except Exception as e:  # anything else a broken file can raise
        raise DataError(f"checkpoint does not load: {type(e).__name__}: {e}", path=path) from None
    return model, cfg, path


def prepared_frames(seq: Sequence, cfg: Config, indices: Iterable[int], source: str = "") -> Iterator[PreparedFrame]:
    """Frames with labels, prepared exactly as for training (``core.data.prepare_frame``).

    Unlabelled frames (``frame.boxes is None``) are skipped. Dropped labels become ignored ones.
    """
    from core.data import prepare_frame

    for i in indices:
        if seq[i].boxes is None:
            continue
        d = prepare_frame(seq, i, cfg)
        boxes = Boxes(**{f: d[f"boxes_{f}"] for f in ("center", "size", "yaw", "label", "track_id",
                                                       "velocity", "ignore")})
        size_ok = np.all(np.isfinite(boxes.size) & (boxes.size > 0), axis=1) & np.all(np.isfinite(boxes.center), axis=1)
        boxes.ignore = boxes.ignore | ~np.asarray(d["kept"], bool)
        boxes = boxes.select(size_ok)
        yield PreparedFrame(x=np.asarray(d["features"], np.float32), gts=boxes,
                            target=np.asarray(d["occ"], np.uint8), source=source, index=int(i))


def make_forward(model: NVRadarNet, precision: str = "fp32", calib: list[np.ndarray] | None = None,
                 backend: str = "torch") -> SessionForward:
    """A callable x (B,5,H,W) float tensor -> output dict of float32 logit tensors: ``model`` on
    ``backend`` at ``precision`` through :func:`core.inference.load_session` (calib: int8 inputs)."""
    import torch

    from core.inference import load_session

    precision = precision.lower()
    if precision not in PRECISIONS:
        raise DataError(f"precision {precision!r} is not one of {list(PRECISIONS)}")
    if precision == "int8" and not calib:
        raise DataError("int8 needs calibration frames (none were available)")
    session = load_session(model, backend=backend, precision=precision, calib=calib)

    def fwd(x: torch.Tensor) -> dict[str, torch.Tensor]:
        return {k: torch.from_numpy(v) for k, v in session.run(x.detach().cpu().numpy()).items()}
    return SessionForward(fwd, session)


def evaluate_frames(forward: Callable, frames: Iterable[PreparedFrame], cfg: Config, *,
                    min_score: float = DEFAULT_MIN_SCORE, progress: Callable[[int], None] | None = None) -> dict:
    """Run ``forward`` over prepared frames; {"detection": ..., "freespace": ..., "n_frames": N}."""
    det, fs, n = process_frames(forward, frames, cfg, min_score=min_score, progress=progress)
    return {"detection": det.evaluate(), "freespace": fs.evaluate(), "n_frames": n}


def process_frames(forward: Callable, frames: Iterable[PreparedFrame], cfg: Config, *,
                   min_score: float = DEFAULT_MIN_SCORE, progress: Callable[[int], None] | None = None,
                   mergeable: bool = False) -> tuple[DetectionEvaluator, FreespaceEvaluator, int]:
    """The evaluators of :func:`evaluate_frames` after every frame, not yet reduced, and the frame count;
    ``mergeable``: the free-space evaluator keeps what its ``state()`` needs (a Ray task's part)."""
    import torch

    from core.metrics.detection import DetectionEvaluator
    from core.metrics.freespace import FreespaceEvaluator
    from core.model import decode

    det = DetectionEvaluator(cfg.eval, score_thresholds=tuple(cfg.model.score_thresholds))
    fs = FreespaceEvaluator(cfg.eval, grid=cfg.grid.scaled(2), p_occ=cfg.model.p_occ,
                            free_split=cfg.model.free_split, mergeable=mergeable)
    floor = (float(min_score),) * cfg.model.num_classes
    n = 0
    for f in frames:
        out = forward(torch.from_numpy(f.x)[None])
        preds = decode(out, cfg.grid, floor, peak_kernel=cfg.model.peak_kernel)[0]
        p_occ = torch.softmax(out["occ"].float(), dim=1)[0, 1].numpy()
        det.process(preds, f.gts)
        fs.process(p_occ, f.target)
        n += 1
        if progress:
            progress(n)
    return det, fs, n


class Skips:
    """The SkippedRecordWarning messages :func:`collect_skips` has caught so far, counted per message."""

    def __init__(self, caught: list[warnings.WarningMessage]) -> None:
        self._caught = caught

    @property
    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for w in self._caught:
            if issubclass(w.category, SkippedRecordWarning):
                out[str(w.message)] = out.get(str(w.message), 0) + 1
        return out

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def summary(self) -> dict:
        """{"count": N, "messages": [{"message": str, "count": n}, ...]} in first-seen order."""
        counts = self.counts
        return {"count": sum(counts.values()), "messages": [{"message": m, "count": n} for m, n in counts.items()]}


@contextlib.contextmanager
def collect_skips() -> Iterator[Skips]:
    """Collect every SkippedRecordWarning (and subclass) raised in the block, each occurrence counted
    (the warnings module would show a repeated one only once); other warnings pass on as usual."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SkippedRecordWarning)
        try:
            yield Skips(caught)
        finally:
            others = [w for w in caught if not issubclass(w.category, SkippedRecordWarning)]
    for w in others:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)


def write_report_dir(out: Path, runs: list[dict], overwrite: bool = False, meta: dict | None = None) -> Path:
    """Write report.json / report.md / PNGs atomically into ``out`` (marked as radarviz's)."""
    from core.metrics.report import write_report

    with atomic_dir(out, overwrite, kind="report") as tmp:
        write_report(tmp, runs, meta=meta)
    return out


def compared_forward(model: NVRadarNet, backend: str, precision: str, calib: list[np.ndarray] | None,
                     session: InferenceSession | None = None) -> tuple[SessionForward, ParityAccumulator, list[float]]:
    """(forward for evaluate_frames, ParityAccumulator against PyTorch fp32 eager, latencies in ms);
    ``session``: one loaded before for the same model and setting (a Ray worker's), reused."""
    import torch

    from core.inference import load_session
    from core.inference.parity import ParityAccumulator

    if session is None:
        session = load_session(model, backend=backend, precision=precision, calib=calib)
    acc = ParityAccumulator()
    latency: list[float] = []

    def fwd(x: torch.Tensor) -> dict[str, torch.Tensor]:
        xn = x.detach().cpu().numpy()
        out, ms = session.infer(xn)
        latency.append(ms)
        with torch.inference_mode():
            ref = {k: v.float().numpy() for k, v in model(x).items()}
        acc.process(ref, out)
        return {k: torch.from_numpy(v) for k, v in out.items()}
    return SessionForward(fwd, session), acc, latency


def pooled_f(det: dict, cls: str) -> float:
    """F-score of one class over all range bins (from the TP/FP/FN counts at the checkpoint's thresholds)."""
    from core.metrics.detection import precision_recall_f

    c = det["counts"][cls]
    tp, fp, fn = (sum(v[k] for v in c.values()) for k in ("tp", "fp", "fn"))
    return precision_recall_f(tp, fp, fn)[2]
