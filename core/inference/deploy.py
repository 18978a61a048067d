"""The inference form of an NVRadarNet: the same function, fewer and denser operations.

:func:`deploy_net` turns a trained :class:`core.model.NVRadarNet` (eval mode) into a
:class:`DeployNet` that computes the same logits (up to float rounding):

- every batch norm folded into the conv before it (conv with bias + ReLU);
- the three kernel-4 / stride-4 transposed convs on the 1/16 feature (class head, regression head,
  the free-space head's first upsampling) as 1x1 convs to 4 x 16, 6 x 16 and c_occ x 16 channels,
  each followed by a pixel shuffle by 4: a transposed conv whose kernel equals its stride writes
  disjoint 4x4 output blocks, so it is a per-pixel matrix product followed by depth-to-space. Dense
  GEMMs instead of scatter-style deconvolutions (which oneDNN and OpenVINO run at a small fraction
  of their conv speed). They stay three convs, not one merged one: a split costs a copy, and int8
  needs a separate activation range per head (regression offsets and class logits differ in scale);
- the free-space head's middle batch norm (after the skip sum) folded into both summands;
- its last transposed conv (kernel 4, stride 2, padding 1, 1/4 -> 1/2) as the equivalent 3x3 conv
  to 2 x 4 channels plus a pixel shuffle by 2 (the sub-pixel form of a strided deconvolution).

The module has no input checks and no Python control flow, so it traces (TorchScript, FX, ONNX).
Its forward returns the tuple (cls (B,4,H/4,W/4), reg (B,6,H/4,W/4), occ (B,2,H/2,W/2)) in the order
of :data:`OUTPUTS`.
"""

from __future__ import annotations

import copy
import threading
import warnings
from pathlib import Path

import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.fusion import fuse_conv_bn_eval

from core.model.net import NVRadarNet

__all__ = ["DeployNet", "WithProbs", "deploy_net", "write_onnx", "output_names", "OUTPUTS", "PROB_OUTPUTS", "OPSET",
           "EXPORT_LOCK"]

OUTPUTS = ("cls", "reg", "occ")
PROB_OUTPUTS = ("prob", "p_occ")  # with probs=True: foreground class probabilities, occupied probability
OPSET = 17
# torch.onnx.export is not re-entrant (two at once: "GLOBALS.in_onnx_export must be False"): one at a time
EXPORT_LOCK = threading.Lock()


def _fold_stage(seq: nn.Sequential) -> nn.Sequential:
    """conv-bn-relu blocks (possibly nested) -> conv(with bias)-relu blocks."""
    out: list[nn.Module] = []
    for block in seq:
        if isinstance(block, nn.Sequential):
            conv, bn, act = block[0], block[1], block[2]
            if not (isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d)):
                raise ValueError(f"not a conv-bn-relu block: {block}")
            out.append(nn.Sequential(fuse_conv_bn_eval(conv, bn), act))
        else:
            out.append(block)
    return nn.Sequential(*out)


def _stride_deconv_as_1x1(deconv: nn.ConvTranspose2d) -> tuple[torch.Tensor, torch.Tensor]:
    """Weights (C_out*k*k, C_in, 1, 1) and bias (C_out*k*k,) of the 1x1 conv that, followed by
    pixel_shuffle(k), equals a transposed conv with kernel k == stride k and no padding."""
    k = deconv.kernel_size[0]
    if deconv.kernel_size != (k, k) or deconv.stride != (k, k) or deconv.padding != (0, 0) or deconv.groups != 1:
        raise ValueError(f"not a kernel == stride transposed conv: {deconv}")
    w = deconv.weight.detach()  # (C_in, C_out, k, k)
    c_in, c_out = w.shape[:2]
    w1 = w.permute(1, 2, 3, 0).reshape(c_out * k * k, c_in, 1, 1)  # channel (co, ky, kx) as pixel_shuffle reads it
    b = deconv.bias.detach() if deconv.bias is not None else torch.zeros(c_out)
    return w1, b.repeat_interleave(k * k)


def _conv1x1(w: torch.Tensor, b: torch.Tensor) -> nn.Conv2d:
    conv = nn.Conv2d(w.shape[1], w.shape[0], 1)
    conv.weight.data.copy_(w)
    _bias(conv).data.copy_(b)
    return conv


def _bias(conv: nn.Conv2d) -> torch.Tensor:
    """The bias of a conv built with one."""
    if conv.bias is None:
        raise ValueError(f"{conv} has no bias")
    return conv.bias


def _deconv_s2_as_3x3(deconv: nn.ConvTranspose2d) -> nn.Conv2d:
    """A kernel-4, stride-2, padding-1 transposed conv as a 3x3 conv (padding 1) to C_out*4 channels;
    pixel_shuffle(2) of its output equals the deconvolution's output.

    Output row 2m + a takes input rows m + o (o in -1, 0, 1) through kernel row k = a + 1 - 2 o when
    0 <= k < 4 (from y = 2 i - 1 + k of the transposed conv); columns alike.
    """
    if deconv.kernel_size != (4, 4) or deconv.stride != (2, 2) or deconv.padding != (1, 1) or deconv.groups != 1:
        raise ValueError(f"not a kernel-4 / stride-2 / padding-1 transposed conv: {deconv}")
    w = deconv.weight.detach()  # (C_in, C_out, 4, 4)
    c_in, c_out = w.shape[:2]
    w3 = torch.zeros(c_out, 2, 2, c_in, 3, 3, dtype=w.dtype)
    for a in range(2):
        for oy in (-1, 0, 1):
            ky = a + 1 - 2 * oy
            if not 0 <= ky < 4:
                continue
            for b in range(2):
                for ox in (-1, 0, 1):
                    kx = b + 1 - 2 * ox
                    if 0 <= kx < 4:
                        w3[:, a, b, :, oy + 1, ox + 1] = w[:, :, ky, kx].t()
    conv = nn.Conv2d(c_in, c_out * 4, 3, padding=1, bias=True)
    conv.weight.data.copy_(w3.reshape(c_out * 4, c_in, 3, 3))
    bias = deconv.bias.detach() if deconv.bias is not None else torch.zeros(c_out)
    _bias(conv).data.copy_(bias.repeat_interleave(4))
    return conv


class DeployNet(nn.Module):
    """x (B,5,H,W) -> (cls, reg, occ) logits, the function of the NVRadarNet it was made from."""

    def __init__(self, net: NVRadarNet) -> None:
        super().__init__()
        net = copy.deepcopy(net).eval().float()
        self.stem = _fold_stage(nn.Sequential(net.stem))
        self.block2, self.block3 = _fold_stage(net.block2), _fold_stage(net.block3)
        self.block4, self.block5, self.block6 = _fold_stage(net.block4), _fold_stage(net.block5), _fold_stage(net.block6)
        bn = net.occ_mid[0]  # BN(up1(f16) + skip(f4)) = a * up1 + a * skip + b
        if not (isinstance(bn, nn.BatchNorm2d) and bn.running_var is not None and bn.running_mean is not None):
            raise ValueError(f"the free-space head's middle block starts with {bn}, not a batch norm with running stats")
        a = bn.weight.detach() / torch.sqrt(bn.running_var + bn.eps)
        b = bn.bias.detach() - bn.running_mean * a
        self.up = net.cls_head.stride[0]
        self.cls_head = _conv1x1(*_stride_deconv_as_1x1(net.cls_head))
        self.reg_head = _conv1x1(*_stride_deconv_as_1x1(net.reg_head))
        w_up, b_up = _stride_deconv_as_1x1(net.occ_up1)
        scale = a.repeat_interleave(self.up * self.up)
        self.occ_up = _conv1x1(w_up * scale.view(-1, 1, 1, 1), b_up * scale)
        skip = net.occ_skip  # 1x1 conv, no bias
        self.skip = nn.Conv2d(skip.in_channels, skip.out_channels, 1)
        self.skip.weight.data.copy_(skip.weight.detach() * a.view(-1, 1, 1, 1))
        _bias(self.skip).data.copy_(b + (skip.bias.detach() * a if skip.bias is not None else 0.0))
        self.occ_out = _deconv_s2_as_3x3(net.occ_up2)
        self.eval()

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        f4 = self.block3(self.block2(self.stem(x)))  # (B, c2, H/4, W/4)
        f16 = self.block6(self.block5(self.block4(f4)))  # (B, c6, H/16, W/16)
        cls = F.pixel_shuffle(self.cls_head(f16), self.up)  # (B, 4, H/4, W/4)
        reg = F.pixel_shuffle(self.reg_head(f16), self.up)  # (B, 6, H/4, W/4)
        o = F.relu(F.pixel_shuffle(self.occ_up(f16), self.up) + self.skip(f4))  # (B, c_occ, H/4, W/4)
        occ = F.pixel_shuffle(self.occ_out(o), 2)  # (B, 2, H/2, W/2)
        return cls, reg, occ


class WithProbs(nn.Module):
    """(cls, reg, occ) -> (cls, reg, occ, prob (B,C,H/4,W/4) foreground class probabilities,
    p_occ (B,H/2,W/2) occupied probability), all inside the graph: a viewer then needs no
    element-wise passes over the maps of its own (each would hand Python's GIL over once)."""

    def __init__(self, inner: nn.Module) -> None:
        super().__init__()
        self.inner = inner

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        cls, reg, occ = self.inner(x)
        prob = torch.softmax(cls.float(), dim=1)[:, 1:]
        p_occ = torch.softmax(occ.float(), dim=1)[:, 1]
        return cls, reg, occ, prob, p_occ


def output_names(probs: bool = False) -> tuple[str, ...]:
    return OUTPUTS + (PROB_OUTPUTS if probs else ())


def deploy_net(net: NVRadarNet) -> DeployNet:
    """The inference form of an NVRadarNet (the input is not modified)."""
    return DeployNet(net)


def write_onnx(model: NVRadarNet, path: str | Path, size: int, opset: int = OPSET, probs: bool = False) -> Path:
    """The inference form of ``model`` as ONNX: input "x" (B,5,size,size) f32 with a dynamic batch
    axis, outputs cls / reg / occ logits (Conv, Relu, Add, DepthToSpace only); ``probs``: also
    prob / p_occ (:class:`WithProbs`). One export at a time in this process (:data:`EXPORT_LOCK`); the
    backends share one file per weights digest (:func:`core.inference.onnx_cache.onnx_file`)."""
    path = Path(path)
    dep = WithProbs(deploy_net(model)) if probs else deploy_net(model)
    names = output_names(probs)
    c = getattr(getattr(model, "cfg", None), "in_channels", 5)
    x = torch.zeros(1, c, size, size)
    dyn = {"x": {0: "batch"}, **{k: {0: "batch"} for k in names}}
    # the TorchScript exporter: the torch.export-based one needs onnxscript, which is not a dependency here
    with EXPORT_LOCK, torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(dep, (x,), str(path), input_names=["x"], output_names=list(names),
                          opset_version=opset, dynamic_axes=dyn, dynamo=False, do_constant_folding=True)
    return path
