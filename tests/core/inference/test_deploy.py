"""The inference form computes the network's function: folded batch norm, heads as convs + pixel shuffle."""

import numpy as np
import onnx
import pytest
import torch
from torch import nn

from core.config import ModelConfig
from core.inference.deploy import _deconv_s2_as_3x3, _stride_deconv_as_1x1, deploy_net, write_onnx
from core.inference.onnxruntime_backend import ort_session
from core.model import NVRadarNet
from tests.core.inference.conftest import reference


def test_deploy_form_equals_the_network(model, frames):
    dep = deploy_net(model)
    for x in frames[:3]:
        ref = reference(model, x)
        with torch.no_grad():
            out = dict(zip(("cls", "reg", "occ"), (t.numpy() for t in dep(torch.from_numpy(x)))))
        for k in ref:
            assert out[k].shape == ref[k].shape
            assert np.abs(out[k] - ref[k]).max() <= 1e-4 * np.abs(ref[k]).max(), k
    # no batch norm and no transposed conv left; the input model is untouched
    kinds = {type(m) for m in dep.modules()}
    assert nn.BatchNorm2d not in kinds and nn.ConvTranspose2d not in kinds
    assert isinstance(model.cls_head, nn.ConvTranspose2d) and isinstance(model.block6[0][1], nn.BatchNorm2d)


@pytest.mark.parametrize("c_in,c_out,k", [(8, 3, 4), (5, 2, 2)])
def test_stride_deconv_is_1x1_conv_and_pixel_shuffle(c_in, c_out, k):
    torch.manual_seed(1)
    d = nn.ConvTranspose2d(c_in, c_out, k, stride=k)
    w, b = _stride_deconv_as_1x1(d)
    x = torch.randn(2, c_in, 5, 7)
    with torch.no_grad():
        got = torch.nn.functional.pixel_shuffle(torch.nn.functional.conv2d(x, w, b), k)
        assert torch.allclose(got, d(x), atol=1e-5)


def test_strided_deconv_is_3x3_conv_and_pixel_shuffle():
    torch.manual_seed(2)
    d = nn.ConvTranspose2d(6, 2, 4, stride=2, padding=1)
    c = _deconv_s2_as_3x3(d)
    x = torch.randn(1, 6, 9, 11)
    with torch.no_grad():
        assert torch.allclose(torch.nn.functional.pixel_shuffle(c(x), 2), d(x), atol=1e-5)
    with pytest.raises(ValueError, match="stride-2"):
        _deconv_s2_as_3x3(nn.ConvTranspose2d(6, 2, 3, stride=2))


def test_deploy_form_of_a_wider_network_at_another_size():
    torch.manual_seed(3)
    m = NVRadarNet(ModelConfig(width=0.5, input_size=96)).eval()
    x = torch.rand(2, 5, 96, 96)
    with torch.no_grad():
        ref, out = m(x), deploy_net(m)(x)
    for k, o in zip(("cls", "reg", "occ"), out):
        assert torch.allclose(o, ref[k], atol=1e-4, rtol=1e-4), k


def test_onnx_of_the_deploy_form(tmp_path, model, frames):
    p = write_onnx(model, tmp_path / "m.onnx", 64)
    g = onnx.load(str(p)).graph
    assert {n.op_type for n in g.node} <= {"Conv", "Relu", "Add", "DepthToSpace"}
    x2 = np.concatenate(frames[:2])  # the batch axis is dynamic
    got = dict(zip(("cls", "reg", "occ"), ort_session(p).run(None, {"x": x2})))
    ref = reference(model, x2)
    for k in ref:
        assert np.abs(got[k] - ref[k]).max() <= 1e-4 * np.abs(ref[k]).max(), k
