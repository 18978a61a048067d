"""The two label files: distinct ids, round trips through their writers, older ids read with a notice."""

import json

import numpy as np
import pytest

from core.errors import DataError, OldFormatWarning
from core.sources.labelfiles import BAG_LABELS_ID, CORRECTIONS_ID, OLD_IDS, bag_sidecar, corrections
from core.types import Boxes


def _boxes(n=2):
    return Boxes(center=np.arange(3 * n, dtype=np.float32).reshape(n, 3), size=np.full((n, 3), 2.0, np.float32),
                 yaw=np.linspace(0, 1, n).astype(np.float32), label=np.arange(n) % 3, track_id=np.arange(n))


def test_ids_are_distinct_from_each_other_and_from_the_older_ones():
    ids = {BAG_LABELS_ID, CORRECTIONS_ID}
    assert len(ids) == 2 and ids.isdisjoint(OLD_IDS.values())
    assert bag_sidecar.SCHEMA == BAG_LABELS_ID and corrections.FORMAT_ID == CORRECTIONS_ID


def test_bag_sidecar_round_trip_writes_the_current_id(tmp_path):
    p = tmp_path / "drive.labels.json"
    bag_sidecar.write(p, [(1.5, _boxes())], frame_id="odom", time_tolerance_s=0.01)
    assert json.loads(p.read_text())["schema"] == BAG_LABELS_ID
    frame_id, tol, frames = bag_sidecar.read(p)
    assert (frame_id, tol, len(frames)) == ("odom", 0.01, 1)
    np.testing.assert_allclose(frames[0][1].center, _boxes().center)


def test_bag_sidecar_with_the_older_id_is_read_with_a_notice(tmp_path):
    p = tmp_path / "drive.labels.json"
    bag_sidecar.write(p, [(1.5, _boxes())])
    doc = json.loads(p.read_text())
    p.write_text(json.dumps({**doc, "schema": OLD_IDS[BAG_LABELS_ID]}))
    with pytest.warns(OldFormatWarning, match=r"drive\.labels\.json.*radarviz-bag-labels/1"):
        _, _, frames = bag_sidecar.read(p)
    assert len(frames[0][1]) == 2


def test_corrections_round_trip_and_older_id(tmp_path):
    frames = [corrections.FrameCorrection(0, 0.0, np.eye(4), _boxes(), ["f0:b0", "f0:b1"], [True, False])]
    doc = corrections.corrections_doc(frames, session="s", sequence="seq", deleted=["f0:b2"], journal_warnings=[])
    p = corrections.write_corrections(tmp_path / "labels.json", doc)
    assert json.loads(p.read_text())["format"] == CORRECTIONS_ID and corrections.is_corrections_doc(doc)
    back = corrections.load_corrected_labels(p)
    assert back.sequence == "seq" and list(back) == [0]
    np.testing.assert_allclose(back[0].center, _boxes().center)
    p.write_text(json.dumps({**doc, "format": OLD_IDS[CORRECTIONS_ID]}))
    with pytest.warns(OldFormatWarning, match="radarviz-label-corrections/1"):
        assert list(corrections.load_corrected_labels(p)) == [0]


def test_one_format_is_not_read_as_the_other(tmp_path):
    p = tmp_path / "drive.labels.json"
    bag_sidecar.write(p, [(1.5, _boxes())])
    with pytest.raises(DataError, match="not a radarviz-label-corrections/1 file"):
        corrections.load_corrected_labels(p)
    q = tmp_path / "labels.json"
    doc = corrections.corrections_doc([], session="s", sequence="q", deleted=[], journal_warnings=[])
    corrections.write_corrections(q, doc)
    with pytest.raises(DataError, match="schema"):
        bag_sidecar.read(q)


def test_writing_a_non_finite_number_is_refused(tmp_path):
    b = _boxes()
    b.center[0, 0] = np.nan
    doc = corrections.corrections_doc([corrections.FrameCorrection(0, 0.0, np.eye(4), b, ["a", "b"], [False] * 2)],
                                      session="s", sequence="q", deleted=[], journal_warnings=[])
    with pytest.raises(DataError, match="non-finite"):
        corrections.write_corrections(tmp_path / "x.json", doc)
    assert not (tmp_path / "x.json").exists()
