"""Corrected labels of one sequence (``radarviz-label-corrections/1`` JSON): reader, writer, and a Sequence
view that carries them.

The app's ``radarviz export-labels --format json`` and its training / evaluation jobs write this file
(``labels.json``); ``radarviz train --labels FILE`` and ``radarviz eval --labels FILE`` read it::

    {"format": "radarviz-label-corrections/1", "session": "demo", "sequence": "<Sequence.name>", "classes": [...],
     "frames": [{"index": 0, "t": 0.0, "world_from_rig": [[4x4]],
                 "boxes": [{"key": "f0:b3", "center": [x, y, z], "size": [l, w, h], "yaw": a,
                            "label": "vehicle", "label_id": 0, "track_id": 7, "velocity": [vx, vy],
                            "ignore": false, "edited": true, "num_lidar_pts": 40, "num_radar_pts": 5}]}],
     "deleted": ["f3:b1", ...], "journal_warnings": [...]}

Boxes are in the rig frame of their frame (x forward, y left, z up; metres, radians, m/s). Required
per box: ``center``, ``size``, ``yaw`` and ``label_id`` or ``label``; the rest is optional (defaults
of :class:`core.types.Boxes`). ``ignore`` = kept out of training targets (propagation gives
``Reason.IGNORED``, ``core.labels.targets`` makes an ignore region) and evaluated as ignored.
A listed frame's boxes *replace* the source's labels of that frame (deleted boxes are simply absent;
``"boxes": []`` = labelled and empty); frames not listed keep the source's labels.

This is a different schema from the ROS-bag sidecar (:mod:`core.sources.labelfiles.bag_sidecar`,
``radarviz-bag-labels/1``, frames keyed by time, optionally world-frame boxes): that one describes a
recording's labels, this one a session's corrections of an opened Sequence, keyed by frame index.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from core.errors import DataError
from core.fsio import atomic_write
from core.sources.labelfiles import CORRECTIONS_ID, OLD_IDS, check_format_id
from core.types import CLASS_NAMES, Boxes, Frame, Sequence, SequenceView

__all__ = ["FORMAT_ID", "CorrectedLabels", "load_corrected_labels", "with_labels", "LabelledSequence",
           "FrameCorrection", "corrections_doc", "write_corrections", "is_corrections_doc"]

FORMAT_ID = CORRECTIONS_ID
OLD_FORMAT_ID = OLD_IDS[CORRECTIONS_ID]
TIME_TOLERANCE_S = 1e-3  # a frame entry's "t" must match the sequence's frame time this closely


@dataclasses.dataclass(frozen=True)
class CorrectedLabels(Mapping):
    """Frame index -> corrected Boxes (rig frame, ignore flags set), read from ``path``.

    sequence: the Sequence name the file was written for ('' unknown); times: frame index -> t (s)
    as written; digests: frame index -> short hash of that frame's boxes (the frame-cache key).
    """

    path: Path
    sequence: str
    boxes: dict[int, Boxes]
    times: dict[int, float]
    digests: dict[int, str]

    def __getitem__(self, i: int) -> Boxes:
        return self.boxes[i]

    def __iter__(self) -> Iterator[int]:
        return iter(self.boxes)

    def __len__(self) -> int:
        return len(self.boxes)

    def __hash__(self) -> int:
        return hash((str(self.path), tuple(sorted(self.digests.items()))))

    def __eq__(self, other: object) -> bool:
        return self is other


def _boxes_digest(b: Boxes) -> str:
    h = hashlib.sha1()
    for f in ("center", "size", "yaw", "label", "track_id", "velocity", "num_lidar_pts", "num_radar_pts", "ignore"):
        a = np.ascontiguousarray(getattr(b, f))
        h.update(f.encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def _arr(bs: list[dict], key: str, default: Any, width: int | None, where: str, path: Path) -> np.ndarray:
    vals = [b.get(key, default) if default is not None else b[key] for b in bs]
    try:
        a = np.asarray(vals, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(f"{where}: '{key}' must be numbers", path=path) from None
    shape = (len(bs),) if width is None else (len(bs), width)
    if a.shape != shape:
        raise DataError(f"{where}: '{key}' must be {'a number' if width is None else f'{width} numbers'} per box",
                        path=path)
    if not np.all(np.isfinite(a)):
        raise DataError(f"{where}: '{key}' has a non-finite value", path=path)
    return a


def _frame_boxes(bs: Any, where: str, path: Path) -> Boxes:
    if not isinstance(bs, list) or not all(isinstance(b, dict) for b in bs):
        raise DataError(f"{where}: 'boxes' must be a list of objects", path=path)
    if not bs:
        return Boxes.empty()
    for j, b in enumerate(bs):
        for k in ("center", "size", "yaw"):
            if k not in b:
                raise DataError(f"{where}.boxes[{j}]: missing key '{k}'", path=path)
        if "label_id" not in b and "label" not in b:
            raise DataError(f"{where}.boxes[{j}]: missing key 'label_id' (or 'label')", path=path)
    labels = []
    for j, b in enumerate(bs):
        if "label_id" in b:
            lid = b["label_id"]
            if isinstance(lid, bool) or not isinstance(lid, int) or not 0 <= lid < len(CLASS_NAMES):
                raise DataError(f"{where}.boxes[{j}].label_id {lid!r} is not 0..{len(CLASS_NAMES) - 1}", path=path)
        else:
            if b["label"] not in CLASS_NAMES:
                raise DataError(f"{where}.boxes[{j}].label {b['label']!r} is not one of {list(CLASS_NAMES)}",
                                path=path)
            lid = CLASS_NAMES.index(b["label"])
        labels.append(lid)
    ignore = [b.get("ignore", False) for b in bs]
    if not all(isinstance(v, bool) for v in ignore):
        raise DataError(f"{where}: 'ignore' must be true or false", path=path)
    size = _arr(bs, "size", None, 3, where, path)
    if np.any(size <= 0):
        raise DataError(f"{where}: 'size' must be positive", path=path)
    return Boxes(center=_arr(bs, "center", None, 3, where, path), size=size,
                 yaw=_arr(bs, "yaw", None, None, where, path), label=np.array(labels),
                 track_id=_arr(bs, "track_id", -1, None, where, path).astype(np.int64),
                 velocity=_arr(bs, "velocity", [0.0, 0.0], 2, where, path),
                 num_lidar_pts=_arr(bs, "num_lidar_pts", -1, None, where, path).astype(np.int32),
                 num_radar_pts=_arr(bs, "num_radar_pts", -1, None, where, path).astype(np.int32),
                 ignore=np.array(ignore, bool))


def load_corrected_labels(path: str | Path) -> CorrectedLabels:
    """Read a ``radarviz-label-corrections/1`` file -> :class:`CorrectedLabels` (frame index -> Boxes).

    DataError naming the file and the entry on anything malformed (not JSON, wrong ``format``, a frame
    without ``index`` / ``boxes``, a duplicate index, a box without centre / size / yaw / label, ...).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except OSError as e:
        raise DataError(f"cannot read labels: {e.strerror}", path=path) from e
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"not valid JSON: {e}", path=path) from e
    if not isinstance(doc, dict) or not check_format_id(doc.get("format"), FORMAT_ID, path):
        raise DataError(f"not a {FORMAT_ID} file (key 'format')", path=path)
    frames = doc.get("frames", [])
    if not isinstance(frames, list):
        raise DataError("key 'frames' must be a list", path=path)
    seq_name = doc.get("sequence", "") or ""
    if not isinstance(seq_name, str):
        raise DataError("key 'sequence' must be a string", path=path)
    boxes: dict[int, Boxes] = {}
    times: dict[int, float] = {}
    for k, fr in enumerate(frames):
        where = f"frames[{k}]"
        if not isinstance(fr, dict):
            raise DataError(f"{where} must be an object", path=path)
        idx = fr.get("index")
        if isinstance(idx, bool) or not isinstance(idx, int) or idx < 0:
            raise DataError(f"{where}: 'index' must be a frame index >= 0, got {idx!r}", path=path)
        if idx in boxes:
            raise DataError(f"{where}: frame index {idx} is listed twice", path=path)
        if "boxes" not in fr:
            raise DataError(f"{where}: missing key 'boxes'", path=path)
        if "t" in fr:
            try:
                times[idx] = float(fr["t"])
            except (TypeError, ValueError):
                raise DataError(f"{where}: 't' must be a number (s)", path=path) from None
        boxes[idx] = _frame_boxes(fr["boxes"], where, path)
    return CorrectedLabels(path=path, sequence=seq_name, boxes=boxes, times=times,
                           digests={i: _boxes_digest(b) for i, b in boxes.items()})


class LabelledSequence(SequenceView):
    """``seq`` with the frames listed in ``labels`` carrying the corrected boxes; all else delegated."""

    def __init__(self, seq: Sequence, labels: CorrectedLabels) -> None:
        super().__init__(seq)
        self.labels = labels

    def frame(self, i: int) -> Frame:
        f = self.base[i]
        b = self.labels.boxes.get(i)
        return f if b is None else dataclasses.replace(f, boxes=b.select(slice(None)))

    def __getattr__(self, name: str) -> Any:  # anything else a source offers (only called for missing attributes)
        if name in ("base", "labels"):
            raise AttributeError(name)
        return getattr(self.base, name)


def with_labels(seq: Sequence, labels: CorrectedLabels) -> LabelledSequence:
    """A Sequence view of ``seq`` whose frames carry ``labels``; DataError (naming the labels file) if
    they were written for another sequence (name), index a frame past the end, or their frame
    times disagree with the sequence's by more than 1 ms."""
    path = labels.path
    if labels.sequence and seq.name and labels.sequence != seq.name:
        raise DataError(f"the labels are for sequence {labels.sequence!r}, not {seq.name!r}", path=path)
    n = len(seq)
    bad = sorted(i for i in labels.boxes if i >= n)
    if bad:
        raise DataError(f"frame index {bad[0]} is past the end of sequence {seq.name!r} ({n} frames)", path=path)
    if labels.times:
        idx = np.array(sorted(labels.times))
        dt = np.abs(np.asarray(seq.times, np.float64)[idx] - np.array([labels.times[i] for i in idx]))
        if np.any(dt > TIME_TOLERANCE_S):
            k = int(np.argmax(dt))
            raise DataError(f"frame {int(idx[k])} has t = {labels.times[int(idx[k])]:.6f} s but sequence "
                            f"{seq.name!r} has it at {float(seq.times[idx[k]]):.6f} s", path=path)
    return LabelledSequence(seq, labels)


# ------------------------------------------------------------------------------------------- writing

@dataclasses.dataclass(frozen=True)
class FrameCorrection:
    """One frame of a corrections file: its boxes (rig frame) with their keys and edited flags."""

    index: int
    t: float  # s
    world_from_rig: np.ndarray  # (4,4)
    boxes: Boxes
    keys: list[str]
    edited: list[bool]


def corrections_doc(frames: list[FrameCorrection], *, session: str, sequence: str, deleted: list[str],
                    journal_warnings: list[str]) -> dict[str, Any]:
    """The ``radarviz-label-corrections/1`` document of ``frames`` (the schema in the module docstring)."""
    out = []
    for fr in frames:
        b = fr.boxes
        out.append({"index": int(fr.index), "t": float(fr.t), "world_from_rig": np.asarray(fr.world_from_rig).tolist(),
                    "boxes": [{
                        "key": key, "center": [float(v) for v in b.center[j]], "size": [float(v) for v in b.size[j]],
                        "yaw": float(b.yaw[j]), "label": CLASS_NAMES[int(b.label[j])], "label_id": int(b.label[j]),
                        "track_id": int(b.track_id[j]), "velocity": [float(v) for v in b.velocity[j]],
                        "ignore": bool(b.ignore[j]), "edited": bool(fr.edited[j]),
                        "num_lidar_pts": int(b.num_lidar_pts[j]), "num_radar_pts": int(b.num_radar_pts[j]),
                    } for j, key in enumerate(fr.keys)]})
    return {"format": FORMAT_ID, "session": session, "sequence": sequence, "classes": list(CLASS_NAMES),
            "frames": out, "deleted": list(deleted), "journal_warnings": list(journal_warnings)}


def write_corrections(path: str | Path, doc: dict[str, Any]) -> Path:
    """Write a document of :func:`corrections_doc` (atomic; a non-finite number is a DataError, nothing written)."""
    path = Path(path)
    try:
        text = json.dumps(doc, indent=1, allow_nan=False)
    except ValueError as e:
        raise DataError(f"refusing to write a non-finite number ({e})", path=path) from None
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, text)


def is_corrections_doc(doc: Any) -> bool:
    """True for a parsed JSON document in this format (current or older id; no notice)."""
    return isinstance(doc, dict) and doc.get("format") in (FORMAT_ID, OLD_FORMAT_ID)
