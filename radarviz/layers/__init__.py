"""Overlay layers, one module each. ``LAYERS`` is the default stack, bottom to top."""

from radarviz.layers.bev import BevLayer
from radarviz.layers.compare import CompareLayer
from radarviz.layers.ego import EgoLayer, RingsLayer
from radarviz.layers.freespace import FreespaceLayer
from radarviz.layers.labels import LabelLayer
from radarviz.layers.lidar import LidarLayer
from radarviz.layers.predictions import HeatmapLayer, OccupancyLayer, PredBoxLayer, RdmLayer
from radarviz.layers.radar import RadarLayer

LAYERS = (FreespaceLayer, OccupancyLayer, BevLayer, HeatmapLayer, LidarLayer, RadarLayer, LabelLayer,
          PredBoxLayer, CompareLayer, RdmLayer, EgoLayer, RingsLayer)

__all__ = ["LAYERS", "BevLayer", "CompareLayer", "EgoLayer", "RingsLayer", "FreespaceLayer", "LabelLayer", "LidarLayer",
           "HeatmapLayer", "OccupancyLayer", "PredBoxLayer", "RdmLayer", "RadarLayer"]
