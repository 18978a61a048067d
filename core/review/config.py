"""The review queue's radii (m), class ranges and weights (:class:`ReviewConfig`), shared by the queue,
its merging of rows and the accepting of predictions."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ReviewConfig"]


@dataclass(frozen=True)
class ReviewConfig:
    """Radii (m), class ranges and weights of the queue (defaults for the paper's 0.25 m grid).

    size_range: per class ((min length, max length), (min width, max width)) in m; max_speed: per class
    m/s over ground.
    """

    match_m: float = 2.0  # a label and a prediction closer than this (BEV centre distance) are the same object
    match_iou: float = 0.3  # ... and so are two whose footprints overlap this much (BEV IoU) ...
    # ... and a prediction whose centre lies inside a label's footprint (a piece of a long vehicle)
    near_m: float = 4.0  # a prediction this close to a label may be where it should be
    suppress_m: float = 2.0  # weaker confident predictions this close to a stronger one are the same
    jump_m: float = 1.0  # off its neighbours' line by more than this: the track jumps
    repeat_m: float = 3.0  # an unlabelled prediction this close (world) to one a frame before: the same
    repeat_frames: int = 3  # ... or whose footprints overlap, at most this many frames apart
    split_m: float = 2.0  # a track starts this close (world) to where another of its class just ended: a split
    box_margin_m: float = 0.25  # grown box for counting a prediction's detections (as LabelConfig)
    filter_range_m: float = 70.0  # the clean-up range (beyond it the model and the radar are weak)
    size_range: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = (((2.5, 20.0), (1.4, 3.2)), ((0.2, 1.5), (0.2, 1.5)), ((1.0, 2.6), (0.3, 1.3)))
    max_speed: tuple[float, ...] = (55.0, 6.0, 18.0)
    max_accel: float = 15.0  # m/s^2, above any road user's (1.5 g)
