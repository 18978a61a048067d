"""Input generation (paper III-A): accumulate radar peaks over time, rasterise them to the BEV input."""

from core.preprocess.accumulate import accumulate, accumulate_all, to_rig
from core.preprocess.bev import CHANNELS, pixel_index, rasterize

__all__ = ["accumulate", "accumulate_all", "to_rig", "rasterize", "pixel_index", "CHANNELS"]
