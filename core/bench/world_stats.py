"""Radar statistics of synthetic drives: what the world produces, to set beside published figures.

``world_stats(specs)`` generates the drives and returns (and ``format_stats`` prints):

* per category (vehicle, pedestrian, cyclist detections of labelled objects; clutter from
  structures and from the ground / kerbs; ghosts; false alarms): share of all detections, RCS
  mean / standard deviation / percentiles (dBsm), the RCS histogram, the share below -40 dBsm;
* detections per sweep per sensor (mean, 10th / 90th percentile) and ghosts per sweep;
* detections per labelled object against range (0.5 s accumulated, RCS cut at -40 dBsm, counted
  inside the label's footprint as label propagation does; and the object's own detections alone);
* the thresholds: detections inside labels of each class, and detections of no object (clutter,
  ghosts, false alarms) anywhere, at RCS cutoffs -60 / -40 / -10 dBsm, with the shares each move
  removes or adds;
* label clean-up: labels within 70 m dropped for fewer than 4 detections, each given the physical
  reason: occluded (the line of sight from the radar height to the box centre crosses another box
  that transmits at most 30 %), beyond 40 m (range), low RCS (pedestrian, cyclist or a vehicle
  whose mean RCS is below 10 dBsm), else few visible scatterers.

Run through ``radarviz world-stats SPEC ...`` (radarviz/commands/world_stats.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from core.config import AccumConfig, LabelConfig
from core.labels.propagate import count_in_boxes
from core.preprocess.accumulate import accumulate_all
from core.types import CLASS_NAMES, PROVENANCE_NAMES, Boxes, Frame

if TYPE_CHECKING:
    from core.sources.synthetic.sequence import SyntheticSequence
    from core.sources.synthetic.world import World

CATEGORIES = ("vehicle", "pedestrian", "cyclist", "clutter: structure", "clutter: surface", "ghost", "false alarm")
RCS_EDGES = np.array([-90.0, -60.0, -50.0, -40.0, -30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0, 60.0])
RANGE_EDGES = np.array([0.0, 10.0, 25.0, 40.0, 70.0, 100.0])
CUTOFFS = (-60.0, -40.0, -10.0)
OCCLUDED_TRANSMIT = 0.3


def categories(seq: SyntheticSequence) -> np.ndarray:
    """Category index into CATEGORIES for every detection of a synthetic sequence (seq.radar)."""
    from core.sources.synthetic.radar import CLUTTER, FALSE_ALARM, GHOST, OBJECT

    prov = seq.radar.provenance
    oid = seq.radar_oid
    kinds = _kinds(seq.world)
    out = np.full(len(oid), 6, np.int64)
    obj = prov == OBJECT
    out[obj] = kinds[oid[obj]]
    out[(prov == CLUTTER) & (oid >= 0)] = 3
    out[(prov == CLUTTER) & (oid < 0)] = 4
    out[prov == GHOST] = 5
    out[prov == FALSE_ALARM] = 6
    return out


def _kinds(world: World) -> np.ndarray:
    return np.concatenate([world.static.kind, world.actors.kind]).astype(np.int64)


def _detection_stats(seqs: list) -> dict[str, Any]:
    cats, rcs = [], []
    per_sweep: dict[str, list[np.ndarray]] = {}
    ghosts_per_sweep, sweeps = 0, 0
    for seq in seqs:
        c = categories(seq)
        cats.append(c)
        rcs.append(seq.radar.rcs.astype(np.float64))
        key = seq.radar.t * 1000.0 + seq.radar.sensor  # one capture time per sensor sweep
        _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
        sweep_sensor = np.zeros(len(counts), np.int64)
        sweep_sensor[inv] = seq.radar.sensor
        for si in seq.radar_sensors:
            per_sweep.setdefault(seq.sensors[si].name, []).append(counts[sweep_sensor == si])
        ghosts_per_sweep += int(np.sum(c == 5))
        sweeps += len(counts)
    c, r = np.concatenate(cats), np.concatenate(rcs)
    rows = []
    for k, name in enumerate(CATEGORIES):
        x = r[c == k]
        hist = np.histogram(x, RCS_EDGES)[0]
        rows.append({"category": name, "detections": int(len(x)), "share": float(len(x) / max(len(r), 1)),
                     "rcs_mean": float(x.mean()) if len(x) else float("nan"),
                     "rcs_std": float(x.std()) if len(x) else float("nan"),
                     "rcs_p10": float(np.percentile(x, 10)) if len(x) else float("nan"),
                     "rcs_p50": float(np.percentile(x, 50)) if len(x) else float("nan"),
                     "rcs_p90": float(np.percentile(x, 90)) if len(x) else float("nan"),
                     "below_-40": float(np.mean(x < -40.0)) if len(x) else float("nan"),
                     "hist": (hist / max(len(x), 1)).tolist()})
    sweeps_rows = [{"sensor": name, "sweeps": int(sum(len(a) for a in v)),
                    "mean": float(np.concatenate(v).mean()), "p10": float(np.percentile(np.concatenate(v), 10)),
                    "p90": float(np.percentile(np.concatenate(v), 90))} for name, v in per_sweep.items()]
    return {"categories": rows, "below_-40_all": float(np.mean(r < -40.0)), "detections": int(len(r)),
            "ghosts_per_sweep": ghosts_per_sweep / max(sweeps, 1), "per_sweep": sweeps_rows,
            "false_alarms_per_sweep": float(np.sum(c == 6) / max(sweeps, 1))}


def _occlusion(seq: SyntheticSequence, frame: Frame, boxes: Boxes) -> np.ndarray:
    """Transmission (M,) of the line of sight from the rig origin at radar height to each label's
    centre (world boxes at the frame time, the label's own box excluded)."""
    from core.sources.synthetic.radar import _occluded

    pose = frame.world_from_rig
    wb = seq.world.boxes_at(frame.t, near_xy=pose[:3, 3], radius=110.0)
    o = (pose @ np.array([0.0, 0.0, 0.5, 1.0]))[:3][None]
    c_w = boxes.center.astype(np.float64) @ pose[:3, :3].T + pose[:3, 3]
    return _occluded(wb, np.zeros(len(wb), np.int64), o, c_w, np.zeros(len(c_w), np.int64),
                     boxes.track_id.astype(np.int64), 0.5)


def _label_stats(seqs: list, stride: int, accum: AccumConfig,
                 labels: LabelConfig) -> dict[str, Any]:  # long: one pass gathers every statistic
    from core.sources.synthetic.radar import OBJECT

    nb = len(RANGE_EDGES) - 1
    per_obj: dict[int, list[list[float]]] = {c: [[] for _ in range(nb)] for c in range(len(CLASS_NAMES))}
    own_obj: dict[int, list[list[float]]] = {c: [[] for _ in range(nb)] for c in range(len(CLASS_NAMES))}
    inside = {c: np.zeros(len(CUTOFFS)) for c in range(len(CLASS_NAMES))}
    inside_nonobj = {c: np.zeros(len(CUTOFFS)) for c in range(len(CLASS_NAMES))}
    nonobj_total = np.zeros(len(CUTOFFS))
    total = np.zeros(len(CUTOFFS))
    reasons = {c: {"labels_within_70m": 0, "dropped": 0, "occluded": 0, "range": 0, "low_rcs": 0, "few_scatterers": 0}
               for c in range(len(CLASS_NAMES))}
    for seq in seqs:
        kinds_rcs = np.concatenate([seq.world.static.rcs, seq.world.actors.rcs])
        for i in range(0, len(seq), stride):
            frame = seq[i]
            b = frame.boxes
            if b is None or len(b) == 0:
                continue
            pts, _ = accumulate_all(seq, i, accum)
            xy = pts.xyz[:, :2].astype(np.float64)
            rng_m = np.hypot(b.center[:, 0], b.center[:, 1]).astype(np.float64)
            rbin = np.clip(np.searchsorted(RANGE_EDGES, rng_m, side="right") - 1, 0, nb - 1)
            in_range = rng_m < RANGE_EDGES[-1]
            # the detections' object ids, aligned with pts (accumulate keeps radar_between's order)
            lo, hi = np.searchsorted(seq.radar.t, [frame.t - accum.window_s, frame.t], side="right")
            src = seq.radar_oid[lo:hi]
            prov = pts.provenance
            nonobj = prov != OBJECT
            for k, cut in enumerate(CUTOFFS):
                keep = pts.rcs >= cut
                cnt = count_in_boxes(xy[keep], b.center, b.size, b.yaw, margin=labels.box_margin_m)
                cnt_n = count_in_boxes(xy[keep & nonobj], b.center, b.size, b.yaw, margin=labels.box_margin_m)
                for c in range(len(CLASS_NAMES)):
                    inside[c][k] += cnt[b.label == c].sum()
                    inside_nonobj[c][k] += cnt_n[b.label == c].sum()
                nonobj_total[k] += np.sum(keep & nonobj)
                total[k] += np.sum(keep)
                if cut == accum.rcs_min_dbsm:
                    cnt40 = cnt
            keep40 = pts.rcs >= accum.rcs_min_dbsm
            own = np.array([np.sum(keep40 & (src == tid) & (prov == OBJECT)) for tid in b.track_id])
            for c in range(len(CLASS_NAMES)):
                for j in np.nonzero((b.label == c) & in_range)[0]:
                    per_obj[c][rbin[j]].append(cnt40[j])
                    own_obj[c][rbin[j]].append(own[j])
            near = rng_m <= labels.filter_range_m
            dropped = near & (cnt40 < labels.min_radar_points)
            if dropped.any():
                trans = _occlusion(seq, frame, b.select(dropped))
            for c in range(len(CLASS_NAMES)):
                reasons[c]["labels_within_70m"] += int(np.sum(near & (b.label == c)))
            for n_, j in enumerate(np.nonzero(dropped)[0]):
                c = int(b.label[j])
                reasons[c]["dropped"] += 1
                if trans[n_] <= OCCLUDED_TRANSMIT:
                    reasons[c]["occluded"] += 1
                elif rng_m[j] > 40.0:
                    reasons[c]["range"] += 1
                elif c != 0 or kinds_rcs[int(b.track_id[j])] < 10.0:
                    reasons[c]["low_rcs"] += 1
                else:
                    reasons[c]["few_scatterers"] += 1
    range_rows = []
    for c, name in enumerate(CLASS_NAMES):
        row: dict[str, Any] = {"class": name}
        for k in range(nb):
            a, o_ = np.asarray(per_obj[c][k]), np.asarray(own_obj[c][k])
            lab = f"{RANGE_EDGES[k]:g}-{RANGE_EDGES[k + 1]:g} m"
            row[lab] = (float(a.mean()) if len(a) else float("nan"), float(o_.mean()) if len(o_) else float("nan"),
                        float(np.mean(a >= labels.min_radar_points)) if len(a) else float("nan"), int(len(a)))
        range_rows.append(row)
    i40 = CUTOFFS.index(-40.0)
    cut_rows = []
    for c, name in enumerate(CLASS_NAMES):
        v = inside[c]
        cut_rows.append({"class": name, "at_-60": int(v[0]), "at_-40": int(v[1]), "at_-10": int(v[2]),
                         "removed_-40_to_-10": float(1 - v[2] / max(v[i40], 1)),
                         "added_-40_to_-60": float(v[0] / max(v[i40], 1) - 1),
                         "not_object_share_at_-40": float(inside_nonobj[c][i40] / max(v[i40], 1))})
    cut_rows.append({"class": "no object (clutter, ghost, false alarm)", "at_-60": int(nonobj_total[0]),
                     "at_-40": int(nonobj_total[1]), "at_-10": int(nonobj_total[2]),
                     "removed_-40_to_-10": float(1 - nonobj_total[2] / max(nonobj_total[i40], 1)),
                     "added_-40_to_-60": float(nonobj_total[0] / max(nonobj_total[i40], 1) - 1),
                     "not_object_share_at_-40": 1.0})
    cut_rows.append({"class": "all detections", "at_-60": int(total[0]), "at_-40": int(total[1]), "at_-10": int(total[2]),
                     "removed_-40_to_-10": float(1 - total[2] / max(total[i40], 1)),
                     "added_-40_to_-60": float(total[0] / max(total[i40], 1) - 1),
                     "not_object_share_at_-40": float(nonobj_total[i40] / max(total[i40], 1))})
    reason_rows = [{"class": CLASS_NAMES[c], **reasons[c]} for c in range(len(CLASS_NAMES))]
    return {"per_object_by_range": range_rows, "cutoffs": cut_rows, "cleanup": reason_rows}


def world_stats(specs: list[dict], stride: int = 5, accum: AccumConfig = AccumConfig(),
                labels: LabelConfig = LabelConfig()) -> dict[str, Any]:
    """Statistics of the synthetic drives ``specs`` (dicts of make_sequence's arguments); label
    statistics on every ``stride``-th frame. See the module docstring."""
    from core.sources.synthetic import make_sequence
    from core.sources.synthetic.sequence import world_fingerprint

    seqs = [make_sequence(**s) for s in specs]
    out = {"specs": specs, "fingerprint": world_fingerprint(), "provenance_names": list(PROVENANCE_NAMES),
           "rcs_edges": RCS_EDGES.tolist()}
    out.update(_detection_stats(seqs))
    out.update(_label_stats(seqs, stride, accum, labels))
    return out


def _f(v: float, nd: int = 1) -> str:
    return "-" if v != v else f"{v:.{nd}f}"


def format_stats(st: dict[str, Any]) -> str:
    """The statistics as plain-text tables."""
    lines = [f"world fingerprint {st['fingerprint']}; drives: " + ", ".join(
        f"{s.get('scenario')}/seed {s.get('seed')}/{s.get('rig', 'paper8')}/{s.get('duration_s', 20.0):g} s" for s in st["specs"]),
        f"{st['detections']} detections; below -40 dBsm: {100 * st['below_-40_all']:.1f} %; "
        f"ghosts per sweep {st['ghosts_per_sweep']:.2f}; false alarms per sweep {st['false_alarms_per_sweep']:.2f}", "",
        "RCS by category (dBsm)",
        f"{'category':<20} {'dets':>8} {'share':>6} {'mean':>6} {'std':>5} {'p10':>6} {'p50':>6} {'p90':>6} {'<-40':>6}"]
    for r in st["categories"]:
        lines.append(f"{r['category']:<20} {r['detections']:>8} {100 * r['share']:>5.1f}% {_f(r['rcs_mean']):>6} "
                     f"{_f(r['rcs_std']):>5} {_f(r['rcs_p10']):>6} {_f(r['rcs_p50']):>6} {_f(r['rcs_p90']):>6} "
                     f"{_f(100 * r['below_-40']):>5}%")
    edges = st["rcs_edges"]
    lines += ["", "RCS histogram, share of the category's detections per bin (%)",
              f"{'category':<20} " + " ".join(f"{f'{edges[k]:g}..{edges[k + 1]:g}':>8}" for k in range(len(edges) - 1))]
    for r in st["categories"]:
        lines.append(f"{r['category']:<20} " + " ".join(f"{100 * h:>8.1f}" for h in r["hist"]))
    lines += ["", "detections per sweep per sensor", f"{'sensor':<20} {'sweeps':>7} {'mean':>6} {'p10':>5} {'p90':>5}"]
    for r in st["per_sweep"]:
        lines.append(f"{r['sensor']:<20} {r['sweeps']:>7} {r['mean']:>6.1f} {r['p10']:>5.0f} {r['p90']:>5.0f}")
    rng_keys = [k for k in st["per_object_by_range"][0] if k != "class"]
    lines += ["", "detections per labelled object (0.5 s accumulated, RCS >= -40 dBsm): inside the footprint / the "
              "object's own / share with >= 4 / labels",
              f"{'class':<11} " + " ".join(f"{k:>24}" for k in rng_keys)]
    for r in st["per_object_by_range"]:
        lines.append(f"{r['class']:<11} " + " ".join(
            f"{_f(r[k][0]):>6} {_f(r[k][1]):>5} {_f(100 * r[k][2], 0):>4}% {r[k][3]:>6}" for k in rng_keys))
    lines += ["", "RCS cutoff: detections inside labels of each class (and of no object anywhere)",
              f"{'':<40} {'-60 dBsm':>9} {'-40 dBsm':>9} {'-10 dBsm':>9} {'removed -40->-10':>17} {'added -40->-60':>15} "
              f"{'not own obj. @-40':>18}"]
    for r in st["cutoffs"]:
        lines.append(f"{r['class']:<40} {r['at_-60']:>9} {r['at_-40']:>9} {r['at_-10']:>9} "
                     f"{100 * r['removed_-40_to_-10']:>16.1f}% {100 * r['added_-40_to_-60']:>14.1f}% "
                     f"{100 * r['not_object_share_at_-40']:>17.1f}%")
    lines += ["", "label clean-up (fewer than 4 detections within 70 m): dropped labels by physical reason",
              f"{'class':<11} {'within 70 m':>11} {'dropped':>8} {'occluded':>9} {'range>40m':>10} {'low RCS':>8} {'few scat.':>9}"]
    for r in st["cleanup"]:
        lines.append(f"{r['class']:<11} {r['labels_within_70m']:>11} {r['dropped']:>8} {r['occluded']:>9} {r['range']:>10} "
                     f"{r['low_rcs']:>8} {r['few_scatterers']:>9}")
    return "\n".join(lines)


__all__ = ["world_stats", "format_stats", "categories", "CATEGORIES", "CUTOFFS"]
