"""Corrected labels of a session: the public name of :mod:`core.sources.labelfiles.corrections`."""

from core.sources.labelfiles.corrections import (
                                                 FORMAT_ID,
                                                 CorrectedLabels,
                                                 FrameCorrection,
                                                 LabelledSequence,
                                                 corrections_doc,
                                                 is_corrections_doc,
                                                 load_corrected_labels,
                                                 with_labels,
                                                 write_corrections,
)

__all__ = ["FORMAT_ID", "CorrectedLabels", "load_corrected_labels", "with_labels", "LabelledSequence",
           "FrameCorrection", "corrections_doc", "write_corrections", "is_corrections_doc"]
