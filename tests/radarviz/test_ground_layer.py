"""The ground compositor blends raster layers like stacked transparent planes would."""

import numpy as np

from radarviz.layers.ground import GroundCompositor


def plane(size, rgb, a):
    p = np.zeros((size, size, 4), np.uint8)
    p[..., :3] = rgb
    p[..., 3] = a
    return p


def test_single_picture_passes_through_and_order_matters():
    g = GroundCompositor(None, ["low", "high"])
    assert g.compose() is None
    red = plane(4, (255, 0, 0), 255)
    g.set("low", red)
    assert g.compose() is red
    blue = plane(8, (0, 0, 255), 0)
    blue[0, 0] = (0, 0, 255, 255)  # sparse fine picture: one opaque pixel
    g.set("high", blue)
    out = g.compose()
    assert out.shape == (8, 8, 4)
    assert tuple(out[0, 0]) == (0, 0, 255, 255)  # top layer wins where it is opaque
    assert tuple(out[5, 5]) == (255, 0, 0, 255)  # the coarse picture, upsampled, elsewhere
    g.set("high", None)
    assert g.compose() is red


def test_half_transparent_over_half_transparent():
    g = GroundCompositor(None, ["a", "b", "c"])
    g.set("a", plane(4, (255, 255, 255), 128))
    g.set("b", plane(4, (0, 0, 0), 128))
    g.set("c", plane(8, (0, 0, 0), 0))
    out = g.compose()
    a = out[1, 1, 3] / 255
    assert abs(a - 0.75) < 0.02  # 1 - (1 - .5)^2
    assert abs(out[1, 1, 0] - 255 * (0.5 * 0.5) / 0.75) < 3  # white shows through the black at half
