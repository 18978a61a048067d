"""``radarviz eval``: run checkpoints over labelled frames and write a report folder.

    radarviz eval --checkpoint CKPT [--checkpoint CKPT2 ...] --data SOURCE [--data ...] --out DIR
                  [--overwrite] [--frames N] [--every K] [--precision fp32|bf16|int8[,...]] [--labels FILE]
                  [--backend torch|openvino|onnxruntime[,...]] [--parity-out FILE]

SOURCE is the short form of ``core.sources.parse_spec`` (``synthetic:urban:seed=101``) or a session
folder (its session.toml ``[source]`` table). CKPT is a checkpoint path or ``bundled``.
Each checkpoint is one *run* (one column of the report tables); all ``--data`` sources are pooled.
``--backend`` x ``--precision`` gives one run per combination a backend offers, each through
:func:`core.inference.load_session`, with its median forward latency and its parity against PyTorch
fp32 eager on the same frames (per head; printed as one table beside the metric differences,
``--parity-out`` writes it as the record the app chooses its default from).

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


def make_forward(model, precision: str = "fp32", calib: list[np.ndarray] | None = None,
                 backend: str = "torch") -> Callable:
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

    def fwd(x):
        return {k: torch.from_numpy(v) for k, v in session.run(x.detach().cpu().numpy()).items()}
    fwd.session = session  # type: ignore[attr-defined]
    return fwd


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
        preds = decode(out, cfg.grid, floor, peak_kernel=cfg.model.peak_kernel)[0]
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
    p.add_argument("--backend", default="torch", metavar="B[,B...]",
                   help="inference backend: torch or openvino (pip install radarviz[openvino]); a comma list "
                        "gives one run per backend, precision and checkpoint, side by side with parity "
                        "against PyTorch fp32")
    p.add_argument("--calib-frames", type=int, default=8, metavar="N",
                   help="int8: frames (inputs only) for calibration, from the first source, outside the "
                        "evaluated frames where it has any")
    p.add_argument("--parity-out", default=None, metavar="FILE",
                   help="also write a parity record (radarviz-parity/1 JSON; the app reads "
                        "<checkpoint stem>.parity.json beside a checkpoint to pick its default)")
    p.add_argument("--min-score", type=float, default=DEFAULT_MIN_SCORE,
                   help="score floor of the decoded boxes for AP (F-score uses the checkpoint's thresholds)")
    p.add_argument("--labels", default=None, metavar="FILE",
                   help="corrected labels (radarviz-labels/1 JSON, e.g. from radarviz export-labels) of the one "
                        "--data source; they replace its labels on the frames they list")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")


def _settings(text: str, precisions: list[str]) -> list[tuple[str, str]]:
    """(backend, precision) runs of --backend x --precision that the backends offer here; DataError
    for an unknown or unavailable backend, or a precision that none of the given backends offers."""
    from core.inference import BACKENDS, checked_backends

    names = checked_backends(text)
    if not names:
        raise DataError(f"--backend {text!r}: give at least one of {list(BACKENDS)}")
    out = [(b, p) for b in names for p in precisions if p in BACKENDS[b].precisions()]
    missing = [p for p in precisions if all(p not in BACKENDS[b].precisions() for b in names)]
    if missing:
        raise DataError(f"--backend {','.join(names)} does not offer {missing} here "
                        f"({', '.join(f'{b}: {list(BACKENDS[b].precisions())}' for b in names)})")
    return out


def _calibration(plan, cfg: Config, n: int) -> tuple[list[np.ndarray], str]:
    """int8 calibration inputs: n labelled frames of the first source that are not evaluated (spread
    over the sequence), else the first evaluated ones (said in the returned note)."""
    seq0, src0, ix0 = plan[0]
    used = set(ix0)
    spare = [i for i in range(len(seq0)) if i not in used]
    if spare:
        pick = [spare[int(j)] for j in np.linspace(0, len(spare) - 1, min(n, len(spare)))]
        frames = [f.x for f in prepared_frames(seq0, cfg, dict.fromkeys(pick), src0)]
        if frames:
            return frames, f"{len(frames)} frames of {src0} outside the evaluated ones"
    frames = [f.x for f in prepared_frames(seq0, cfg, ix0[:n], src0)]
    return frames, f"{len(frames)} of the evaluated frames of {src0} (no other labelled frames)"


def _compared_forward(model, backend: str, precision: str, calib):
    """(forward for evaluate_frames, ParityAccumulator against PyTorch fp32 eager, latencies in ms)."""
    import torch

    from core.inference import load_session
    from core.inference.parity import ParityAccumulator

    session = load_session(model, backend=backend, precision=precision, calib=calib)
    acc, latency = ParityAccumulator(), []

    def fwd(x):
        xn = x.detach().cpu().numpy()
        out, ms = session.infer(xn)
        latency.append(ms)
        with torch.inference_mode():
            ref = {k: v.float().numpy() for k, v in model(x).items()}
        acc.process(ref, out)
        return {k: torch.from_numpy(v) for k, v in out.items()}
    fwd.session = session  # type: ignore[attr-defined]
    return fwd, acc, latency


def _pooled_f(det: dict, cls: str) -> float:
    """F-score of one class over all range bins (from the TP/FP/FN counts at the checkpoint's thresholds)."""
    c = det["counts"][cls]
    tp = sum(v["tp"] for v in c.values())
    fp = sum(v["fp"] for v in c.values())
    fn = sum(v["fn"] for v in c.values())
    return 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else float("nan")


def _parity_entry(r: dict) -> dict:
    return {"backend": r["backend"], "precision": r["precision"], "latency_ms": r["latency_ms"],
            "vehicle_ap": r["detection"]["ap"]["vehicle"], "vehicle_f": _pooled_f(r["detection"], "vehicle"),
            "map": r["detection"]["map"], "freespace_iou": r["freespace"]["iou"], "parity": r["parity"],
            "n_frames": r["n_frames"]}


def _print_parity(runs: list[dict]) -> None:
    """The side-by-side table: outputs against PyTorch fp32 and the metrics against the torch fp32 run."""
    from core.bench.common import print_table
    from core.inference.choice import TOLERANCE, passes

    rows = []
    for r in runs:
        e = _parity_entry(r)
        ref = next((_parity_entry(q) for q in runs if q["checkpoint"] == r["checkpoint"]
                    and (q["backend"], q["precision"]) == ("torch", "fp32")), None)
        h = r["parity"]["heads"]
        row = {"run": r["name"], "fwd ms": e["latency_ms"],
               "cls max|rel": f"{h['cls']['max_abs']:.2g}|{h['cls']['rel']:.1e}",
               "reg max|rel": f"{h['reg']['max_abs']:.2g}|{h['reg']['rel']:.1e}",
               "occ max|rel": f"{h['occ']['max_abs']:.2g}|{h['occ']['rel']:.1e}",
               "prob max": r["parity"]["cls_prob_max_abs"], "p_occ max": r["parity"]["p_occ_max_abs"],
               "veh AP": e["vehicle_ap"], "veh F": e["vehicle_f"], "fs IoU": e["freespace_iou"]}
        if ref is not None:
            row.update({"dAP": e["vehicle_ap"] - ref["vehicle_ap"], "dF": e["vehicle_f"] - ref["vehicle_f"],
                        "dIoU": e["freespace_iou"] - ref["freespace_iou"],
                        "parity": "pass" if passes(e, ref) else "FAIL"})
        rows.append(row)
    print_table(f"parity against PyTorch fp32 (outputs: max abs | relative error per head over the frames; "
                f"metrics: differences to the torch fp32 run, pass = each within {TOLERANCE})", rows,
                ["run", "fwd ms", "cls max|rel", "reg max|rel", "occ max|rel", "prob max", "p_occ max",
                 "veh AP", "dAP", "veh F", "dF", "fs IoU", "dIoU", "parity"])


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
    precisions = [x.strip().lower() for x in str(args.precision).split(",") if x.strip()]
    bad = [x for x in precisions if x not in PRECISIONS]
    if bad or not precisions:
        raise DataError(f"--precision {args.precision!r}: each must be one of {list(PRECISIONS)}")
    settings = _settings(str(getattr(args, "backend", "torch") or "torch"), precisions)
    backends = list(dict.fromkeys(b for b, _ in settings))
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
    total = n_per_model * len(models) * len(settings)
    done = 0
    runs = []
    stems = [p.stem for _, _, p in models]
    jobs = [(mi, be, prec) for mi in range(len(models)) for be, prec in settings]
    several = len(settings) > 1
    calib_note = ""
    for mi, backend, precision in jobs:
        model, cfg, path = models[mi]
        res = f"{cfg.grid.size_px}x{cfg.grid.size_px}"
        name = f"{stems[mi]} {res}" if stems.count(stems[mi]) == 1 else f"{stems[mi]}#{mi + 1} {res}"
        if backend != "torch" or len(backends) > 1:
            name += f" {backend}"
        if precision != "fp32" or several:
            name += f" {precision}"
        calib = None
        if precision == "int8":
            calib, calib_note = _calibration(plan, cfg, args.calib_frames)

        def frames() -> Iterator[PreparedFrame]:
            for seq, src, ix in plan:
                yield from prepared_frames(seq, cfg, ix, src)

        def tick(k: int, base=done, name=name) -> None:
            _progress_line(base + k, total, name)

        t0 = time.perf_counter()
        forward, parity, latency = _compared_forward(model, backend, precision, calib)
        result = evaluate_frames(forward, frames(), cfg, min_score=args.min_score, progress=tick)
        done += result["n_frames"]
        runs.append({"name": name, "checkpoint": str(path), "resolution": res, "backend": backend,
                     "precision": precision, "session": forward.session.name,
                     "data": [n for _, n, _ in plan], "frames": {n: ix for _, n, ix in plan},
                     "n_frames": result["n_frames"], "seconds": time.perf_counter() - t0,
                     "latency_ms": float(np.median(latency)) if latency else float("nan"),
                     "parity": parity.result(), "calibration": calib_note if precision == "int8" else "",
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
    _print_parity(runs)
    if getattr(args, "parity_out", None):
        from core.inference.choice import write_record

        for mi, (_, _, path) in enumerate(models):
            entries = [_parity_entry(r) for r in runs if r["checkpoint"] == str(path)]
            dest = Path(args.parity_out)
            if len(models) > 1:
                dest = dest.with_name(f"{dest.stem}-{mi + 1}{dest.suffix}")
            write_record(dest, str(path), entries, meta={"created_utc": meta["created_utc"],
                                                         "data": [n for _, n, _ in plan]})
            print(f"parity record: {dest}")
    print(f"report: {out}", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli("evaluate", add_arguments, run, __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())
