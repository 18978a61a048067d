"""layers/draw.py: the ribbon meshes that replace fat lines on the ground."""

import numpy as np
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


def test_edge_quads_cross_along_each_segment():
    from radarviz.layers.draw import edge_quads

    seg = np.array([[[0, 0, 0], [4, 0, 0]], [[1, 1, 0], [1, 1, 2]]], np.float32)  # along x, then vertical
    v, f = edge_quads(seg, 0.2)
    assert v.shape == (16, 3) and f.shape == (8, 3) and f.max() == 15
    for k, (p0, p1) in enumerate(seg):
        q = v[8 * k: 8 * k + 8]
        d = (p1 - p0) / np.linalg.norm(p1 - p0)
        # every corner is half the width from the axis, and the corners sit at the two ends
        rel = q - p0
        off = rel - np.outer(rel @ d, d)
        np.testing.assert_allclose(np.linalg.norm(off, axis=1), 0.1, rtol=1e-5)
        np.testing.assert_allclose(sorted(set(np.round(rel @ d, 5))), [0.0, np.linalg.norm(p1 - p0)], atol=1e-5)
        # the two quads are perpendicular to each other and to the segment
        qa, qb = off[0] - off[1], off[2] - off[3]
        assert abs(qa @ qb) < 1e-6 and abs(qa @ d) < 1e-6 and abs(qb @ d) < 1e-6
        # each quad's two triangles cover a width x length rectangle
        tri = v[f[4 * k: 4 * k + 4]]
        area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) / 2
        np.testing.assert_allclose(area.sum(), 2 * 0.2 * np.linalg.norm(p1 - p0), rtol=1e-5)
    # a horizontal segment: one quad lies flat (what the top-down view sees), one stands upright
    flat = v[:4, 2]
    assert np.allclose(flat[:2], 0) and np.allclose(np.abs(flat[2:]), 0.1)


class FakeMesh:
    def __init__(self, v, f, color, opacity=None, visible=True):
        self.vertices, self.faces, self.color, self.opacity, self.visible = v, f, color, opacity, visible


class FakeScene:
    def __init__(self):
        self.added = []

    def add_mesh_simple(self, name, v, f, color, **kw):
        self.added.append(name)
        return FakeMesh(v, f, color, kw.get("opacity"), kw.get("visible", True))


def test_edge_meshes_one_mesh_per_colour_and_hide_the_rest():
    from radarviz.layers.draw import EdgeMeshes

    sc = FakeScene()
    em = EdgeMeshes(sc, "/x", 0.2)
    seg = np.random.default_rng(0).uniform(-5, 5, (6, 2, 3)).astype(np.float32)
    col = np.array([[255, 0, 0]] * 3 + [[0, 255, 0]] * 2 + [[0, 0, 255]], np.uint8)
    em.show(seg, col)
    assert len(sc.added) == 3 and em.n_visible == 3
    assert sorted(len(h.vertices) for h in em.handles) == [8, 16, 24]  # 8 vertices a segment
    em.show(seg[:2], col[:2])  # one colour left: the other meshes are hidden, not left stale
    assert em.n_visible == 1 and len(sc.added) == 3 and len(em.handles[0].vertices) == 16
    assert em.handles[0].color == (255, 0, 0)
    em.show(np.zeros((0, 2, 3)), np.zeros((0, 3)))
    assert em.n_visible == 0


def test_box_solids_are_closed_boxes_facing_out():
    from radarviz.layers.draw import box_solids

    center = np.array([[1.0, 2.0, 0.8], [-10.0, 3.0, 1.0]])
    size = np.array([[4.0, 2.0, 1.6], [0.8, 0.8, 2.0]])
    yaw = np.array([0.3, -2.0])
    v, f = box_solids(center, size, yaw)
    assert v.shape == (16, 3) and f.shape == (24, 3) and v.dtype == np.float32 and f.dtype == np.uint32
    for k in range(2):
        vk = v[8 * k: 8 * k + 8]
        np.testing.assert_allclose(vk.mean(0), center[k], atol=1e-5)
        np.testing.assert_allclose(np.ptp(vk[:, 2]), size[k, 2], atol=1e-5)
        tri = v[f[12 * k: 12 * k + 12]]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        assert ((tri.mean(1) - center[k]) * normal).sum(1).min() > 0  # every triangle faces outward
        area = np.linalg.norm(normal, axis=1).sum() / 2  # the surface of an l x w x h box
        l, w, h = size[k]
        np.testing.assert_allclose(area, 2 * (l * w + l * h + w * h), rtol=1e-5)
    v0, f0 = box_solids(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    assert v0.shape == (8, 3) and f0.shape == (12, 3) and np.allclose(v0, 0)


def test_solid_box_meshes_one_node_per_look_and_hide_unused_looks():
    from radarviz.layers.draw import SolidBoxMeshes

    sc = FakeScene()
    sm = SolidBoxMeshes(sc, "/p")
    rng = np.random.default_rng(1)
    center, size, yaw = rng.uniform(-20, 20, (5, 3)), rng.uniform(0.5, 4, (5, 3)), rng.uniform(-3, 3, 5)
    looks = [((90, 160, 255), 0.18), ((150, 150, 150), 0.18)]
    sm.show(center, size, yaw, np.array([0, 0, 1, 0, 0]), looks)
    assert len(sc.added) == 2 and sm.n_visible == 2
    assert [len(h.vertices) for h in sm.handles] == [32, 8]
    sm.show(center[:2], size[:2], yaw[:2], np.array([0, 0]), looks)  # no ignored box: its mesh is hidden
    assert len(sc.added) == 2 and sm.n_visible == 1 and len(sm.handles[0].vertices) == 16
    sm.show(center[:0], size[:0], yaw[:0], np.zeros(0, int), looks)
    assert sm.n_visible == 0
