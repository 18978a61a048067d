"""The review queue's kinds, ranking, merging and grouping on hand-made frames (rig = world frame)."""

from __future__ import annotations

import numpy as np
import pytest

from core.labels.propagate import Reason
from core.review import FrameEvidence, Kind, ReviewConfig, build_queue, to_document
from core.types import Boxes

TH = (0.5, 0.5, 0.5)
VEH = (4.5, 1.9, 1.6)


def boxes(rows, score=None, track=None) -> Boxes:
    """rows: (x, y, class) or (x, y, class, (l, w, h))."""
    if not rows:
        return Boxes.empty()
    c = np.array([[r[0], r[1], 0.8] for r in rows], float)
    s = np.array([r[3] if len(r) > 3 else VEH for r in rows], float)
    return Boxes(center=c, size=s, yaw=np.zeros(len(rows)), label=np.array([r[2] for r in rows]),
                 score=None if score is None else np.asarray(score, float),
                 track_id=None if track is None else np.asarray(track))


def findings(items):
    """Every finding of the queue's groups (a group lists its findings in ``members``)."""
    return [m for it in items for m in it.members]


def points_at(*xys, n=10) -> np.ndarray:
    rng = np.random.default_rng(0)
    return np.concatenate([np.asarray(xy, float) + rng.uniform(-0.5, 0.5, (n, 2)) for xy in xys]).astype(np.float32)


def frame(i, labels, reason, count, preds, radar=None, t=None, pose=None) -> FrameEvidence:
    pose = np.eye(4) if pose is None else pose
    return FrameEvidence(index=i, t=0.1 * i if t is None else t, world_from_rig=pose, labels=labels,
                         keys=[f"f{i}:b{j}" for j in range(len(labels))], reason=np.asarray(reason, np.uint8),
                         radar_count=np.asarray(count), candidates=preds,
                         radar_xy=np.zeros((0, 2), np.float32) if radar is None else radar)


def test_matched_pair_gives_no_row_and_unlabelled_prediction_does():
    lab = boxes([(10, 0, 0)])
    pred = boxes([(10.3, 0, 0), (20, 5, 0)], score=[0.9, 0.8])
    ev = frame(0, lab, [Reason.KEPT], [12], pred, radar=points_at((20, 5)))
    items = build_queue([ev], TH)
    assert [it.kind for it in items] == [Kind.UNLABELLED_PREDICTION]
    it = items[0]
    assert it.key is None and it.center == pytest.approx((20, 5)) and it.radar_count == 10
    assert it.score == pytest.approx(0.8 * (0.4 + 0.6 * 10 / 14))
    assert it.box is not None and it.box[1] == pytest.approx(VEH)


def test_threshold_decides_what_is_confident():
    ev = frame(0, boxes([]), [], [], boxes([(20, 5, 0)], score=[0.6]), radar=points_at((20, 5)))
    assert len(build_queue([ev], (0.5, 0.5, 0.5))) == 1
    assert build_queue([ev], (0.7, 0.5, 0.5)) == []


def test_class_disagreement_uses_the_label_class_score_there():
    lab = boxes([(10, 0, 1, (0.8, 0.8, 1.8))])
    pred = boxes([(10.2, 0, 0), (10.2, 0, 1)], score=[0.9, 0.1])
    [it] = build_queue([frame(0, lab, [Reason.KEPT], [15], pred)], TH)
    assert it.kind == Kind.CLASS_DISAGREEMENT and it.key == "f0:b0" and it.cls == "pedestrian"
    assert it.score == pytest.approx(0.9 * (1 - 0.1))


def test_kept_missed_ranked_by_radar_support():
    lab = boxes([(10, 0, 0), (-20, 3, 0)])
    items = build_queue([frame(0, lab, [Reason.KEPT, Reason.KEPT], [5, 40], boxes([]))], TH)
    assert [it.kind for it in items] == [Kind.KEPT_MISSED] * 2
    assert [it.key for it in items] == ["f0:b1", "f0:b0"] and [it.rank for it in items] == [1, 2]
    assert items[0].score == pytest.approx(40 / 50)


def test_dropped_label_detected_nearby_and_prediction_joins_it():
    lab = boxes([(10, 0, 0)])
    pred = boxes([(13, 0, 0)], score=[0.95])
    [it] = build_queue([frame(0, lab, [Reason.TOO_FEW], [1], pred, radar=points_at((13, 0)))], TH)
    assert it.kind == Kind.DROPPED_DETECTED and it.key == "f0:b0"
    assert Kind.UNLABELLED_PREDICTION in it.also  # the prediction 3 m away is where the label should be
    assert it.score == pytest.approx(0.95) and it.box is not None  # one prediction, counted once


def test_an_ignored_label_hides_a_prediction_but_is_not_reviewed():
    lab = boxes([(10, 0, 0)])
    assert build_queue([frame(0, lab, [Reason.IGNORED], [0], boxes([(10, 0, 0)], score=[0.9]))], TH) == []


def test_implausible_size():
    lab = boxes([(5, 0, 1, (4.5, 1.9, 1.6))])  # a pedestrian the size of a car
    pred = boxes([(5, 0, 1)], score=[0.9])
    [it] = build_queue([frame(0, lab, [Reason.KEPT], [9], pred)], TH)
    assert it.kind == Kind.IMPLAUSIBLE_SIZE and it.score == pytest.approx(1.0) and "length 4.50" in it.reason


def track_frames(xs, classes=None, present=None, reasons=None, counts=None):
    """One track (id 7) moving along x, a vehicle the model sees at every label."""
    out = []
    for i, x in enumerate(xs):
        c = 0 if classes is None else classes[i]
        if present is not None and not present[i]:
            out.append(frame(i, boxes([]), [], [], boxes([(x, 0, 0)], score=[0.9]), radar=points_at((x, 0))))
            continue
        lab = boxes([(x, 0, c)], track=[7])
        pred = boxes([(x, 0, 0)], score=[0.9])  # the model sees a vehicle
        r = [Reason.KEPT if reasons is None else reasons[i]]
        out.append(frame(i, lab, r, [20 if counts is None else counts[i]], pred, radar=points_at((x, 0))))
    return out


def test_a_jump_on_a_smooth_track_is_implausible_speed():
    xs = [10.0, 11.0, 15.0, 13.0, 14.0]  # frame 2 is 3 m off the line from 11 to 13
    items = build_queue(track_frames(xs), TH)
    top = items[0]
    assert top.kind == Kind.IMPLAUSIBLE_SPEED and top.frame == 2 and top.key == "f2:b0" and top.track == 7
    assert "jumps 3.0 m" in top.reason


def test_track_gap_points_where_the_label_should_be():
    xs = [10.0, 11.0, 12.0, 13.0]
    items = build_queue(track_frames(xs, present=[True, True, False, True]), TH)
    top = items[0]
    assert top.kind == Kind.TRACK_GAP and top.frame == 2 and top.key is None and top.track == 7
    assert top.center == pytest.approx((12.0, 0.0))
    assert Kind.UNLABELLED_PREDICTION in top.also  # the model sees it there too


def test_track_gap_in_a_moving_rig_frame():
    """The gap's centre is in the rig frame of its frame, the track followed in the world."""
    poses = []
    for i in range(3):
        T = np.eye(4)
        T[0, 3] = 2.0 * i  # the ego drives 2 m per frame; the object stands still in the world at x = 30
        poses.append(T)
    evs = []
    for i in range(3):
        lab = boxes([(30 - 2.0 * i, 0, 0)], track=[7]) if i != 1 else boxes([])
        evs.append(frame(i, lab, [Reason.KEPT] if i != 1 else [], [20] if i != 1 else [], boxes([]),
                         radar=points_at((30 - 2.0 * i, 0)), pose=poses[i]))
    gap = [it for it in findings(build_queue(evs, TH)) if it.kind == Kind.TRACK_GAP]
    assert len(gap) == 1 and gap[0].center == pytest.approx((28.0, 0.0), abs=1e-6)


def test_class_change_along_the_track():
    items = build_queue(track_frames([10, 11, 12, 13], classes=[0, 0, 2, 0]), TH)
    row = next(it for it in items if it.frame == 2)
    kinds = {row.kind, *row.also}
    assert Kind.TRACK_CLASS in kinds and Kind.IMPLAUSIBLE_SIZE in kinds and Kind.CLASS_DISAGREEMENT in kinds
    assert row.rank == 1


def test_track_flip():
    evs = track_frames([10, 11, 12, 13], reasons=[Reason.KEPT, Reason.KEPT, Reason.TOO_FEW, Reason.KEPT],
                       counts=[20, 20, 2, 20])
    for ev in evs:  # no predictions: the flip alone
        ev.candidates = Boxes.empty()
    flips = [it for it in findings(build_queue(evs, TH)) if Kind.TRACK_FLIP in (it.kind, *it.also)]
    assert [it.frame for it in flips] == [2]


def test_repeated_model_disagreement_is_one_row():
    evs = [frame(i, boxes([(10, 0, 1, (0.8, 0.8, 1.8))], track=[3]), [Reason.KEPT], [15],
                 boxes([(10, 0, 0)], score=[0.9 + 0.01 * i])) for i in range(5)]
    items = build_queue(evs, TH)
    assert len(items) == 1 and items[0].frames == (0, 1, 2, 3, 4) and items[0].frame == 4  # the worst frame
    assert [m.frame for m in items[0].members] == [0, 1, 2, 3, 4] and "frames 0-3" in items[0].reason


def test_merged_score_is_noisy_or():
    cfg = ReviewConfig()
    lab = boxes([(10, 0, 1, (4.5, 1.9, 1.6))])
    pred = boxes([(10, 0, 0)], score=[0.8])
    [it] = build_queue([frame(0, lab, [Reason.KEPT], [15], pred)], TH, cfg)
    assert it.score == pytest.approx(1 - (1 - 0.8) * (1 - 1.0))


def test_document_format():
    ev = frame(3, boxes([(10, 0, 0)]), [Reason.KEPT], [30], boxes([]))
    doc = to_document(build_queue([ev], TH))
    assert doc["format"] == "radarviz-review/2"
    row = doc["items"][0]
    for k in ("rank", "kind", "frame", "key", "center", "class", "score", "radar_count", "distance_m", "reason",
              "frames", "members"):
        assert k in row
    assert row["key"] == "f3:b0" and row["center"] == [10.0, 0.0] and row["distance_m"] == 10.0
    assert row["frames"] == [3] and row["members"][0]["kind"] == "kept_missed"


def test_documents_of_both_versions_read_back():
    from core.errors import DataError
    from core.review import read_document

    evs = [frame(i, boxes([(10, 0, 1, (0.8, 0.8, 1.8))], track=[3]), [Reason.KEPT], [15],
                 boxes([(10, 0, 0)], score=[0.9])) for i in range(3)]
    items = build_queue(evs, TH)
    [back] = read_document(to_document(items))
    assert back.frames == (0, 1, 2) and [m.frame for m in back.members] == [0, 1, 2] and back.kind == items[0].kind
    v1 = {"format": "radarviz-review/1", "items": [{"rank": 1, "kind": "kept_missed", "frame": 5, "key": "f5:b0",
                                                    "center": [1, 2], "class": "vehicle", "score": 0.5,
                                                    "radar_count": 3, "distance_m": 2.2, "reason": "r",
                                                    "track": None, "also": [], "frames": [5, 8]}]}
    [old] = read_document(v1)
    assert old.frames == (5, 8) and old.members == [old] and old.center == (1.0, 2.0)
    with pytest.raises(DataError, match="q.json.*not a review queue"):
        read_document({"format": "radarviz-review/9", "items": []}, path="q.json")
    with pytest.raises(DataError, match="bad review row 0"):
        read_document({"format": "radarviz-review/2", "items": [{"kind": "nonsense"}]})


BUS = (12.0, 2.6, 3.2)


def test_pieces_of_a_long_vehicle_are_the_vehicle():
    """A 12 m bus the model sees as car-sized pieces 4.5 m from its centre: matched by footprint, no row."""
    lab = boxes([(20, 0, 0, BUS)])
    pred = boxes([(15.5, 0.2, 0), (24.5, -0.2, 0)], score=[0.9, 0.8])
    ev = frame(0, lab, [Reason.KEPT], [30], pred, radar=points_at((15.5, 0), (24.5, 0)))
    assert build_queue([ev], TH) == []
    turned = Boxes(center=lab.center, size=lab.size, yaw=np.array([np.pi / 2]), label=lab.label)  # across
    items = build_queue([frame(0, turned, [Reason.KEPT], [30], pred, radar=points_at((15.5, 0), (24.5, 0)))], TH)
    # the pieces lie outside a bus standing across: not its pieces
    assert sorted(it.kind.value for it in items) == ["kept_missed", "unlabelled_prediction", "unlabelled_prediction"]


def test_unlabelled_predictions_group_by_object_in_the_world_frame():
    """One unlabelled parked car seen from a rig driving 1.5 m per frame: one group over 6 frames;
    a second car 10 m away its own group."""
    evs = []
    for i in range(6):
        T = np.eye(4)
        T[0, 3] = 1.5 * i  # the car stands at world x = 30 (and 30, 10); rig x = 30 - 1.5 i
        x = 30 - 1.5 * i
        evs.append(frame(i, boxes([]), [], [], boxes([(x, 0, 0), (x, 10, 0)], score=[0.9, 0.6]),
                         radar=points_at((x, 0), (x, 10)), pose=T))
    items = build_queue(evs, TH)
    assert len(items) == 2 and all(it.kind == Kind.UNLABELLED_PREDICTION for it in items)
    assert items[0].frames == tuple(range(6)) and items[1].frames == tuple(range(6))
    assert {round(it.center[1]) for it in items} == {0, 10}


def test_a_track_split_in_two_is_found():
    """Track 7 until frame 2, then the same car as track 8: a track_split row on track 8's first label."""
    evs = []
    for i in range(5):
        x = 10.0 + i
        lab = boxes([(x, 0, 0)], track=[7 if i <= 2 else 8])
        evs.append(frame(i, lab, [Reason.KEPT], [20], boxes([(x, 0, 0)], score=[0.9]), radar=points_at((x, 0))))
    items = build_queue(evs, TH)
    split = [m for m in findings(items) if m.kind == Kind.TRACK_SPLIT]
    assert len(split) == 1 and split[0].frame == 3 and split[0].key == "f3:b0" and split[0].track == 8
    assert "track 7" in split[0].reason and items[0].kind == Kind.TRACK_SPLIT
    far = [frame(i, boxes([(10.0 + i + (5 if i > 2 else 0), 0, 0)], track=[7 if i <= 2 else 8]), [Reason.KEPT],
                 [20], boxes([]), radar=points_at((10.0 + i, 0))) for i in range(5)]
    assert not [m for m in findings(build_queue(far, TH)) if m.kind == Kind.TRACK_SPLIT]  # 5 m off: another car


def test_accept_all_above_a_score_skips_labelled_and_duplicate_predictions():
    from core.review.accept import unlabelled_predictions

    labels = boxes([(10, 0, 0)])
    cands = boxes([(10.2, 0, 0), (20, 0, 0), (20.5, 0, 0), (30, 0, 1), (40, 0, 0)], score=[0.9, 0.8, 0.7, 0.6, 0.3])
    got = unlabelled_predictions(5, cands, labels, 0.5)
    assert [(a.frame, a.center[0], a.label) for a in got] == [(5, 20.0, 0), (5, 30.0, 1)]
    assert [a.center[0] for a in unlabelled_predictions(5, cands, labels, (0.5, 0.65, 0.5))] == [20.0]
    bus = boxes([(20, 0, 0, BUS)])  # a piece 4.5 m from a labelled bus's centre is the bus: not added
    assert [a.center[0] for a in unlabelled_predictions(5, boxes([(24.5, 0, 0), (40, 0, 0)], score=[0.9, 0.8]),
                                                        bus, 0.5)] == [40.0]


def test_follow_a_prediction_along_its_track():
    from core.review.accept import Accepted, follow_prediction

    def stage(i):  # an object moving +1 m per frame; from frame 3 on it is labelled
        if i > 5:
            return None
        c = boxes([(10 + i, 0, 0), (10 + i, 8, 1)], score=[0.9, 0.9])
        lab = boxes([(10 + i, 0, 0)]) if i >= 3 else boxes([])
        return c, lab, np.eye(4)

    start = Accepted(0, (10.0, 0.0, 0.8), VEH, 0.0, 0, 0.9)
    got = follow_prediction(start, 5, stage, TH)
    assert [a.frame for a in got] == [0, 1, 2] and [a.center[0] for a in got] == [10.0, 11.0, 12.0]
    assert [a.frame for a in follow_prediction(Accepted(2, (12.0, 0.0, 0.8), VEH, 0.0, 0, 0.9), 0, stage, TH)] \
        == [2, 1, 0]


def test_a_prediction_counts_once_in_a_merged_row():
    """A kept label with its prediction 3 m away: one row; the prediction is its evidence, not twice."""
    lab = boxes([(10, 0, 0)])
    pred = boxes([(13, 0, 0)], score=[0.9])
    [it] = build_queue([frame(0, lab, [Reason.KEPT], [20], pred, radar=points_at((13, 0)))], TH)
    assert it.kind == Kind.KEPT_MISSED and Kind.UNLABELLED_PREDICTION in it.also
    assert it.score == pytest.approx(0.5 * 0.9)
