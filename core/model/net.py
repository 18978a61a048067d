"""NVRadarNet: the encoder of the paper's table and its three heads.

Input  x: (B, 5, H, W) BEV features (doppler, elevation, rcs, azimuth, age), H and W divisible by 16.
Output logits: {"cls": (B, 4, H/4, W/4), "reg": (B, 6, H/4, W/4), "occ": (B, 2, H/2, W/2)}.

Encoder (paper Table I; every conv has batch norm and ReLU; channels times ``ModelConfig.width``):

    1      7x7 / 2   64    1/2
    2a     3x3 / 2   64    1/4      2b 3a 3b   3x3   64    1/4
    4a     3x3 / 2   128   1/8      4b 4c 4d   3x3   128   1/8
    5a     3x3 / 2   256   1/16     5b 5c 5d   3x3   256   1/16
    6a..6d 3x3       512   1/16

Heads: one 4x4 stride-4 transposed conv per detection head (1/16 -> 1/4). The free-space head has to
reach 1/2, so it uses the variant the paper mentions: two transposed convs with a skip connection in
the middle (deconv 1/16 -> 1/4, add a 1x1 projection of the 1/4 encoder feature, deconv 1/4 -> 1/2).
"""

from __future__ import annotations

from typing import TypeVar

import torch
from torch import nn

from core.config import ModelConfig
from core.errors import DataError

__all__ = ["NVRadarNet", "conv_bn_relu", "count_parameters", "count_flops", "to_channels_last"]

_M = TypeVar("_M", bound=nn.Module)


def to_channels_last(module: _M) -> _M:
    """``module.to(memory_format=torch.channels_last)``: 4-d parameters and buffers in NHWC order, in place."""
    # Module.to takes memory_format at run time; torch's overloads of it do not list the keyword
    return module.to(memory_format=torch.channels_last)  # type: ignore[call-overload]


def conv_bn_relu(c_in: int, c_out: int, k: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv (no bias: batch norm follows) + BatchNorm + ReLU, 'same' padding."""
    return nn.Sequential(nn.Conv2d(c_in, c_out, k, stride, padding=k // 2, bias=False),
                         nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


def _stage(c_in: int, c_out: int, n: int, first_stride: int) -> nn.Sequential:
    """n conv-bn-relu layers; the first one may downsample."""
    layers = [conv_bn_relu(c_in, c_out, 3, first_stride)]
    layers += [conv_bn_relu(c_out, c_out, 3, 1) for _ in range(n - 1)]
    return nn.Sequential(*layers)


class NVRadarNet(nn.Module):
    """The NVRadarNet encoder + class / regression / free-space heads (logits out)."""

    def __init__(self, cfg: ModelConfig = ModelConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        ch = lambda c: max(8, int(round(c * cfg.width)))  # noqa: E731  at least 8 channels
        c1, c2, c4, c5, c6 = ch(64), ch(64), ch(128), ch(256), ch(512)
        self.channels = (c1, c2, c4, c5, c6)
        self.stem = conv_bn_relu(cfg.in_channels, c1, 7, 2)  # layer 1, 1/2
        self.block2 = _stage(c1, c2, 2, 2)  # 2a (stride 2), 2b   1/4
        self.block3 = _stage(c2, c2, 2, 1)  # 3a, 3b              1/4
        self.block4 = _stage(c2, c4, 4, 2)  # 4a (stride 2)..4d   1/8
        self.block5 = _stage(c4, c5, 4, 2)  # 5a (stride 2)..5d   1/16
        self.block6 = _stage(c5, c6, 4, 1)  # 6a..6d              1/16
        n_cls = cfg.num_classes + 1  # background first
        self.cls_head = nn.ConvTranspose2d(c6, n_cls, 4, stride=4)  # 1/16 -> 1/4
        self.reg_head = nn.ConvTranspose2d(c6, 6, 4, stride=4)  # dx, dy, log w, log l, sin, cos
        c_occ = ch(32)
        self.occ_up1 = nn.ConvTranspose2d(c6, c_occ, 4, stride=4, bias=False)  # 1/16 -> 1/4
        self.occ_skip = nn.Conv2d(c2, c_occ, 1, bias=False)  # projection of the 1/4 feature
        self.occ_mid = nn.Sequential(nn.BatchNorm2d(c_occ), nn.ReLU(inplace=True))
        self.occ_up2 = nn.ConvTranspose2d(c_occ, 2, 4, stride=2, padding=1)  # 1/4 -> 1/2
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        # Start the class head at the background prior (most pixels are background), as detectors do,
        # so early training is not swamped by the background loss.
        nn.init.normal_(self.cls_head.weight, std=1e-3)
        cls_bias, reg_bias = self.cls_head.bias, self.reg_head.bias
        assert cls_bias is not None and reg_bias is not None  # both heads are built with a bias
        with torch.no_grad():
            cls_bias.zero_()
            cls_bias[0] = 4.0
        nn.init.normal_(self.reg_head.weight, std=1e-3)
        nn.init.zeros_(reg_bias)

    def check_input(self, x: torch.Tensor) -> None:
        """Refuse inputs the encoder cannot take (DataError with the reason)."""
        if x.ndim != 4 or x.shape[1] != self.cfg.in_channels:
            raise DataError(f"model input must be (B, {self.cfg.in_channels}, H, W), got {tuple(x.shape)}")
        h, w = x.shape[-2:]
        if h % 16 or w % 16:
            raise DataError(f"model input size {h}x{w} is not divisible by 16 (the encoder downsamples by 16)")

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        self.check_input(x)
        x = self.stem(x)  # (B, c1, H/2, W/2)
        f4 = self.block3(self.block2(x))  # (B, c2, H/4, W/4)
        f16 = self.block6(self.block5(self.block4(f4)))  # (B, c6, H/16, W/16)
        cls = self.cls_head(f16)  # (B, 4, H/4, W/4)
        reg = self.reg_head(f16)  # (B, 6, H/4, W/4)
        o = self.occ_mid(self.occ_up1(f16) + self.occ_skip(f4))  # (B, c_occ, H/4, W/4)
        occ = self.occ_up2(o)  # (B, 2, H/2, W/2)
        return {"cls": cls, "reg": reg, "occ": occ}


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def count_flops(model: NVRadarNet, size: int | tuple[int, int] = 800, batch: int = 1) -> int:
    """FLOPs (2 x multiply-accumulates) of one forward pass, from conv / transposed-conv shapes.

    Counted with forward hooks on a meta-device copy, so nothing is computed. Batch norm, ReLU and
    additions are not counted (they are < 1 % of the total).
    """
    h, w = (size, size) if isinstance(size, int) else size
    macs = 0

    def hook(m: nn.Module, inp: tuple[torch.Tensor, ...], out: torch.Tensor) -> None:
        nonlocal macs
        if isinstance(m, nn.Conv2d):
            k = m.kernel_size[0] * m.kernel_size[1] * (m.in_channels // m.groups)
            macs += out.numel() * k
        elif isinstance(m, nn.ConvTranspose2d):
            k = m.kernel_size[0] * m.kernel_size[1] * m.out_channels // m.groups
            macs += inp[0].numel() * k

    meta = NVRadarNet(model.cfg).to("meta")
    handles = [m.register_forward_hook(hook) for m in meta.modules()
               if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d))]
    with torch.no_grad():
        meta(torch.empty(batch, model.cfg.in_channels, h, w, device="meta"))
    for hd in handles:
        hd.remove()
    return 2 * macs
