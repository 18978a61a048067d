"""``radarviz eval``: run checkpoints over labelled frames and write a report folder.

    radarviz eval --checkpoint CKPT [--checkpoint CKPT2 ...] --data SOURCE [--data ...] --out DIR
                  [--overwrite] [--frames N] [--every K] [--precision fp32|bf16|int8[,...]] [--labels FILE]

SOURCE is the short form of ``core.sources.parse_spec`` (``synthetic:urban:seed=101``) or a session
folder (its session.toml ``[source]`` table). CKPT is a checkpoint path or ``bundled``.
Each checkpoint is one *run* (one column of the report tables); all ``--data`` sources are pooled.

Per frame, with the checkpoint's own Config (grid, norm, accum, labels, freespace, eval):
``core.data.prepare_frame`` (accumulate -> rasterize -> propagate labels -> free-space target at the
head grid), the network, ``core.model.decode`` with a low score floor (``--min-score``, so AP sees
the whole precision-recall curve; the F-score tables use the checkpoint's ``model.score_thresholds``)
and p_occ = softmax(occ)[:, 1]. Labels that propagation drops (fewer than 4 detections within 70 m,
or marked ignored) are evaluated as *ignored* (neither misses nor false positives); boxes with
invalid size are left out. ``--labels FILE`` (a ``radarviz-labels/1`` file, see ``core.sources.relabel``)
replaces the labels of the frames it lists with the corrected ones (their ``ignore`` marks are
evaluated as ignored); it applies to exactly one ``--data`` source (more -> DataError).

Progress for the app: lines ``progress: I/N <run name>`` on stdout (I frames done of N in all runs),
then ``report: DIR`` when the folder is in place. The folder is written with ``core.fsio.atomic_dir``
(a temp folder beside DIR, marked as radarviz's, renamed at the end), so DIR is never half-written, and
``--overwrite`` replaces DIR only when radarviz wrote it (its marker file); any other DIR -> exit 2
naming it, nothing touched. Bad input (no frames, no labelled frames, DIR exists without
``--overwrite``, a checkpoint that does not load, a bad source) -> DataError (exit 2 from the CLI)
before anything is written.

Records the readers skipped (``core.errors.SkippedRecordWarning``, e.g. a sweep that cannot be read)
are collected while the data is read and listed in report.json (``skipped``) and report.md, counted
and deduplicated by message.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from core.cli import run_cli
from core.config import Config, read_toml
from core.errors import DataError, SkippedRecordWarning
from core.fsio import atomic_dir, check_replaceable
from core.types import Boxes, Sequence

__all__ = ["add_arguments", "run", "open_data", "load_model", "prepared_frames", "PreparedFrame",
           "evaluate_frames", "make_forward", "write_report_dir", "collect_skips", "PRECISIONS"]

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


# --------------------------------------------------------------------------------------------- inputs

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


def load_model(ckpt: str):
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


def make_forward(model, precision: str = "fp32", calib: list[np.ndarray] | None = None) -> Callable:
    """A callable x (B,5,H,W) float tensor -> output dict of float32 logits, at the given precision.

    int8 builds the statically quantised model with ``core.export.quantize_int8`` (calib: inputs).
    """
    import torch

    if precision == "fp32":
        def fwd(x):
            with torch.inference_mode():
                return model(x)
        return fwd
    if precision == "bf16":
        def fwd(x):
            with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
                out = model(x)
            return {k: v.float() for k, v in out.items()}
        return fwd
    if precision == "int8":
        from core.export import quantize_int8

        if not calib:
            raise DataError("int8 needs calibration frames (none were available)")
        q = quantize_int8(model, [torch.from_numpy(c)[None] for c in calib])

        def fwd(x):
            with torch.inference_mode():
                return q(x)
        return fwd
    raise DataError(f"precision {precision!r} is not one of {list(PRECISIONS)}")


def evaluate_frames(forward: Callable, frames: Iterable[PreparedFrame], cfg: Config, *,
                    min_score: float = DEFAULT_MIN_SCORE, progress: Callable[[int], None] | None = None) -> dict:
    """Run ``forward`` over prepared frames; {"detection": ..., "freespace": ..., "n_frames": N}."""
    import torch

    from core.metrics.detection import DetectionEvaluator
    from core.metrics.freespace import FreespaceEvaluator
    from core.model import decode

    det = DetectionEvaluator(cfg.eval, score_thresholds=tuple(cfg.model.score_thresholds))
    fs = FreespaceEvaluator(cfg.eval, grid=cfg.grid.scaled(2))
    floor = (float(min_score),) * cfg.model.num_classes
    n = 0
    for f in frames:
        out = forward(torch.from_numpy(f.x)[None])
        preds = decode(out, cfg.grid, floor)[0]
        p_occ = torch.softmax(out["occ"].float(), dim=1)[0, 1].numpy()
        det.process(preds, f.gts)
        fs.process(p_occ, f.target)
        n += 1
        if progress:
            progress(n)
    return {"detection": det.evaluate(), "freespace": fs.evaluate(), "n_frames": n}


# ------------------------------------------------------------------------------------------- output

check_out_dir = check_replaceable  # the names core.export imports from here; both are core.fsio's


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


# ---------------------------------------------------------------------------------------------- CLI

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", action="append", required=True, metavar="CKPT",
                   help="checkpoint path or 'bundled' (repeat for several columns)")
    p.add_argument("--data", action="append", required=True, metavar="SOURCE",
                   help="synthetic:urban:seed=101, nuscenes:/path[:scene], rosbag:/path, or a session folder (repeat to pool)")
    p.add_argument("--out", required=True, metavar="DIR", help="report folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report folder")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="at most N frames per source")
    p.add_argument("--every", type=int, default=1, metavar="K", help="use every K-th frame")
    p.add_argument("--precision", default="fp32", metavar="P[,P...]",
                   help="network precision: fp32, bf16 or int8; a comma list gives one run per precision "
                        "and checkpoint (e.g. fp32,int8)")
    p.add_argument("--calib-frames", type=int, default=8, metavar="N",
                   help="int8: frames (inputs only) for calibration, taken from the first source")
    p.add_argument("--min-score", type=float, default=DEFAULT_MIN_SCORE,
                   help="score floor of the decoded boxes for AP (F-score uses the checkpoint's thresholds)")
    p.add_argument("--labels", default=None, metavar="FILE",
                   help="corrected labels (radarviz-labels/1 JSON, e.g. from radarviz export-labels) of the one "
                        "--data source; they replace its labels on the frames they list")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")


def _progress_line(i: int, n: int, name: str) -> None:
    print(f"progress: {i}/{n} {name}", flush=True)


def run(args: argparse.Namespace) -> int:
    with collect_skips() as skips:
        return _run(args, skips)


def _run(args: argparse.Namespace, skips: Skips) -> int:
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    check_replaceable(out, args.overwrite)
    if args.frames is not None and args.frames < 1:
        raise DataError(f"--frames must be at least 1, got {args.frames}")
    if args.every < 1:
        raise DataError(f"--every must be at least 1, got {args.every}")
    precisions = [x.strip() for x in str(args.precision).split(",") if x.strip()]
    bad = [x for x in precisions if x not in PRECISIONS]
    if bad or not precisions:
        raise DataError(f"--precision {args.precision!r}: each must be one of {list(PRECISIONS)}")
    corrected = None
    if getattr(args, "labels", None):
        from core.sources.relabel import load_corrected_labels

        corrected = load_corrected_labels(args.labels)
        if len(args.data) != 1:
            raise DataError(f"--labels applies to exactly one --data source, got {len(args.data)} "
                            f"(pass the one sequence the labels were made on)", path=args.labels)
    models = [load_model(c) for c in args.checkpoint]  # fail early on a bad checkpoint
    sources = [open_data(d) for d in args.data]
    if corrected is not None:
        from core.sources.relabel import with_labels

        sources = [(with_labels(seq, corrected), name) for seq, name in sources]
    plan: list[tuple[Sequence, str, list[int]]] = []
    for seq, name in sources:
        idx = list(range(0, len(seq), args.every))
        if args.frames is not None:
            idx = idx[: args.frames]
        labelled = [i for i in idx if seq[i].boxes is not None]
        plan.append((seq, name, labelled))
        if not idx:
            raise DataError("the data source has no frames", path=name)
    n_per_model = sum(len(ix) for _, _, ix in plan)
    if n_per_model == 0:
        raise DataError("none of the selected frames has labels (nothing to evaluate)",
                        path=", ".join(n for _, n, _ in plan))
    total = n_per_model * len(models) * len(precisions)
    done = 0
    runs = []
    stems = [p.stem for _, _, p in models]
    jobs = [(mi, prec) for mi in range(len(models)) for prec in precisions]
    for mi, precision in jobs:
        model, cfg, path = models[mi]
        res = f"{cfg.grid.size_px}x{cfg.grid.size_px}"
        name = f"{stems[mi]} {res}" if stems.count(stems[mi]) == 1 else f"{stems[mi]}#{mi + 1} {res}"
        if precision != "fp32" or len(precisions) > 1:
            name += f" {precision}"
        calib = None
        if precision == "int8":
            seq0, src0, ix0 = plan[0]
            calib = [f.x for f in prepared_frames(seq0, cfg, ix0[: args.calib_frames], src0)]

        def frames() -> Iterator[PreparedFrame]:
            for seq, src, ix in plan:
                yield from prepared_frames(seq, cfg, ix, src)

        def tick(k: int, base=done, name=name) -> None:
            _progress_line(base + k, total, name)

        t0 = time.perf_counter()
        forward = make_forward(model, precision, calib)
        result = evaluate_frames(forward, frames(), cfg, min_score=args.min_score, progress=tick)
        done += result["n_frames"]
        runs.append({"name": name, "checkpoint": str(path), "resolution": res, "precision": precision,
                     "data": [n for _, n, _ in plan], "frames": {n: ix for _, n, ix in plan},
                     "n_frames": result["n_frames"], "seconds": time.perf_counter() - t0,
                     "score_thresholds": list(cfg.model.score_thresholds), "min_score": args.min_score,
                     "detection": result["detection"], "freespace": result["freespace"]})
    meta = {"created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "command": " ".join(sys.argv),
            "skipped": skips.summary()}
    write_report_dir(out, runs, args.overwrite, meta)
    if skips.total:
        print(f"skipped {skips.total} record{'s' if skips.total > 1 else ''} while reading the data "
              f"({len(skips.counts)} distinct; listed in the report)", file=sys.stderr)
    for r in runs:
        d, f = r["detection"], r["freespace"]
        print(f"{r['name']}: vehicle AP {d['ap']['vehicle']:.3f}, mAP {d['map']:.3f}, free-space IoU "
              f"{f['iou']:.3f}, RDM MAE {f['rdm_mae']:.2f} m, OccNet mIoU {f['occnet']['miou']:.3f} "
              f"({r['n_frames']} frames, {r['seconds']:.1f} s)")
    print(f"report: {out}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli("evaluate", add_arguments, run, __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())
