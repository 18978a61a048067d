"""The review queue: a ranked list of the labels (and unlabelled objects) worth a look over a sequence.

:mod:`core.review.items` (rows, kinds, the ``radarviz-review/2`` document and its reader), :mod:`core.review.queue`
(pure functions from per-frame evidence to the ranked rows), :mod:`core.review.compute` (the network
stage per frame, cached, and the whole-sequence build with progress).
"""

from core.review.compute import (
                                 NetStage,
                                 StageCache,
                                 checkpoint_forward,
                                 compute_stage,
                                 evidence,
                                 review_sequence,
                                 source_keys,
                                 stage_key,
)
from core.review.items import FORMAT_ID, Kind, ReviewItem, read_document, to_document
from core.review.queue import FrameEvidence, ReviewConfig, build_queue, frame_items, merge_items, track_items

__all__ = ["FORMAT_ID", "Kind", "ReviewItem", "to_document", "read_document", "FrameEvidence", "ReviewConfig", "build_queue",
           "frame_items", "track_items", "merge_items", "NetStage", "StageCache", "stage_key", "compute_stage",
           "evidence", "review_sequence", "checkpoint_forward", "source_keys"]
