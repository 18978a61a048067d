"""layers/draw.py: the ribbon meshes that replace fat lines on the ground."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from radarviz.layers.draw import polyline_segments, ribbon


def test_ribbon_quads_are_width_wide_and_face_up():
    seg = polyline_segments(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]]), 0.2, closed=False)
    v, f = ribbon(seg, 0.6)
    assert v.shape == (8, 3) and f.shape == (4, 3) and v.dtype == np.float32 and f.dtype == np.uint32
    # first segment runs along +x: its quad spans y = -0.3 .. 0.3 at z = 0.2
    np.testing.assert_allclose(sorted(set(np.round(v[:4, 1], 6))), [-0.3, 0.3], atol=1e-6)
    np.testing.assert_allclose(v[:, 2], 0.2)
    tri = v[f]
    normal_z = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2]
    assert (normal_z > 0).all()


def test_ribbon_of_nothing_is_one_degenerate_quad():
    v, f = ribbon(np.zeros((0, 2, 3), np.float32), 0.5)
    assert v.shape == (4, 3) and f.shape == (2, 3) and np.allclose(v, 0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.floats(-100, 100), st.floats(-100, 100)), min_size=2, max_size=30),
       st.floats(0.05, 2.0))
def test_ribbon_covers_each_segment_midline(points, width):
    xy = np.array(points, float)
    seg = polyline_segments(xy, 0.0, closed=False)
    v, f = ribbon(seg, width)
    assert f.max() < len(v) and np.isfinite(v).all()
    quads = v.reshape(-1, 4, 3)
    # the quad's centre is the segment's midpoint; its short sides are `width` long (or 0 for a point)
    np.testing.assert_allclose(quads.mean(1)[:, :2], seg.mean(1)[:, :2], atol=1e-3)
    length = np.linalg.norm(seg[:, 1, :2] - seg[:, 0, :2], axis=1)
    side = np.linalg.norm(quads[:, 3, :2] - quads[:, 0, :2], axis=1)
    np.testing.assert_allclose(side[length > 1e-3], width, rtol=1e-3, atol=1e-4)
