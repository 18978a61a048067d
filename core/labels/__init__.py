"""Training labels from LiDAR (paper III-B, III-C): label propagation to the radar frame, ground
removal and free-space targets. (``core.labels.targets`` builds the head-resolution targets.)"""

from core.labels.freespace import FREE, OCCUPIED, PARTIAL, UNOBSERVED, freespace_target, polygon_mask
from core.labels.ground import ground_mask, ground_segmentation
from core.labels.propagate import Propagation, Reason, closest_label_frame, labels_for, propagate

__all__ = ["propagate", "Propagation", "Reason", "closest_label_frame", "labels_for", "ground_mask", "ground_segmentation",
           "freespace_target", "polygon_mask", "FREE", "OCCUPIED", "UNOBSERVED", "PARTIAL"]
