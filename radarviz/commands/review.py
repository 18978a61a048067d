"""``radarviz review``: the ranked review queue of one data source and checkpoint, as JSON.

    radarviz review --checkpoint CKPT --data SPEC [--labels FILE] --out FILE.json
                    [--backend B --precision P] [--frames N] [--overwrite]
                    [--ray local|auto|ADDRESS [--ray-cpus N] [--ray-chunk N]]

SPEC as ``radarviz eval`` (``synthetic:urban:seed=101``, ``nuscenes:/path[:scene]``, ``rosbag:/path`` or
a session folder); CKPT a checkpoint path or ``bundled``; FILE a ``radarviz-label-corrections/1`` file (e.g. from
``radarviz export-labels``) whose frames replace the source's labels. Writes
``{"format": "radarviz-review/2", "items": [...], "meta": {...}}``, one row per object ranked best first (docs/review.md).
Progress: one bar on stderr at a terminal; for the app, lines ``progress: I/N`` on stdout every 10 frames
(``core.progress``; ``--quiet``: neither). ``--ray``: the network stage of every ``--ray-chunk`` frames
is one Ray task (``core.review.cluster``); the same queue, and meta names the cluster. An existing FILE
is replaced only with ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from core.errors import DataError
from core.fsio import atomic_write, check_file_replaceable, json_format_of
from core.progress import progress_bar

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--checkpoint", required=True, metavar="CKPT", help="checkpoint path or 'bundled'")
    p.add_argument("--data", required=True, metavar="SPEC",
                   help="synthetic:urban:seed=101, nuscenes:/path[:scene], rosbag:/path, or a session folder")
    p.add_argument("--labels", default=None, metavar="FILE",
                   help="corrected labels (radarviz-label-corrections/1 JSON) that replace the source's on the frames they list")
    p.add_argument("--out", required=True, metavar="FILE.json", help="the queue to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing FILE")
    p.add_argument("--frames", type=int, default=None, metavar="N", help="only the first N frames")
    p.add_argument("--backend", default=None, help="torch or openvino (default: the checkpoint's parity choice)")
    p.add_argument("--precision", default=None, help="fp32, bf16 or int8 (default: the checkpoint's one default setting on this machine, as the app runs it)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or lines")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    from core.cluster.work import add_ray_arguments

    add_ray_arguments(p)


def run(args: argparse.Namespace) -> int:
    from core.review import to_document
    from core.review.items import FORMAT_ID as REVIEW_FORMAT
    from core.review.run import review_data

    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    out = Path(args.out)
    check_file_replaceable(out, args.overwrite, lambda p: json_format_of(p) == REVIEW_FORMAT, "review queue")
    if args.frames is not None and args.frames < 1:
        raise DataError(f"--frames must be at least 1, got {args.frames}")
    frames = None if args.frames is None else list(range(args.frames))

    from core.cluster.work import spec_of

    with progress_bar(None, "review", record=lambda i, n: f"progress: {i}/{n}", every=10,
                      mode="off" if args.quiet else None) as bar:
        items, meta = review_data(args.checkpoint, args.data, args.labels, backend=args.backend,
                                  precision=args.precision, frames=frames, progress=bar.tick,
                                  cluster=spec_of(args), chunk=args.ray_chunk)
    atomic_write(out, json.dumps(to_document(items, meta), indent=1, allow_nan=False) + "\n")
    kinds: dict[str, int] = {}
    for it in items:
        kinds[it.kind.value] = kinds.get(it.kind.value, 0) + 1
    print(f"{len(items)} rows, one per object ({', '.join(f'{k} {v}' for k, v in sorted(kinds.items())) or 'none'}) in "
          f"{meta['seconds']:.1f} s with {meta['setting']}; wrote {out}", flush=True)
    return 0
