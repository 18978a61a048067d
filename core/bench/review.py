"""``radarviz bench review``: the planted-error benchmark of the review queue.

A held-out synthetic drive (urban, seed 301: neither the demo's seed 7 nor the bundled model's
training seeds 1-6 or validation seeds 101-102), N label errors of each of four kinds planted on
distinct frames (and at least 4 frames apart on one track) among labels that propagation keeps with
at least 6 radar detections within 50 m:

* deleted: the label is removed (the object has radar support and no label);
* shifted: the box centre moves 2-4 m in a random direction;
* wrong class: the label gets another class;
* split: from its frame on, the track's labels carry a new track id (one object, two tracks).

They are written as a ``radarviz-label-corrections/1`` file and the queue is built from it with the bundled
model (models/demo.pt), exactly as ``radarviz review --labels FILE`` does (:func:`core.review.run`).
Reported: the share of planted errors found in the top 2M rows (M = 4N planted errors, two rows per
error; a row is a group of findings about one object, and it finds an error when any of its findings
does; target >= 90 %), per kind; the share of those rows (and of all rows) that point at no planted
error; the time to build the queue cold (every frame's network stage computed, frames generated on
the way) and from cached stages (thresholds moved, labels re-propagated, no network), for a 200-frame
drive (targets 90 s and 30 s). References timed in the same run: the forward pass of the same
setting on one frame of the drive (median; the cold build is about frames x (forward + reading
and accumulating a frame)) and the matmul GFLOP/s before and after (how busy the machine was). A row finds a planted error when it is on its frame and names the
label's key or lies within 2 m of the true or the planted centre.
``--quick``: a 5 s drive and N = 3 (smoke run).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from core.bench.common import matmul_gflops, print_table, run_standalone, time_fn, write_json
from core.types import CLASS_NAMES

if TYPE_CHECKING:
    from core.config import Config
    from core.review.items import ReviewItem
    from core.types import Boxes, Sequence

SEED = 301
FOUND_M = 2.0
KINDS = ("deleted", "shifted", "wrong_class", "split")


def _candidates(seq: Sequence, cfg: Config) -> tuple[list[tuple[int, int, int]], dict[int, Any]]:
    """((frame, row, track) of every label fit to plant an error on: kept with at least 6 detections
    within 50 m; {frame: Frame} of the labelled frames)."""
    from core.labels import propagate
    from core.preprocess import accumulate

    cands = []
    frames = {}
    for i in range(len(seq)):
        f = seq[i]
        if f.boxes is None or not len(f.boxes):
            continue
        frames[i] = f
        pr = propagate(f.boxes, accumulate(seq, i, cfg.accum), cfg.labels)
        dist = np.hypot(f.boxes.center[:, 0], f.boxes.center[:, 1])
        ok = np.asarray(pr.kept) & (np.asarray(pr.radar_count) >= 6) & (dist <= 50.0) & (np.asarray(pr.reason) == 0)
        cands += [(i, int(j), int(f.boxes.track_id[j])) for j in np.flatnonzero(ok)]
    return cands, frames


def plant(seq: Sequence, cfg: Config, n_per_kind: int, rng: np.random.Generator) -> tuple[dict, list[dict]]:
    """(radarviz-label-corrections/1 document, planted errors) for ``seq`` (labels as the source has them)."""
    cands, frames = _candidates(seq, cfg)
    boxes_of: dict[int, Boxes] = {i: f.boxes for i, f in frames.items()}  # the labels of the frames in ``frames``
    order = rng.permutation(len(cands))
    used_frames: set[int] = set()
    used_tracks: list[tuple[int, int]] = []
    kinds = list(KINDS) * n_per_kind
    planted: list[dict] = []
    new_track = 1 + max((int(b.track_id.max()) for b in boxes_of.values() if len(b)), default=0)
    split_tracks: set[int] = set()
    for k in order:
        if len(planted) == len(kinds):
            break
        i, j, tid = cands[k]
        kind = kinds[len(planted)]
        if i in used_frames or any(t == tid and abs(i - fi) < 4 for t, fi in used_tracks if tid >= 0):
            continue
        b = boxes_of[i]
        if kind == "split" and (tid < 0 or tid in split_tracks or i - 1 not in boxes_of
                                or not np.any(boxes_of[i - 1].track_id == tid)):
            continue  # a split needs the track in the frame before
        used_frames.add(i)
        used_tracks.append((tid, i))
        true_c = b.center[j, :2].astype(float).tolist()
        e = {"kind": kind, "frame": i, "row": j, "track": tid, "true_center": true_c, "class": CLASS_NAMES[int(b.label[j])]}
        if kind == "shifted":
            a, r = rng.uniform(0, 2 * np.pi), rng.uniform(2.0, 4.0)
            e["planted_center"] = [true_c[0] + r * np.cos(a), true_c[1] + r * np.sin(a)]
            e["shift_m"] = float(r)
        elif kind == "wrong_class":
            e["new_class"] = CLASS_NAMES[int(rng.choice([c for c in range(len(CLASS_NAMES)) if c != int(b.label[j])]))]
        elif kind == "split":
            e["new_track"] = new_track
            new_track += 1
            split_tracks.add(tid)
        e["key"] = None if kind == "deleted" else f"f{i}:b{j}"
        planted.append(e)
    return _document(seq, frames, boxes_of, planted), planted


def _document(seq: Sequence, frames: dict[int, Any], boxes_of: dict[int, Boxes], planted: list[dict]) -> dict:
    """The radarviz-label-corrections/1 document of the frames the planted errors change, with them applied."""
    rows_of: dict[int, list[dict]] = {}  # frame -> its label rows as written, for every frame that changes

    def rows(i: int) -> list[dict]:
        if i not in rows_of:
            b = boxes_of[i]
            rows_of[i] = [{"center": b.center[j].astype(float).tolist(), "size": b.size[j].astype(float).tolist(),
                           "yaw": float(b.yaw[j]), "label_id": int(b.label[j]), "track_id": int(b.track_id[j]),
                           "velocity": b.velocity[j].astype(float).tolist(),
                           "num_lidar_pts": int(b.num_lidar_pts[j]), "num_radar_pts": int(b.num_radar_pts[j])}
                          for j in range(len(b))]
        return rows_of[i]

    for e in planted:
        if e["kind"] == "split":  # from its frame on, the track carries a new id
            for i in sorted(boxes_of):
                if i >= e["frame"]:
                    for j in np.flatnonzero(boxes_of[i].track_id == e["track"]):
                        rows(i)[int(j)]["track_id"] = e["new_track"]
    for e in planted:
        r = rows(e["frame"])[e["row"]]
        if e["kind"] == "shifted":
            r["center"][:2] = e["planted_center"]
        elif e["kind"] == "wrong_class":
            r["label_id"] = CLASS_NAMES.index(e["new_class"])
    for e in planted:
        if e["kind"] == "deleted":  # later rows of the frame move up by one (one deletion per frame)
            rows(e["frame"]).pop(e["row"])
    doc_frames = [{"index": i, "t": float(frames[i].t), "world_from_rig": np.asarray(frames[i].world_from_rig).tolist(),
                   "boxes": rows_of[i]} for i in sorted(rows_of)]
    from core.sources.labelfiles import CORRECTIONS_ID

    return {"format": CORRECTIONS_ID, "session": "bench-review", "sequence": seq.name,
            "classes": list(CLASS_NAMES), "frames": doc_frames, "deleted": []}


def matches(row: ReviewItem, e: dict) -> bool:
    """Whether a queue row (a group: any of its findings) points at planted error ``e``: a finding on its
    frame that names the label's key or lies within 2 m of the true or the planted centre."""
    for m in row.members or [row]:
        if m.frame != e["frame"]:
            continue
        if e["key"] is not None and m.key == e["key"]:
            return True
        centers = [e["true_center"]] + ([e["planted_center"]] if "planted_center" in e else [])
        if any(np.hypot(m.center[0] - c[0], m.center[1] - c[1]) <= FOUND_M for c in centers):
            return True
    return False


def score(items: list[ReviewItem], planted: list[dict], top: int) -> dict:
    head = items[:top]
    found = [any(matches(r, e) for r in head) for e in planted]
    stray_top = [not any(matches(r, e) for e in planted) for r in head]
    stray_all = [not any(matches(r, e) for e in planted) for r in items]
    by_kind = {}
    for k in KINDS:
        fk = [f for f, e in zip(found, planted) if e["kind"] == k]
        by_kind[k] = float(np.mean(fk)) if fk else float("nan")
    return {"found_share": float(np.mean(found)) if found else float("nan"), "found_by_kind": by_kind,
            "not_planted_share_top": float(np.mean(stray_top)) if stray_top else float("nan"),
            "not_planted_share_all": float(np.mean(stray_all)) if stray_all else float("nan"),
            "rows": len(items), "top": top}


LONG_M = 8.0  # a vehicle label this long (m) is a long vehicle (bus, truck)


def long_vehicle_pieces(items: list[ReviewItem], labels_of: dict[int, Boxes | None], top: int = 60,
                        margin_m: float = 2.0) -> list[ReviewItem]:
    """The rows among the top ``top`` that are model pieces of a labelled long vehicle: rows without a
    label key whose every finding lies within ``margin_m`` of the footprint of a vehicle label at least
    ``LONG_M`` long in its frame (``labels_of``: frame -> labels, rig frame)."""
    from core.geometry import points_in_boxes

    out = []
    for row in items[:top]:
        members = row.members or [row]
        if any(m.key is not None for m in members):
            continue

        def on_long(m: ReviewItem) -> bool:
            L = labels_of.get(m.frame)
            if L is None or not len(L):
                return False
            long_ = np.flatnonzero((L.label == 0) & (L.size[:, 0] >= LONG_M))
            if not len(long_):
                return False
            pt = np.array([[m.center[0], m.center[1], 0.0]])
            return bool(points_in_boxes(pt, L.center[long_], L.size[long_], L.yaw[long_], use_z=False,
                                        margin=margin_m).any())
        if all(on_long(m) for m in members):
            out.append(row)
    return out


def main(args: argparse.Namespace) -> int:
    from core.review.run import open_review_data
    from core.sources.synthetic import make_sequence

    quick = bool(getattr(args, "quick", False))
    duration = 5.0 if quick else 20.0
    n_per_kind = 3 if quick else 10
    ckpt = getattr(args, "checkpoint", None) or "models/demo.pt"
    spec = f"synthetic:urban:seed={SEED}:duration_s={duration:g}"
    from core.runio import load_model

    _, cfg, _ = load_model(ckpt)
    gflops_before = matmul_gflops(2048)
    with tempfile.TemporaryDirectory(prefix="radarviz-bench-review-") as tmp:
        t0 = time.perf_counter()
        # frames go to disk as a recorded drive would be read; the review reads them back
        seq = make_sequence("urban", seed=SEED, duration_s=duration, cache_dir=Path(tmp) / "world")
        doc, planted = plant(seq, cfg, n_per_kind, np.random.default_rng(SEED))
        t_plant = time.perf_counter() - t0
        labels = Path(tmp) / "planted.json"
        labels.write_text(json.dumps(doc))
        t0 = time.perf_counter()
        prep = open_review_data(ckpt, spec, str(labels), sequence=seq)
        t_open = time.perf_counter() - t0
        t0, c0 = time.perf_counter(), time.process_time()
        items = prep.build()
        t_cold, c_cold = time.perf_counter() - t0, time.process_time() - c0
        th = tuple(cfg.model.score_thresholds)
        t0, c0 = time.perf_counter(), time.process_time()
        moved = prep.build(thresholds=tuple(min(0.95, x + 0.05) for x in th))
        t_cached, c_cached = time.perf_counter() - t0, time.process_time() - c0
        t0 = time.perf_counter()
        again = prep.build()
        t_cached2 = time.perf_counter() - t0
        from core.preprocess import accumulate, rasterize

        x, _ = rasterize(accumulate(prep.seq, len(prep.seq) // 2, cfg.accum), cfg.grid, cfg.norm,
                         doppler=cfg.accum.doppler)
        fwd = time_fn("forward", lambda: prep.forward(x), repeats=5)
    gflops_after = matmul_gflops(2048)
    m = len(planted)
    res = score(items, planted, 2 * m)
    same = [it.to_dict() for it in again] == [it.to_dict() for it in items]
    n = len(prep.seq)
    rows: list[dict[str, Any]] = [{"figure": f"planted errors (M = {len(KINDS)}N)", "value": m},
            {"figure": f"found in top {2 * m} rows (groups)", "value": f"{100 * res['found_share']:.0f} % (target >= 90 %)"}]
    rows += [{"figure": f"  {k}", "value": f"{100 * v:.0f} %"} for k, v in res["found_by_kind"].items()]
    rows += [{"figure": f"rows not planted, top {2 * m}", "value": f"{100 * res['not_planted_share_top']:.0f} %"},
             {"figure": "rows not planted, all", "value": f"{100 * res['not_planted_share_all']:.0f} % of {res['rows']}"},
             {"figure": f"build cold ({n} frames)", "value": f"{t_cold:.1f} s, {c_cold:.1f} s CPU (target 90 s per 200)"},
             {"figure": "build from cached stages, thresholds +0.05", "value": f"{t_cached:.2f} s, {c_cached:.2f} s CPU "
                                                                          "(target 30 s)"},
             {"figure": "build from cached stages, same thresholds", "value": f"{t_cached2:.2f} s (same rows: {same})"},
             {"figure": "reference: forward pass (median of 5)", "value": f"{fwd.median_ms:.0f} ms; cold build = "
                                                                         f"{t_cold / max(n * fwd.median_ms / 1e3, 1e-9):.2f} x frames x forward"},
             {"figure": "reference: matmul GFLOP/s before / after", "value": f"{gflops_before:.0f} / {gflops_after:.0f}"},
             {"figure": "open data + model", "value": f"{t_open:.1f} s"},
             {"figure": "generate drive + plant (not timed above)", "value": f"{t_plant:.1f} s"},
             {"figure": "inference setting", "value": prep.setting}]
    print_table(f"review queue on planted errors: {spec}, {ckpt}", rows, ["figure", "value"])
    write_json(getattr(args, "json", None), {
        "benchmark": "review", "data": spec, "checkpoint": ckpt, "setting": prep.setting, "frames": n,
        "n_per_kind": n_per_kind, "planted": planted, **res, "build_cold_s": t_cold, "build_cold_cpu_s": c_cold,
        "build_cached_s": t_cached, "build_cached_cpu_s": c_cached,
        "build_cached_same_s": t_cached2, "forward_ms": fwd.median_ms, "matmul_gflops": [gflops_before, gflops_after], "cached_same_rows": same, "open_s": t_open, "plant_s": t_plant,
        "rows_after_threshold_move": len(moved), "top_rows": [it.to_dict() for it in items[: 2 * m]]})
    return 0


if __name__ == "__main__":
    run_standalone(main, __doc__)
