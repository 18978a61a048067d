"""The rows of the review queue: what kind of finding, where, and the evidence for it.

A row points at one object in one frame: a label (``key`` like ``"f12:b3"``, the label's row in that
frame's labels, or ``"n:<id>"`` for a box a user added) or a prediction without a label (``key`` None).
``center`` is the object's BEV centre in the rig frame of that frame (x forward, y left; m),
``distance_m`` its distance from the rig origin. ``score`` in [0, 1] is the strength of the evidence
that the row is a label error (see :mod:`core.review.queue` for how each kind scores); the queue is
sorted by it, highest first, over all kinds.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Kind", "MODEL_KINDS", "ReviewItem", "FORMAT_ID", "to_document"]

FORMAT_ID = "radarviz-review/1"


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


MODEL_KINDS = frozenset({Kind.DROPPED_DETECTED, Kind.KEPT_MISSED, Kind.UNLABELLED_PREDICTION, Kind.CLASS_DISAGREEMENT})
"""Kinds whose only evidence is the network's output (the others come from the labels themselves)."""


@dataclass
class ReviewItem:
    """One row of the queue (units: m, rig frame of ``frame``).

    track: the label's track id (None: unknown or a prediction). box: for a prediction, its
    (center (3,), size (3,) l w h, yaw rad) in the rig frame, what "accept" turns into a label.
    also: the other kinds whose evidence was merged into this row.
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
    frames: tuple[int, int] | None = None  # first and last frame of a finding repeated over frames
    evidence_xy: tuple[float, float] | None = None  # the prediction (rig x, y) this row's score rests on

    @property
    def distance_m(self) -> float:
        return float((self.center[0] ** 2 + self.center[1] ** 2) ** 0.5)

    def to_dict(self) -> dict[str, Any]:
        """The JSON row of the ``radarviz-review/1`` format."""
        return {"rank": int(self.rank), "kind": self.kind.value, "frame": int(self.frame), "key": self.key,
                "center": [round(float(self.center[0]), 3), round(float(self.center[1]), 3)],
                "class": self.cls, "score": round(float(self.score), 4), "radar_count": int(self.radar_count),
                "distance_m": round(self.distance_m, 2), "reason": self.reason,
                "track": self.track, "also": [k.value for k in self.also],
                "frames": None if self.frames is None else [int(self.frames[0]), int(self.frames[1])]}


def to_document(items: list[ReviewItem], meta: dict | None = None) -> dict[str, Any]:
    """``{"format": "radarviz-review/1", "items": [...]}`` (plus ``meta`` when given), ranked best first."""
    doc: dict[str, Any] = {"format": FORMAT_ID, "items": [it.to_dict() for it in items]}
    if meta:
        doc["meta"] = meta
    return doc
