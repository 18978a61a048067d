"""The rows of the review queue: what kind of finding, where, and the evidence for it.

A finding points at one object in one frame: a label (``key`` like ``"f12:b3"``, the label's row in that
frame's labels, or ``"n:<id>"`` for a box a user added) or a prediction without a label (``key`` None).
The queue's rows are groups of findings about one object (:func:`core.review.merge.group_objects`): a
group is its worst finding (frame, key, centre, kind, score) with ``members`` (every finding of the
group, by frame) and ``frames`` (the frames they are on).
``center`` is the object's BEV centre in the rig frame of that frame (x forward, y left; m),
``distance_m`` its distance from the rig origin. ``score`` in [0, 1] is the strength of the evidence
that the row is a label error (see :mod:`core.review.queue` for how each kind scores); the queue is
sorted by it, highest first, over all kinds.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, SupportsInt

import numpy as np

from core.types import CLASS_NAMES, Boxes

__all__ = ["Kind", "MODEL_KINDS", "ReviewItem", "FrameEvidence", "class_name", "FORMAT_ID", "FORMAT_IDS", "to_document", "read_document"]

FORMAT_ID = "radarviz-review/2"
FORMAT_IDS = ("radarviz-review/1", FORMAT_ID)
"""/1: one row per finding, ``frames`` [first, last] or null; /2: one row per object, ``frames`` the list
of its frames and ``members`` its findings (frame, kind, key, center, score, radar_count, reason)."""


class Kind(str, enum.Enum):
    """What a row found (the value is the name written to JSON)."""

    DROPPED_DETECTED = "dropped_detected"  # propagation dropped the label, the model detects it
    KEPT_MISSED = "kept_missed"  # kept label the model does not detect
    UNLABELLED_PREDICTION = "unlabelled_prediction"  # confident prediction with no label near
    CLASS_DISAGREEMENT = "class_disagreement"  # label and its matched prediction differ in class
    IMPLAUSIBLE_SIZE = "implausible_size"  # length / width outside the class's range
    IMPLAUSIBLE_SPEED = "implausible_speed"  # the track jumps, or moves faster than the class can
    TRACK_FLIP = "track_flip"  # propagation keeps the track around this frame, drops it here (or back)
    TRACK_GAP = "track_gap"  # the track has labels in the frames before and after, none here
    TRACK_CLASS = "track_class"  # the track has another class in the frames before and after
    TRACK_SPLIT = "track_split"  # a track starts where another of its class ended a frame before


MODEL_KINDS = frozenset({Kind.DROPPED_DETECTED, Kind.KEPT_MISSED, Kind.UNLABELLED_PREDICTION, Kind.CLASS_DISAGREEMENT})
"""Kinds whose only evidence is the network's output (the others come from the labels themselves)."""


@dataclass
class ReviewItem:
    """One row of the queue (units: m, rig frame of ``frame``).

    track: the label's track id (None: unknown or a prediction). box: for a prediction, its
    (center (3,), size (3,) l w h, yaw rad) in the rig frame, what "accept" turns into a label.
    also: the other kinds whose evidence was merged into this row. frames: the frames of a group's
    findings (sorted); members: the findings of a group (itself among them), by frame.
    """

    kind: Kind
    frame: int
    key: str | None
    center: tuple[float, float]
    cls: str
    score: float
    radar_count: int
    reason: str
    track: int | None = None
    box: tuple[tuple[float, float, float], tuple[float, float, float], float] | None = None
    also: list[Kind] = field(default_factory=list)
    rank: int = 0
    frames: tuple[int, ...] | None = None
    evidence_xy: tuple[float, float] | None = None  # the prediction (rig x, y) this row's score rests on
    members: list["ReviewItem"] = field(default_factory=list)

    @property
    def distance_m(self) -> float:
        return float((self.center[0] ** 2 + self.center[1] ** 2) ** 0.5)

    def finding_dict(self) -> dict[str, Any]:
        """One finding of a group (the ``members`` entries of ``radarviz-review/2``)."""
        return {"frame": int(self.frame), "kind": self.kind.value, "key": self.key,
                "center": [round(float(self.center[0]), 3), round(float(self.center[1]), 3)],
                "score": round(float(self.score), 4), "radar_count": int(self.radar_count),
                "distance_m": round(self.distance_m, 2), "reason": self.reason}

    def to_dict(self) -> dict[str, Any]:
        """The JSON row of the ``radarviz-review/2`` format."""
        members = self.members or [self]
        return {"rank": int(self.rank), "kind": self.kind.value, "frame": int(self.frame), "key": self.key,
                "center": [round(float(self.center[0]), 3), round(float(self.center[1]), 3)],
                "class": self.cls, "score": round(float(self.score), 4), "radar_count": int(self.radar_count),
                "distance_m": round(self.distance_m, 2), "reason": self.reason,
                "track": self.track, "also": [k.value for k in self.also],
                "frames": sorted({int(m.frame) for m in members}),
                "members": [m.finding_dict() for m in members]}


def to_document(items: list[ReviewItem], meta: dict | None = None) -> dict[str, Any]:
    """``{"format": "radarviz-review/2", "items": [...]}`` (plus ``meta`` when given), ranked best first."""
    doc: dict[str, Any] = {"format": FORMAT_ID, "items": [it.to_dict() for it in items]}
    if meta:
        doc["meta"] = meta
    return doc


def read_document(doc: Any, path: str | None = None) -> list[ReviewItem]:
    """The rows of a ``radarviz-review/1`` or ``/2`` document (a /1 row is a group of one finding, its
    ``frames`` [first, last] read as those two frames); DataError naming ``path`` on anything else."""
    from core.errors import DataError

    if not isinstance(doc, dict) or doc.get("format") not in FORMAT_IDS:
        raise DataError(f"not a review queue ({' or '.join(FORMAT_IDS)}; key 'format')", path=path)
    out: list[ReviewItem] = []
    try:
        for n, row in enumerate(doc["items"]):
            def finding(r: dict, cls: str) -> ReviewItem:
                return ReviewItem(kind=Kind(r["kind"]), frame=int(r["frame"]), key=r.get("key"),
                                  center=(float(r["center"][0]), float(r["center"][1])), cls=cls,
                                  score=float(r["score"]), radar_count=int(r["radar_count"]), reason=str(r["reason"]))
            it = finding(row, str(row["class"]))
            it.rank, it.track = int(row.get("rank", n + 1)), row.get("track")
            it.also = [Kind(k) for k in row.get("also", [])]
            fr = row.get("frames")
            it.frames = tuple(int(f) for f in fr) if fr else (it.frame,)
            it.members = [finding(m, it.cls) for m in row["members"]] if "members" in row else [it]
            out.append(it)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise DataError(f"bad review row {len(out)}: {type(e).__name__}: {e}", path=path) from None
    return out


def class_name(label: SupportsInt) -> str:
    """The class name of a label code ("vehicle", ...; an unknown code as its number)."""
    c = int(label)
    return CLASS_NAMES[c] if 0 <= c < len(CLASS_NAMES) else str(c)


@dataclass
class FrameEvidence:
    """What the queue reads of one frame (rig frame at the frame time; m, m/s, rad).

    labels: the labels propagation counted (``boxes_moved``); keys: one per label row; reason (M,) u8
    :class:`core.labels.propagate.Reason`; radar_count (M,) detections in each label; candidates: network
    boxes of every class above the score floor (score set); radar_xy (N, 2) detections after the RCS cut;
    world_from_rig (4, 4); t: frame time (s).
    """

    index: int
    t: float
    world_from_rig: np.ndarray
    labels: Boxes
    keys: list[str]
    reason: np.ndarray
    radar_count: np.ndarray
    candidates: Boxes
    radar_xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
