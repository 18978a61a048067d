"""Fit to points (core.labels.fit): a known box's yaw and size come back from synthetic LiDAR-like
points on its sides and roof, the ground around it is not part of it, and an empty disc is refused."""

import numpy as np
import pytest

from core import geometry
from core.labels.fit import FitError, fit_box


def box_points(center, size, yaw, n=600, seed=0, noise=0.02, sides="all"):
    """Points on the vertical sides and the roof of a box standing on z = 0 (rig frame)."""
    rng = np.random.default_rng(seed)
    l, w, h = size
    u = rng.uniform(-0.5, 0.5, size=(n, 3))
    face = rng.integers(0, 5 if sides == "all" else 2, size=n)  # 0..3 sides, 4 roof
    local = np.empty((n, 3))
    local[:, 0] = u[:, 0] * l
    local[:, 1] = u[:, 1] * w
    local[:, 2] = (u[:, 2] + 0.5) * h
    local[face == 0, 0] = l / 2
    local[face == 1, 1] = w / 2
    local[face == 2, 0] = -l / 2
    local[face == 3, 1] = -w / 2
    local[face == 4, 2] = h
    local[:, 2] = np.clip(local[:, 2], 0.3, None)  # a LiDAR sees little below the sills
    pts = local @ geometry.rot_z(yaw).T + np.asarray(center)
    return pts + rng.normal(0, noise, pts.shape)


def ground_points(center, radius, n=800, seed=1):
    rng = np.random.default_rng(seed)
    r, a = radius * np.sqrt(rng.uniform(size=n)), rng.uniform(0, 2 * np.pi, n)
    z = rng.normal(0.0, 0.03, n)
    return np.c_[center[0] + r * np.cos(a), center[1] + r * np.sin(a), z]


@pytest.mark.parametrize("yaw", [0.0, 0.4, -1.2, 2.9, -3.1])
def test_known_box_yaw_and_size_recovered(yaw):
    c, size = np.array([12.0, -4.0, 0.0]), (4.6, 1.9, 1.5)
    pts = np.r_[box_points(c, size, yaw, seed=3), ground_points(c, 6.0)]
    fit = fit_box(pts, c[:2] + [0.7, -0.4], 4.0, yaw_hint=yaw + 0.3)
    assert abs(float(geometry.wrap_angle(fit.yaw - yaw))) < np.deg2rad(2.0)
    np.testing.assert_allclose(fit.size, size, atol=0.15)
    np.testing.assert_allclose(fit.center[:2], c[:2], atol=0.1)
    assert abs(fit.center[2] - size[2] / 2) < 0.1  # stands on the ground
    assert fit.ground_z == pytest.approx(0.0, abs=0.05)


def test_ground_points_are_excluded():
    c, size = np.array([5.0, 5.0, 0.0]), (4.0, 2.0, 1.6)
    car = box_points(c, size, 0.2, seed=5)
    ground = ground_points(c, 8.0, n=3000)
    fit = fit_box(np.r_[car, ground], c[:2], 6.0, yaw_hint=0.2)
    assert fit.n_points <= len(car)  # no ground point counted
    assert fit.size[0] < 4.3 and fit.size[1] < 2.3  # a footprint with the ground in would be ~12 m wide
    with_ground = fit_box(np.r_[car, ground], c[:2], 6.0, ground=-1.0)  # ground said to be far below
    assert with_ground.size[0] > 8.0


def test_heading_follows_the_hint():
    c, size = np.array([0.0, 10.0, 0.0]), (4.5, 1.8, 1.5)
    pts = box_points(c, size, 0.5, seed=7)
    a = fit_box(pts, c[:2], 4.0, yaw_hint=0.5)
    b = fit_box(pts, c[:2], 4.0, yaw_hint=0.5 + np.pi)
    assert abs(float(geometry.wrap_angle(b.yaw - a.yaw - np.pi))) < 1e-6


def test_empty_radius_is_refused():
    pts = ground_points((0.0, 0.0), 3.0)
    with pytest.raises(FitError, match="no points within 2 m"):
        fit_box(pts, (30.0, 30.0), 2.0)
    with pytest.raises(FitError, match="above the ground"):
        fit_box(pts, (0.0, 0.0), 2.0)  # only ground
    with pytest.raises(FitError, match="positive"):
        fit_box(pts, (0.0, 0.0), 0.0)


def test_radar_detections_without_ground():
    """Radar (z = 0 for a 2-D sensor): no ground cut, the default height, the spread of the returns."""
    rng = np.random.default_rng(2)
    local = np.c_[rng.uniform(-2.2, 2.2, 40), rng.uniform(-0.9, 0.9, 40), np.zeros(40)]
    pts = local @ geometry.rot_z(1.0).T + [20.0, 3.0, 0.0]
    fit = fit_box(pts, (20.0, 3.0), 4.0, ground=None, yaw_hint=1.0, default_height=1.6)
    assert abs(float(geometry.wrap_angle(fit.yaw - 1.0))) < np.deg2rad(6)
    assert fit.size[2] == pytest.approx(1.6) and fit.center[2] == pytest.approx(0.8)
    assert 3.6 < fit.size[0] < 4.5


def test_a_neighbour_inside_the_radius_is_not_part_of_the_box():
    """A parked car 1.5 m behind and a pole 1 m beside: only the points joined to the one nearest the
    click make the box."""
    c, size = np.array([10.0, 2.0, 0.0]), (4.5, 1.9, 1.5)
    car = box_points(c, size, 0.0, seed=11)
    behind = box_points(c + [-6.0, 0.0, 0.0], size, 0.0, seed=12)
    rng = np.random.default_rng(4)
    pole = np.c_[np.full(50, 10.0), np.full(50, 2.0 + 0.95 + 1.0), rng.uniform(0.3, 3.0, 50)]
    pts = np.r_[car, behind, pole, ground_points(c, 9.0)]
    fit = fit_box(pts, c[:2], 6.0)
    np.testing.assert_allclose(fit.size[:2], size[:2], atol=0.15)
    assert fit.size[2] < 1.7  # the pole's top is not the car's
    joined = fit_box(pts, c[:2], 6.0, gap_m=None)
    assert joined.size[0] > 7.5  # the car and the part of the one behind within 6 m


@pytest.mark.parametrize("yaw", [0.0, 0.3, -0.7])
def test_l_shaped_view_of_two_faces(yaw):
    """A LiDAR sees a car's front and one side only: an L, whose convex hull is a triangle; the heading
    must still be the car's (a minimum-area rectangle may lie along the triangle's long edge)."""
    rng = np.random.default_rng(9)
    l, w = 5.0, 2.0
    side = np.c_[rng.uniform(-l / 2, l / 2, 600), np.full(600, -w / 2), rng.uniform(0.3, 1.6, 600)]
    front = np.c_[np.full(250, l / 2), rng.uniform(-w / 2, w / 2, 250), rng.uniform(0.3, 1.6, 250)]
    local = np.r_[side, front] + rng.normal(0, 0.02, (850, 3))
    pts = local @ geometry.rot_z(yaw).T + [15.0, 6.0, 0.0]
    fit = fit_box(np.r_[pts, ground_points((15.0, 6.0), 6.0)], (15.0, 6.0), 4.5, yaw_hint=yaw)
    assert abs(float(geometry.wrap_angle(fit.yaw - yaw))) < np.deg2rad(2.0)
    np.testing.assert_allclose(fit.size[:2], [l, w], atol=0.15)


def test_one_face_seen_grows_to_the_prior_away_from_the_sensor():
    """Only the near side of a car at y = -6 m is hit: the box keeps that face and grows its width to
    the prior away from the ego at the origin."""
    rng = np.random.default_rng(10)
    side = np.c_[rng.uniform(7.0, 12.0, 800), np.full(800, -5.6), rng.uniform(0.3, 1.8, 800)]
    pts = np.r_[side + rng.normal(0, 0.01, side.shape), ground_points((9.5, -6.6), 6.0)]
    bare = fit_box(pts, (9.5, -6.3), 4.0)
    assert bare.size[1] < 0.3
    fit = fit_box(pts, (9.5, -6.3), 4.0, prior_size=(4.5, 2.0, 1.6))
    assert fit.size[1] == pytest.approx(2.0) and fit.size[0] == pytest.approx(5.0, abs=0.1)
    assert fit.center[1] == pytest.approx(-6.6, abs=0.05)  # grown away from the ego, the seen face kept
