"""Validation numbers of a checkpoint on held-out synthetic drives (the ones in docs/model.md).

    .venv/bin/python models/validate_demo.py --checkpoint models/demo.pt --cache runs/demo_cache \
        --frame-stride 4 --json models/demo_validation.json

Frames: the config's scenarios x ``train.val_seeds`` (never trained on), every ``--frame-stride``-th
frame, prepared exactly as for training (core.data.FrameDataset, shared cache). Labels that label
propagation drops are evaluated as ignored. Detection metrics: core.metrics.detection.evaluate
(AP over every prediction above ``--min-score``; F-score / precision / recall at the checkpoint's
``model.score_thresholds``); free space: core.metrics.freespace.evaluate on p_occ = softmax(occ)[:, 1].
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from core.data import FrameDataset, _boxes_from, synthetic_specs  # noqa: E402
from core.metrics import detection, freespace  # noqa: E402
from core.model import decode, load_checkpoint  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=str(ROOT / "models" / "demo.pt"))
    p.add_argument("--cache", default=None)
    p.add_argument("--frame-stride", type=int, default=4)
    p.add_argument("--seeds", type=int, nargs="*", default=None, help="override train.val_seeds")
    p.add_argument("--min-score", type=float, default=0.05)
    p.add_argument("--prepare-workers", type=int, default=2)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)

    model, cfg = load_checkpoint(args.checkpoint)
    model = model.to(memory_format=torch.channels_last)
    seeds = args.seeds if args.seeds is not None else cfg.train.val_seeds
    specs = synthetic_specs(cfg.train.scenarios, seeds, cfg.train.duration_s, cfg.train.rig)
    ds = FrameDataset(specs, cfg, cache_dir=args.cache, frame_stride=args.frame_stride)
    t0 = time.perf_counter()
    ds.prepare_all(progress=True, workers=args.prepare_workers)
    t_prep = time.perf_counter() - t0

    preds, gts, maps, states = [], [], [], []
    t0 = time.perf_counter()
    for i in range(len(ds)):
        d = ds.raw(i)
        x = torch.from_numpy(d["features"].astype(np.float32))[None].contiguous(memory_format=torch.channels_last)
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            out = model(x)
        preds.append(decode(out, cfg.grid, [args.min_score] * cfg.model.num_classes)[0])
        g = _boxes_from(d)
        valid = np.isfinite(g.size).all(1) & (g.size[:, :2] > 0).all(1)
        g.ignore = g.ignore | ~d["kept"]
        gts.append(g.select(valid))
        maps.append(torch.softmax(out["occ"].float(), 1)[0, 1].numpy())
        states.append(d["occ"])
    t_net = time.perf_counter() - t0

    det = detection.evaluate(preds, gts, cfg.eval, score_thresholds=cfg.model.score_thresholds)
    fs = freespace.evaluate(maps, states, cfg.eval, grid=cfg.grid.scaled(2))
    sweep = {}
    for th in (0.3, 0.4, 0.5, 0.6, 0.7):
        r = detection.evaluate(preds, gts, cfg.eval, score_thresholds=(th,) * cfg.model.num_classes)
        sweep[th] = {c: r["fscore"][c] for c in r["fscore"]}

    def f(v):
        return "  nan" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:5.3f}"

    print(f"\n{args.checkpoint}: {len(ds)} held-out frames (scenarios {list(cfg.train.scenarios)}, seeds {list(seeds)}, "
          f"every {args.frame_stride}th frame); thresholds {cfg.model.score_thresholds}")
    bins = list(next(iter(det["fscore"].values())).keys())
    print(f"{'class':<11} {'AP':>6} {'labels':>7}  F-score " + " ".join(f"{b:>7}" for b in bins))
    for c in det["ap"]:
        print(f"{c:<11} {f(det['ap'][c]):>6} {det['n_labels'][c]:>7}          "
              + " ".join(f"{f(det['fscore'][c][b]):>7}" for b in bins))
    print("F-score of vehicles by score threshold: "
          + "; ".join(f"{th}: 0-10 {f(v['vehicle']['0-10'])}, 10-25 {f(v['vehicle']['10-25'])}" for th, v in sweep.items()))
    print(f"free space: accuracy {f(fs['accuracy'])} IoU {f(fs['iou'])} RDM MAE {fs['rdm_mae']:.2f} m "
          f"RDM IoU {f(fs['rdm_iou'])} OccNet mIoU {f(fs['occnet']['miou'])}")
    print(f"(prepare {t_prep:.0f} s, network + decode {1e3 * t_net / max(1, len(ds)):.0f} ms/frame)")
    if args.json:
        keep = {k: det[k] for k in ("ap", "ap_by_threshold", "fscore", "precision", "recall", "n_labels", "map")}
        Path(args.json).write_text(json.dumps({"checkpoint": str(args.checkpoint), "frames": len(ds),
                                               "seeds": list(seeds), "frame_stride": args.frame_stride,
                                               "score_thresholds": list(cfg.model.score_thresholds),
                                               "detection": keep, "fscore_by_threshold": sweep,
                                               "freespace": fs}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
