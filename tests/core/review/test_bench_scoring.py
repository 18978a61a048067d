"""How the planted-error benchmark decides that a row found a planted error."""

from __future__ import annotations

import pytest

from core.bench.review import matches, score
from core.review import Kind, ReviewItem


def row(frame, key, xy, rank=1):
    return ReviewItem(kind=Kind.KEPT_MISSED, frame=frame, key=key, center=xy, cls="vehicle", score=0.5,
                      radar_count=3, reason="", rank=rank)


PLANTED = [{"kind": "deleted", "frame": 4, "key": None, "true_center": [10.0, 0.0]},
           {"kind": "shifted", "frame": 7, "key": "f7:b2", "true_center": [20.0, 0.0], "planted_center": [23.0, 0.0]},
           {"kind": "wrong_class", "frame": 9, "key": "f9:b1", "true_center": [30.0, 5.0]}]


def test_a_row_matches_by_key_or_near_the_true_or_planted_centre_on_its_frame():
    assert matches(row(4, None, (11.5, 0.0)), PLANTED[0])
    assert not matches(row(5, None, (10.0, 0.0)), PLANTED[0])  # another frame
    assert not matches(row(4, None, (13.0, 0.0)), PLANTED[0])
    assert matches(row(7, "f7:b2", (0.0, 0.0)), PLANTED[1])
    assert matches(row(7, None, (22.5, 0.5)), PLANTED[1])  # at the shifted box
    assert matches(row(7, None, (20.5, 0.0)), PLANTED[1])  # where the object is


def test_score_counts_found_errors_in_the_top_rows_and_rows_that_are_none():
    items = [row(9, "f9:b1", (30.0, 5.0), 1), row(1, "f1:b0", (0.0, 0.0), 2), row(4, None, (10.0, 0.5), 3)]
    r = score(items, PLANTED, top=2)
    assert r["found_share"] == pytest.approx(1 / 3)
    by = r["found_by_kind"]
    assert (by["deleted"], by["shifted"], by["wrong_class"]) == (0.0, 0.0, 1.0) and by["split"] != by["split"]  # none
    assert r["not_planted_share_top"] == pytest.approx(0.5) and r["not_planted_share_all"] == pytest.approx(1 / 3)
    assert score(items, PLANTED, top=3)["found_share"] == pytest.approx(2 / 3)


def test_a_group_finds_an_error_through_any_of_its_findings():
    g = row(1, "f1:b0", (0.0, 0.0))
    g.members = [g, row(7, None, (22.5, 0.5))]  # its worst finding elsewhere, a finding at the shifted box
    assert matches(g, PLANTED[1]) and not matches(g, PLANTED[0])


def test_long_vehicle_pieces_are_rows_without_a_label_on_a_long_vehicle_label():
    import numpy as np

    from core.bench.review import long_vehicle_pieces
    from core.types import Boxes

    bus = Boxes(center=np.array([[20.0, 0.0, 1.5], [40.0, 0.0, 0.8]]), size=np.array([[12.0, 2.6, 3.0], [4.5, 1.9, 1.6]]),
                yaw=np.zeros(2), label=np.zeros(2))
    piece, car_side, labelled = row(3, None, (25.0, 0.5)), row(3, None, (40.0, 3.0)), row(3, "f3:b0", (20.0, 0.0))
    got = long_vehicle_pieces([piece, car_side, labelled], {3: bus}, top=60)
    assert got == [piece]  # beside the 4.5 m car is no long vehicle; a row naming a label is no piece
    assert long_vehicle_pieces([piece], {3: bus}, top=0) == []


def test_planting_splits_a_track_from_its_frame_on(tmp_path):
    import numpy as np

    from core.bench.review import plant
    from core.config import Config
    from core.sources.relabel import load_corrected_labels
    from core.sources.synthetic.tiny import tiny_sequence

    seq = tiny_sequence(2.0, n_boxes=6, radar_points=400)  # enough radar for labels to plant on
    doc, planted = plant(seq, Config(), 1, np.random.default_rng(0))
    assert [e["kind"] for e in planted] == ["deleted", "shifted", "wrong_class", "split"]
    for e in planted:
        if e["kind"] == "split":
            frames = {f["index"]: f for f in doc["frames"]}
            assert frames[e["frame"]]["boxes"][e["row"]]["track_id"] == e["new_track"]
            later = [f for i, f in frames.items() if i > e["frame"]]
            assert all(b["track_id"] != e["track"] for f in later for b in f["boxes"])
    import json

    (tmp_path / "planted.json").write_text(json.dumps(doc))
    load_corrected_labels(tmp_path / "planted.json")  # a valid radarviz-labels/1 file
