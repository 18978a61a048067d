"""The two label files of radarviz, reader and writer of each side by side.

=========================================  ==================================================================
file, format id                            what it holds
=========================================  ==================================================================
``<bag>.labels.json``,                     a *recording's* 3-D box labels, beside a ROS bag (a bag has no
``radarviz-bag-labels/1`` (key "schema")   standard place for them): frames keyed by time, boxes in the rig or
                                           world frame (:mod:`core.sources.labelfiles.bag_sidecar`)
``labels.json``,                           a *session's* corrections of an opened Sequence (``radarviz
``radarviz-label-corrections/1``           export-labels --format json``, read by ``train`` / ``eval --labels``):
(key "format")                             frames keyed by index, rig-frame boxes with ignore / edited flags
                                           (:mod:`core.sources.labelfiles.corrections`)
=========================================  ==================================================================

Files with the ids these formats had before (``radarviz.labels/1`` and ``radarviz-labels/1``, one character
apart) are still read, with a :class:`core.errors.OldFormatWarning` naming the file and the current id.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from core.errors import OldFormatWarning

__all__ = ["BAG_LABELS_ID", "CORRECTIONS_ID", "OLD_IDS", "check_format_id"]

BAG_LABELS_ID = "radarviz-bag-labels/1"
CORRECTIONS_ID = "radarviz-label-corrections/1"
OLD_IDS = {BAG_LABELS_ID: "radarviz.labels/1", CORRECTIONS_ID: "radarviz-labels/1"}  # current -> older id


def check_format_id(value: object, current: str, path: Path) -> bool:
    """True when ``value`` is the ``current`` format id, or its older id (then with an OldFormatWarning)."""
    if value == current:
        return True
    if value == OLD_IDS[current]:
        warnings.warn(f"{path}: format id {value!r} is the older name of {current!r}; the file is read as "
                      f"that format (write it again to update the id)", OldFormatWarning, stacklevel=3)
        return True
    return False
