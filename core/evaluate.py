"""``radarviz eval``: run checkpoints over labelled frames and write a report folder.

    radarviz eval --checkpoint CKPT [--checkpoint CKPT2 ...] --data SOURCE [--data ...] --out DIR
                  [--overwrite] [--frames N] [--frame-stride K] [--precision fp32|bf16|int8[,...]] [--labels FILE]
                  [--backend torch|openvino|onnxruntime[,...]] [--parity-out FILE]
                  [--ray local|auto|ADDRESS [--ray-cpus N] [--ray-chunk N] [--resume]]

SOURCE is the short form of ``core.sources.parse_spec`` (``synthetic:urban:seed=101``) or a session
folder (its session.toml ``[source]`` table). CKPT is a checkpoint path or ``bundled``.
Each checkpoint is one *run* (one column of the report tables, named by the checkpoint's file stem, or
by its run id for a training run's ``<run id>/out/model.pt``: :func:`run_stem`); all ``--data`` sources are pooled.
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
invalid size are left out. ``--labels FILE`` (a ``radarviz-label-corrections/1`` file, see ``core.sources.relabel``)
replaces the labels of the frames it lists with the corrected ones (their ``ignore`` marks are
evaluated as ignored); it applies to exactly one ``--data`` source (more -> DataError).

Progress: one bar per run on stderr at a terminal; for the app (stdout not a terminal) lines
``progress: I/N <run name>`` on stdout (I frames done of N in all runs), see ``core.progress``;
then ``report: DIR`` when the folder is in place. The folder is written with ``core.fsio.atomic_dir``
(a temp folder beside DIR, marked as radarviz's, renamed at the end), so DIR is never half-written, and
``--overwrite`` replaces DIR only when radarviz wrote it (its marker file); any other DIR -> exit 2
naming it, nothing touched. Bad input (no frames, no labelled frames, DIR exists without
``--overwrite``, a checkpoint that does not load, a bad source) -> DataError (exit 2 from the CLI)
before anything is written.

``--ray``: the frames run as Ray tasks (``core.evaluate_ray``: one per run, source and chunk of
``--ray-chunk`` frames), merged into the same report.json (report.json then names the cluster and
the task count under ``cluster``; docs/cluster.md).

Records the readers skipped (``core.errors.SkippedRecordWarning``, e.g. a sweep that cannot be read)
are collected while the data is read and listed in report.json (``skipped``) and report.md, counted
and deduplicated by message.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from core.cli import run_cli
from core.cluster.work import add_ray_arguments, spec_of
from core.config import Config
from core.errors import DataError
from core.fsio import check_replaceable
from core.memory import check_memory
from core.progress import progress_bar
from core.runio import (
    DEFAULT_MIN_SCORE,
    PRECISIONS,
    PreparedFrame,
    Skips,
    collect_skips,
    compared_forward,
    evaluate_frames,
    load_model,
    make_forward,
    open_data,
    pooled_f,
    prepared_frames,
    write_report_dir,
)
from core.timing import print_table
from core.types import Sequence

# run I/O names re-exported from core.runio, where new code imports them from
__all__ = ["add_arguments", "run", "main", "open_data", "load_model", "prepared_frames", "PreparedFrame",
           "evaluate_frames", "make_forward", "write_report_dir", "collect_skips", "PRECISIONS"]

Plan = list[tuple[Sequence, str, list[int]]]  # (sequence, source name, labelled frame indices) per --data


class _OldSpelling(argparse.Action):
    """``--every K``: the old name of ``--frame-stride K``; accepted with a one-line notice on stderr."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: object,
                 option_string: str | None = None) -> None:
        print("radarviz eval: --every is now --frame-stride (the same flag as radarviz train)", file=sys.stderr)
        setattr(namespace, self.dest, values)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", action="append", required=True, metavar="CKPT",
                   help="checkpoint path or 'bundled' (repeat for several columns)")
    p.add_argument("--data", action="append", required=True, metavar="SOURCE",
                   help="synthetic:urban:seed=101, nuscenes:/path[:scene], rosbag:/path, or a session folder (repeat to pool)")
    p.add_argument("--out", required=True, metavar="DIR", help="report folder to create")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report folder")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="at most N frames per source")
    p.add_argument("--frame-stride", dest="every", type=int, default=1, metavar="K",
                   help="use every K-th frame (as radarviz train --frame-stride)")
    p.add_argument("--every", dest="every", type=int, action=_OldSpelling, help=argparse.SUPPRESS)
    p.add_argument("--precision", default=None, metavar="P[,P...]",
                   help="network precision: fp32, bf16 or int8; a comma list gives one run per precision "
                        "and checkpoint (e.g. fp32,int8). Without --precision and --backend: each checkpoint's "
                        "default setting on this machine, the one the app, review and sweep run")
    p.add_argument("--backend", default=None, metavar="B[,B...]",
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
                   help="corrected labels (radarviz-label-corrections/1 JSON, e.g. from radarviz export-labels) of the one "
                        "--data source; they replace its labels on the frames they list")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    add_ray_arguments(p, resume=True)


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


def _calibration(plan: Plan, cfg: Config, n: int) -> tuple[list[np.ndarray], str]:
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


def _parity_entry(r: dict) -> dict:
    return {"backend": r["backend"], "precision": r["precision"], "latency_ms": r["latency_ms"],
            "vehicle_ap": r["detection"]["ap"]["vehicle"], "vehicle_f": pooled_f(r["detection"], "vehicle"),
            "map": r["detection"]["map"], "freespace_iou": r["freespace"]["iou"], "parity": r["parity"],
            "n_frames": r["n_frames"]}


def _print_parity(runs: list[dict]) -> None:
    """The side-by-side table: outputs against PyTorch fp32 and the metrics against the torch fp32 run."""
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


def _progress_line(base: int, total: int, name: str) -> Callable[[int, int], str]:
    """The app's record of one run: ``progress: I/N <run name>``, I frames done of N in all runs."""
    return lambda i, _n: f"progress: {base + i}/{total} {name}"


def run(args: argparse.Namespace) -> int:
    with collect_skips() as skips:
        return _run(args, skips)


def _precisions(args: argparse.Namespace) -> list[str]:
    if args.frames is not None and args.frames < 1:
        raise DataError(f"--frames must be at least 1, got {args.frames}")
    if args.every < 1:
        raise DataError(f"--frame-stride must be at least 1, got {args.every}")
    precisions = [x.strip().lower() for x in str(args.precision or "fp32").split(",") if x.strip()]
    bad = [x for x in precisions if x not in PRECISIONS]
    if bad or not precisions:
        raise DataError(f"--precision {args.precision!r}: each must be one of {list(PRECISIONS)}")
    return precisions


def _corrected_labels(args: argparse.Namespace) -> Any:
    """The --labels file, read (None without one); it must go with exactly one --data source."""
    if not getattr(args, "labels", None):
        return None
    from core.sources.relabel import load_corrected_labels

    corrected = load_corrected_labels(args.labels)
    if len(args.data) != 1:
        raise DataError(f"--labels applies to exactly one --data source, got {len(args.data)} "
                        f"(pass the one sequence the labels were made on)", path=args.labels)
    return corrected


def _plan(args: argparse.Namespace, corrected: Any) -> Plan:
    """The --data sources (with the corrected labels applied) and their labelled frames under --every / --frames."""
    sources = [open_data(d) for d in args.data]
    if corrected is not None:
        from core.sources.relabel import with_labels

        sources = [(with_labels(seq, corrected), name) for seq, name in sources]
    plan: Plan = []
    for seq, name in sources:
        idx = list(range(0, len(seq), args.every))
        if args.frames is not None:
            idx = idx[: args.frames]
        labelled = [i for i in idx if seq[i].boxes is not None]
        plan.append((seq, name, labelled))
        if not idx:
            raise DataError("the data source has no frames", path=name)
    if sum(len(ix) for _, _, ix in plan) == 0:
        raise DataError("none of the selected frames has labels (nothing to evaluate)",
                        path=", ".join(n for _, n, _ in plan))
    return plan


_RUN_FILES = ("model", "checkpoint")  # the file names a training run writes (core.train)


def run_stem(checkpoint: Path) -> str:
    """A checkpoint's name in the report's columns: its file stem, or for a training run's own file
    (``<run id>/out/model.pt``, ``<run id>/checkpoint.pt``, every app-trained one is ``model.pt``) the
    run id (``<run id> checkpoint`` for the last checkpoint, which is not the final model)."""
    p = Path(checkpoint)
    if p.stem not in _RUN_FILES:
        return p.stem
    run = p.parent.parent if p.parent.name == "out" else p.parent
    if not run.name:
        return p.stem
    return run.name if p.stem == "model" else f"{run.name} {p.stem}"


def _run_name(stem: str, unique: bool, mi: int, res: str, backend: str, precision: str, backends: list[str],
              several: bool) -> str:
    name = f"{stem} {res}" if unique else f"{stem}#{mi + 1} {res}"
    if backend != "torch" or len(backends) > 1:
        name += f" {backend}"
    if precision != "fp32" or several:
        name += f" {precision}"
    return name


def _run(args: argparse.Namespace, skips: Skips) -> int:
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
    out = Path(args.out)
    check_replaceable(out, args.overwrite, kind="report")
    precisions = _precisions(args)
    by_default = args.precision is None and getattr(args, "backend", None) is None
    settings = _settings(str(getattr(args, "backend", None) or "torch"), precisions)
    corrected = _corrected_labels(args)
    spec_of(args)  # a bad --ray fails before anything is loaded
    models = [load_model(c) for c in args.checkpoint]  # fail early on a bad checkpoint
    for _, cfg, path in models:  # and on one whose grid cannot fit in this machine's memory
        check_memory(cfg, "eval", path)
    plan = _plan(args, corrected)  # refuses data without labels before any setting is timed
    per_model = [settings] * len(models)
    if by_default:  # each checkpoint on its one default setting (core.inference.choice.default_for)
        from core.inference.choice import default_for

        per_model = []
        for _, _, path in models:
            b, prec, why = default_for(path)
            print(f"inference: {path.name}: {b} {prec} ({why})", flush=True)
            per_model.append([(b, prec)])
        settings = list(dict.fromkeys(k for ks in per_model for k in ks))
    backends = list(dict.fromkeys(b for b, _ in settings))
    stems = [run_stem(p) for _, _, p in models]
    jobs = []  # (model index, backend, precision, run name, calibration inputs, calibration note)
    for mi, backend, precision in [(k, be, prec) for k in range(len(models)) for be, prec in per_model[k]]:
        cfg = models[mi][1]
        res = f"{cfg.grid.size_px}x{cfg.grid.size_px}"
        name = _run_name(stems[mi], stems.count(stems[mi]) == 1, mi, res, backend, precision, backends,
                         len(per_model[mi]) > 1)
        calib, calib_note = _calibration(plan, cfg, args.calib_frames) if precision == "int8" else (None, "")
        jobs.append((mi, backend, precision, name, calib, calib_note))
    spec = spec_of(args)
    if spec is None:
        outcomes, cluster = _local_outcomes(jobs, models, plan, args.min_score), None
    else:
        from core.evaluate_ray import cluster_outcomes

        outcomes, cluster = cluster_outcomes(spec, jobs, models, plan, args)
    runs = []
    for (mi, backend, precision, name, _, calib_note), o in zip(jobs, outcomes):
        _, cfg, path = models[mi]
        runs.append({"name": name, "checkpoint": str(path), "resolution": f"{cfg.grid.size_px}x{cfg.grid.size_px}",
                     "backend": backend, "precision": precision, "session": o["session"],
                     "data": [n for _, n, _ in plan], "frames": {n: ix for _, n, ix in plan},
                     "n_frames": o["n_frames"], "seconds": o["seconds"],
                     "latency_ms": float(np.median(o["latency_ms"])) if o["latency_ms"] else float("nan"),
                     "parity": o["parity"], "calibration": calib_note,
                     "score_thresholds": list(cfg.model.score_thresholds), "min_score": args.min_score,
                     "detection": o["detection"], "freespace": o["freespace"]})
    meta: dict[str, Any] = {"created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "command": " ".join(sys.argv),
            "skipped": skips.summary()}
    if cluster is not None:
        meta["cluster"] = cluster
    write_report_dir(out, runs, args.overwrite, meta)
    if cluster is not None:
        from core.cluster.work import ChunkStore

        ChunkStore(out, False).clear()  # the finished tasks were kept for --resume only
    _print_summary(runs, skips)
    if getattr(args, "parity_out", None):
        _write_parity_records(Path(args.parity_out), models, runs, meta["created_utc"], [n for _, n, _ in plan])
    print(f"report: {out}", flush=True)
    return 0


def _local_outcomes(jobs: list[tuple], models: list[Any], plan: Plan, min_score: float) -> list[dict[str, Any]]:
    """Each run's metrics in this process, frame after frame (one bar per run; "progress: I/N name" lines)."""
    total, done, out = sum(len(ix) for _, _, ix in plan) * len(jobs), 0, []
    for mi, backend, precision, name, calib, _ in jobs:
        model, cfg, _ = models[mi]

        def frames(cfg: Config = cfg) -> Iterator[PreparedFrame]:
            for seq, src, ix in plan:
                yield from prepared_frames(seq, cfg, ix, src)

        t0 = time.perf_counter()
        forward, parity, latency = compared_forward(model, backend, precision, calib)
        with progress_bar(sum(len(ix) for _, _, ix in plan), f"eval {name}",
                          record=_progress_line(done, total, name)) as bar:  # one bar per run
            result = evaluate_frames(forward, frames(), cfg, min_score=min_score, progress=bar.set)
        done += result["n_frames"]
        out.append({**result, "parity": parity.result(), "latency_ms": latency, "session": forward.session.name,
                    "seconds": time.perf_counter() - t0})
    return out


def _print_summary(runs: list[dict[str, Any]], skips: Skips) -> None:
    if skips.total:
        print(f"skipped {skips.total} record{'s' if skips.total > 1 else ''} while reading the data "
              f"({len(skips.counts)} distinct; listed in the report)", file=sys.stderr)
    for r in runs:
        d, f = r["detection"], r["freespace"]
        print(f"{r['name']}: vehicle AP {d['ap']['vehicle']:.3f}, mAP {d['map']:.3f}, free-space IoU "
              f"{f['iou']:.3f}, RDM MAE {f['rdm_mae']:.2f} m, OccNet mIoU {f['occnet']['miou']:.3f} "
              f"({r['n_frames']} frames, {r['seconds']:.1f} s)")
    _print_parity(runs)


def _write_parity_records(dest0: Path, models: list[Any], runs: list[dict[str, Any]], created_utc: str,
                          data: list[str]) -> None:
    """One parity record per checkpoint (``-<k>`` before the suffix when there are several)."""
    from core.inference.choice import write_record

    for mi, (_, _, path) in enumerate(models):
        entries = [_parity_entry(r) for r in runs if r["checkpoint"] == str(path)]
        dest = dest0 if len(models) == 1 else dest0.with_name(f"{dest0.stem}-{mi + 1}{dest0.suffix}")
        write_record(dest, str(path), entries, meta={"created_utc": created_utc, "data": data})
        print(f"parity record: {dest}")


def main(argv: list[str] | None = None) -> int:
    return run_cli("evaluate", add_arguments, run, __doc__, argv)


if __name__ == "__main__":
    sys.exit(main())
