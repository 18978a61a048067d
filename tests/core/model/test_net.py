import pytest
import torch

from core.config import ModelConfig
from core.errors import DataError
from core.model import NVRadarNet, count_flops, count_parameters


@pytest.mark.parametrize("size", [800, 1024])
def test_output_shapes_full_width(size):
    torch.manual_seed(0)
    model = NVRadarNet(ModelConfig(input_size=size)).eval()
    print(f"\n{size}x{size} width 1.0: {count_parameters(model) / 1e6:.2f} M params, "
          f"{count_flops(model, size) / 1e9:.1f} GFLOPs")
    with torch.no_grad():  # fp32: bf16 autocast is emulated (minutes) on CPUs without AVX512-BF16 / AMX
        out = model(torch.rand(1, 5, size, size))
    assert out["cls"].shape == (1, 4, size // 4, size // 4)
    assert out["reg"].shape == (1, 6, size // 4, size // 4)
    assert out["occ"].shape == (1, 2, size // 2, size // 2)


def test_channels_follow_the_paper_table_and_width():
    full = NVRadarNet(ModelConfig())
    assert full.channels == (64, 64, 128, 256, 512)
    quarter = NVRadarNet(ModelConfig(width=0.25))
    assert quarter.channels == (16, 16, 32, 64, 128)
    tiny = NVRadarNet(ModelConfig(width=0.01))
    assert min(tiny.channels) == 8
    # 17 encoder convs (1, 2a-b, 3a-b, 4a-d, 5a-d, 6a-d), each followed by batch norm
    convs = [m for m in full.modules() if isinstance(m, torch.nn.Conv2d) and m.kernel_size != (1, 1)]
    bns = [m for m in full.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert len(convs) == 17 and len(bns) == 18  # + the free-space head's mid batch norm
    strides = [m.stride[0] for m in convs]
    assert strides == [2, 2, 1, 1, 1, 2, 1, 1, 1, 2, 1, 1, 1, 1, 1, 1, 1]


def test_flops_scale_with_area_and_width():
    m = NVRadarNet(ModelConfig(width=0.25))
    assert count_flops(m, 256) == pytest.approx(4 * count_flops(m, 128), rel=1e-6)
    full = NVRadarNet(ModelConfig())
    assert 60e9 < count_flops(full, 800) < 100e9  # about 80 GFLOPs for the paper's 800x800 input


def test_small_grid_shapes_and_gradient_flow():
    model = NVRadarNet(ModelConfig(width=0.125, input_size=64))
    x = torch.rand(2, 5, 64, 64)
    out = model(x)
    (out["cls"].sum() + out["reg"].sum() + out["occ"].sum()).backward()
    assert all(p.grad is not None for p in model.parameters())


@pytest.mark.parametrize("shape", [(1, 5, 100, 96), (1, 5, 96, 72)])
def test_input_not_divisible_by_16_is_refused(shape):
    model = NVRadarNet(ModelConfig(width=0.125, input_size=96))
    with pytest.raises(DataError, match="not divisible by 16"):
        model(torch.rand(*shape))


def test_wrong_channel_count_is_refused():
    model = NVRadarNet(ModelConfig(width=0.125, input_size=64))
    with pytest.raises(DataError, match=r"\(B, 5, H, W\)"):
        model(torch.rand(1, 3, 64, 64))
