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
    assert r["found_by_kind"] == {"deleted": 0.0, "shifted": 0.0, "wrong_class": 1.0}
    assert r["not_planted_share_top"] == pytest.approx(0.5) and r["not_planted_share_all"] == pytest.approx(1 / 3)
    assert score(items, PLANTED, top=3)["found_share"] == pytest.approx(2 / 3)
