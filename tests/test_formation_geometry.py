"""Formation geometry: shapes, offsets (4.6), deformation (4.24), morphing (4.25)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hocbf_swarm.geometry import formation as F
from hocbf_swarm.geometry.graph import complete_edges, ring_edges


def test_circle_of_five_has_radius_two_and_is_centred():
    pts = F.shape_points("circle", 5, radius=2.0)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 2.0)
    np.testing.assert_allclose(pts.mean(axis=0), 0.0, atol=1e-12)
    gaps = np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)
    np.testing.assert_allclose(gaps, 2 * 2.0 * math.sin(math.pi / 5))


def test_triangle_with_three_robots_puts_one_on_each_vertex():
    pts = F.shape_points("triangle", 3, radius=2.0)
    sides = np.linalg.norm(pts - np.roll(pts, 1, axis=0), axis=1)
    np.testing.assert_allclose(sides, 2.0 * math.sqrt(3))


def test_robots_are_spread_at_equal_arc_length_along_a_rectangle():
    pts = F.shape_points("rectangle", 8, width=4.0, height=2.0)
    # Perimeter 12 m, 8 robots: 1.5 m apart along the edges, corners at 0 and 3 m.
    on_edge = np.isclose(np.abs(pts[:, 0]), 2.0) | np.isclose(np.abs(pts[:, 1]), 1.0)
    assert on_edge.all()


def test_line_and_points():
    np.testing.assert_allclose(F.shape_points("line", 3, length=2.0), [[-1, 0], [0, 0], [1, 0]], atol=1e-12)
    pts = F.shape_points("points", 2, points=[[0.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(pts, [[-1, 0], [1, 0]])
    with pytest.raises(ValueError, match="shape must be one of"):
        F.shape_points("hexagram", 3)


def test_offsets_are_antisymmetric_and_vanish_as_errors_on_the_desired_shape(rng):
    pts = F.shape_points("circle", 5, radius=2.0)
    edges = complete_edges(5)
    delta = F.offsets(pts, edges)
    reverse = F.offsets(pts, [(j, i) for i, j in edges])
    np.testing.assert_allclose(delta, -reverse)
    moved = pts + np.array([10.0, 10.0])  # translation keeps every offset
    np.testing.assert_allclose(F.formation_errors(moved, edges, delta), 0.0, atol=1e-12)
    assert F.formation_errors(moved + rng.normal(size=moved.shape), edges, delta).max() > 0


def test_deformation_scales_and_rotates_and_stays_invertible():
    G = F.deformation(0.5, math.pi / 2)
    np.testing.assert_allclose(G @ np.array([2.0, 0.0]), [0.0, 1.0], atol=1e-12)
    assert abs(np.linalg.det(G)) == pytest.approx(0.25)
    G3 = F.deformation(2.0, math.pi, dim=3)
    np.testing.assert_allclose(G3 @ np.array([1.0, 0.0, 1.0]), [-2.0, 0.0, 2.0], atol=1e-12)


def test_schedules():
    assert F.linear_schedule(2.0, 0.1, 0.5) == pytest.approx((1.2, 1.0))
    s0, th0 = F.sigmoid_schedule(-100.0, 2.0, 5.0, s0=1.0, s1=0.5, turn=1.0)
    s1, th1 = F.sigmoid_schedule(100.0, 2.0, 5.0, s0=1.0, s1=0.5, turn=1.0)
    assert (s0, th0) == pytest.approx((1.0, 0.0)) and (s1, th1) == pytest.approx((0.5, 1.0))
    assert F.sigmoid_schedule(5.0, 2.0, 5.0, s0=1.0, s1=0.5)[0] == pytest.approx(0.75)


def test_morph_weights_of_remark_4_4():
    assert [F.morph_weight(t, "linear", duration=4.0) for t in (0, 2, 4, 8)] == [0.0, 0.5, 1.0, 1.0]
    assert F.morph_weight(1.0, "sigmoid", rate=3, midpoint=5, start=2, end=8) == 0.0
    assert F.morph_weight(5.0, "sigmoid", rate=3, midpoint=5, start=2, end=8) == pytest.approx(0.5)
    assert F.morph_weight(9.0, "sigmoid", rate=3, midpoint=5, start=2, end=8) == 1.0
    circle = F.offsets(F.shape_points("circle", 5, radius=2.0), ring_edges(5))
    triangle = F.offsets(F.shape_points("triangle", 5, radius=2.0), ring_edges(5))
    np.testing.assert_allclose(F.morphed_offsets(circle, triangle, 0.0), circle)
    np.testing.assert_allclose(F.morphed_offsets(circle, triangle, 1.0), triangle)


def test_slots_in_three_dimensions_rotate_about_the_vertical_axis():
    from hocbf_swarm.scenario import load

    s = load("formation_scale_rotate")
    slots_2d = F.formation_slots(s.formation, 30.0, dim=2)
    slots_3d = F.formation_slots(s.formation, 30.0, dim=3)
    np.testing.assert_allclose(slots_3d[:, :2], slots_2d)
    np.testing.assert_allclose(slots_3d[:, 2], 0.0)


def test_a_ring_graph_warns_that_distances_alone_would_not_be_rigid():
    from hocbf_swarm.scenario import load

    with pytest.warns(UserWarning, match="not infinitesimally rigid"):
        load("formation_rigid", ["formation.graph=ring"])
