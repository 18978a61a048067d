"""Training labels from LiDAR (paper III-B, III-C): label propagation to the radar frame, ground
removal and free-space targets. (``core.labels.targets`` builds the head-resolution targets.) For the
labelling tools: a box fitted to its points (``fit``) and a track interpolated between keyframes in the
world frame (``interpolate``)."""

from core.labels.fit import BoxFit, FitError, fit_box
from core.labels.freespace import FREE, OCCUPIED, PARTIAL, UNOBSERVED, freespace_target, polygon_mask
from core.labels.ground import ground_mask, ground_segmentation
from core.labels.interpolate import TrackBoxes, interpolate_rig, interpolate_world
from core.labels.propagate import Propagation, Reason, closest_label_frame, labels_for, propagate

__all__ = ["propagate", "Propagation", "Reason", "closest_label_frame", "labels_for", "ground_mask", "ground_segmentation",
           "freespace_target", "polygon_mask", "FREE", "OCCUPIED", "UNOBSERVED", "PARTIAL", "fit_box", "BoxFit",
           "FitError", "TrackBoxes", "interpolate_world", "interpolate_rig"]
