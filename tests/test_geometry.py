"""Geometry: closest points, signed distances and normals of every obstacle kind, against hand values,
a point-by-point loop, and finite differences of the signed distance."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env.config import ObstacleSpec, obstacles_from_specs
from swarm_env.geometry import Obstacles, closest_point, free_distance, outward_normal, signed_distance

SPECS_2D = (
    ObstacleSpec("circle", center=(0.0, 0.0), radius=1.0),
    ObstacleSpec("box", center=(4.0, 0.0), half_extents=(1.0, 0.5)),
    ObstacleSpec("box", center=(0.0, 4.0), half_extents=(1.0, 0.5), angle=np.pi / 4),
    ObstacleSpec("polygon", vertices=((6.0, 4.0), (8.0, 4.0), (7.0, 6.0))),
)


def test_circle_hand_values():
    obs = obstacles_from_specs(SPECS_2D[:1], 2)
    q = np.array([[3.0, 4.0], [0.5, 0.0]])
    cp, sd = closest_point(q, obs)
    # |(3,4)| = 5, so the closest point is (3,4)/5 and the distance 5 - 1 = 4.
    np.testing.assert_allclose(cp[0, 0], [0.6, 0.8])
    np.testing.assert_allclose(sd[:, 0], [4.0, -0.5])


def test_axis_aligned_box_hand_values():
    obs = obstacles_from_specs(SPECS_2D[1:2], 2)
    q = np.array([[6.0, 2.0], [4.2, 0.1], [4.0, 0.9]])
    cp, sd = closest_point(q, obs)
    # corner region: closest is the corner (5, 0.5), distance sqrt(1 + 1.5^2)
    np.testing.assert_allclose(cp[0, 0], [5.0, 0.5])
    np.testing.assert_allclose(sd[0, 0], np.hypot(1.0, 1.5))
    # inside, nearest face is the top one (depth 0.4 < 0.8): signed distance -0.4
    np.testing.assert_allclose(cp[1, 0], [4.2, 0.5])
    np.testing.assert_allclose(sd[1, 0], -0.4)
    # above the top face: straight down
    np.testing.assert_allclose(cp[2, 0], [4.0, 0.5])
    np.testing.assert_allclose(sd[2, 0], 0.4)


def test_rotated_box_equals_rotated_frame():
    obs = obstacles_from_specs(SPECS_2D[2:3], 2)
    # In the box frame (rotated 45 deg), the point at local (0, 1.5) lies 1.0 above the top face.
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    q = np.array([[0.0 - s * 1.5, 4.0 + c * 1.5]])
    _, sd = closest_point(q, obs)
    np.testing.assert_allclose(sd[0, 0], 1.0)


def test_polygon_inside_outside_and_winding():
    clockwise = ObstacleSpec("polygon", vertices=((7.0, 6.0), (8.0, 4.0), (6.0, 4.0)))
    obs = obstacles_from_specs((clockwise,), 2)
    q = np.array([[7.0, 4.5], [7.0, 3.0]])
    cp, sd = closest_point(q, obs)
    np.testing.assert_allclose(sd[:, 0], [-0.5, 1.0])
    np.testing.assert_allclose(cp[1, 0], [7.0, 4.0])


def test_polygon_must_be_convex():
    with pytest.raises(ValueError, match="convex"):
        ObstacleSpec("polygon", vertices=((0.0, 0.0), (2.0, 0.0), (1.0, 0.5), (2.0, 2.0), (0.0, 2.0)))


def _all_2d() -> Obstacles:
    return obstacles_from_specs(SPECS_2D, 2)


def test_vectorised_equals_point_by_point(rng):
    obs = _all_2d()
    q = rng.uniform(-3, 10, size=(200, 2))
    cp, sd = closest_point(q, obs)
    for p in range(0, 200, 7):
        cp1, sd1 = closest_point(q[p : p + 1], obs)
        np.testing.assert_array_equal(cp1[0], cp[p])
        np.testing.assert_array_equal(sd1[0], sd[p])


def test_batched_worlds_equal_single_worlds(rng):
    layouts = [
        obstacles_from_specs(
            (
                ObstacleSpec("circle", center=tuple(rng.uniform(-5, 5, 2)), radius=1.0),
                ObstacleSpec("box", center=tuple(rng.uniform(-5, 5, 2)), half_extents=(1.0, 0.3), angle=0.4),
            ),
            2,
        )
        for _ in range(3)
    ]
    batched = Obstacles.stack(layouts)
    q = rng.uniform(-6, 6, size=(3, 50, 2))
    cp, sd = closest_point(q, batched)
    for w in range(3):
        cpw, sdw = closest_point(q[w], layouts[w])
        np.testing.assert_array_equal(cp[w], cpw)
        np.testing.assert_array_equal(sd[w], sdw)


@pytest.mark.parametrize("dim", [2, 3])
def test_normal_is_gradient_of_signed_distance(rng, dim):
    if dim == 2:
        obs = _all_2d()
    else:
        obs = obstacles_from_specs(
            (
                ObstacleSpec("sphere", center=(0.0, 0.0, 0.0), radius=1.0),
                ObstacleSpec("box", center=(4.0, 0.0, 1.0), half_extents=(1.0, 0.5, 0.7), angle=0.3),
            ),
            3,
        )
    q = rng.uniform(-3, 9, size=(300, dim))
    cp, sd = closest_point(q, obs)
    n = outward_normal(q, cp, sd)
    h = 1e-6
    for axis in range(dim):
        e = np.zeros(dim)
        e[axis] = h
        grad = (signed_distance(q + e, obs) - signed_distance(q - e, obs)) / (2 * h)
        # away from the medial axis / corners, where sd is smooth
        ok = np.abs(sd) > 1e-3
        np.testing.assert_allclose(grad[ok], n[..., axis][ok], atol=1e-5)


def test_empty_obstacles():
    obs = Obstacles.empty(2)
    cp, sd = closest_point(np.zeros((3, 2)), obs)
    assert cp.shape == (3, 0, 2) and sd.shape == (3, 0)


def test_free_distance_stops_at_the_clearance_or_the_limit():
    # A wall x in [4, 5]: from the origin along +x the free distance with 0.5 m clearance is 3.5 m; along -x
    # the limit; from inside the clearance, 0; per-point limits are honoured.
    wall = obstacles_from_specs([ObstacleSpec("box", center=(4.5, 0.0), half_extents=(0.5, 5.0))], 2)
    origin = np.array([[0.0, 0.0], [0.0, 0.0], [3.8, 0.0], [0.0, 0.0]])
    direction = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    limit = np.array([10.0, 6.0, 10.0, 2.0])
    t = free_distance(origin, direction, limit, wall, clearance=0.5, steps=8)
    np.testing.assert_allclose(t, [3.5, 6.0, 0.0, 2.0], atol=1e-9)
