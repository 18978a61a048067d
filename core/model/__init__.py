"""NVRadarNet: network, loss, end-to-end decoding and checkpoints (paper III-E..III-G)."""

from core.model.checkpoint import bundled_checkpoint, load_checkpoint, read_checkpoint, save_checkpoint
from core.model.decode import decode
from core.model.loss import NVRadarNetLoss
from core.model.net import NVRadarNet, count_flops, count_parameters

__all__ = ["NVRadarNet", "NVRadarNetLoss", "decode", "load_checkpoint", "save_checkpoint", "read_checkpoint",
           "bundled_checkpoint", "count_flops", "count_parameters"]
