"""ROS bags as a Sequence: ``load(path, mapping=None)`` and ``write(seq, path, storage)``.

The implementation lives in the package :mod:`core.sources.ros`; this module is its public name.
"""

from core.sources.ros import (
                              ALIASES,
                              MAX_SPAN_S,
                              BagSequence,
                              SkippedSweepWarning,
                              TopicInfo,
                              detect_mapping,
                              load,
                              mapping_toml,
                              probe,
                              radar_columns,
                              read_mapping,
                              write,
)

__all__ = ["load", "write", "detect_mapping", "read_mapping", "probe", "TopicInfo", "BagSequence",
           "mapping_toml", "radar_columns", "ALIASES", "MAX_SPAN_S", "SkippedSweepWarning"]
