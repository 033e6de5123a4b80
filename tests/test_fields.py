"""Potential fields: force == -grad potential, hand-computed values, finiteness, batched == loop.

Finite differences are central, step 1e-5 m, compared with a relative tolerance of 1e-5 (plus an
absolute 1e-7 for nearly vanishing forces): the analytic gradients agree to ~1e-9 in practice, so the
tolerance only absorbs the O(step^2) truncation and rounding. The grid field is exact in its own sense:
its force is minus the central difference of its potential with a step of one grid cell.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_env.config import ObstacleSpec, ScenarioConfig
from swarm_env.fields import Domain, field_params, hpf, make_field, navigation
from swarm_env.fields.escape import EscapeParams, EscapeState, escape_force
from swarm_env.fields.swarm import agent_repulsion_force, agent_repulsion_potential
from swarm_env.geometry import Obstacles, signed_distance
from swarm_env.stall import DistanceWindow, stall_steps, stalled

FD_STEP = 1e-5
RTOL = 1e-5
ATOL = 1e-7

MIXED_2D = (
    ObstacleSpec("circle", center=(5.0, 5.0), radius=1.5),
    ObstacleSpec("box", center=(12.0, 8.0), half_extents=(2.0, 1.0), angle=0.4),
    ObstacleSpec("polygon", vertices=((4.0, 12.0), (7.0, 12.0), (5.5, 15.0))),
)
SPHERES_2D = (
    ObstacleSpec("circle", center=(7.0, 10.0), radius=2.0),
    ObstacleSpec("circle", center=(13.0, 12.0), radius=3.0),
)
SPHERES_3D = (
    ObstacleSpec("sphere", center=(7.0, 10.0, 10.0), radius=2.0),
    ObstacleSpec("sphere", center=(13.0, 12.0, 9.0), radius=3.0),
)
MIXED_3D = (*SPHERES_3D, ObstacleSpec("box", center=(10.0, 4.0, 10.0), half_extents=(2.0, 1.0, 1.5), angle=0.4))
SEED002_WS2 = {"workspace_center": [10.0, 10.0], "workspace_radius": 10.0}
SEED002_WS3 = {"workspace_center": [10.0, 10.0, 10.0], "workspace_radius": 10.0}

# (name, params, obstacles, dim): every field in 2-D, and in 3-D where it is defined (all of them).
CASES = [
    ("tapf", {}, MIXED_2D, 2),
    ("tapf", {"att_cap": 2.0}, MIXED_2D, 2),
    ("conic", {}, MIXED_2D, 2),
    ("pa_apf", {}, MIXED_2D, 2),
    ("hpf", {}, MIXED_2D, 2),
    ("hpf", {"obstacle_points": "boundary", "n_boundary": 16}, MIXED_2D, 2),
    ("hpf", {"gamma": 2.0, "gamma_obs": 1.0, "size_weighting": False}, MIXED_2D, 2),
    ("navigation", {"k": 1, "transform": "none", **SEED002_WS2}, SPHERES_2D, 2),
    ("navigation", {"k": 2, **SEED002_WS2}, SPHERES_2D, 2),
    ("navigation", {"k": 3, "gain": 50.0, **SEED002_WS2}, SPHERES_2D, 2),
    ("tapf", {}, MIXED_3D, 3),
    ("conic", {"d_star": 3.0}, MIXED_3D, 3),
    ("pa_apf", {"big_d": 0.5}, MIXED_3D, 3),
    ("hpf", {}, MIXED_3D, 3),
    ("hpf", {"obstacle_points": "boundary", "gamma": 1.5}, MIXED_3D, 3),
    ("hpf", {"kernel": "log"}, MIXED_3D, 3),
    ("navigation", {"k": 2, **SEED002_WS3}, SPHERES_3D, 3),
]
# The grid field is checked against its own discretisation below; here only for finiteness and batching.
ALL_CASES = [*CASES, ("grid", {"resolution": 0.25}, MIXED_2D, 2), ("grid", {"resolution": 0.5}, MIXED_3D, 3)]


def scenario(obstacles, dim: int = 2) -> ScenarioConfig:
    return ScenarioConfig(
        dim=dim,
        domain_low=(0.0,) * dim,
        domain_high=(20.0,) * dim,
        starts=((1.0,) * dim,),
        goals=((18.0,) * dim,),
        obstacles=obstacles,
    )


def fd_force(fld, q, goal, step: float = FD_STEP):
    """-grad U by central differences ``(P, dim)``."""
    out = np.zeros_like(q)
    for a in range(q.shape[-1]):
        e = np.zeros(q.shape[-1])
        e[a] = step
        out[..., a] = -(fld.potential(q + e, goal) - fld.potential(q - e, goal)) / (2 * step)
    return out


def free_points(rng, obstacles: Obstacles, dim: int, n: int, clearance: float = 0.3, ball=None):
    """``n`` random points at least ``clearance`` from every obstacle (and inside ``ball`` if given)."""
    q = rng.uniform(0.0, 20.0, (40 * n, dim))
    ok = np.ones(len(q), bool)
    if obstacles.count:
        ok &= signed_distance(q, obstacles).min(axis=-1) > clearance
    if ball is not None:
        centre, radius = ball
        ok &= np.linalg.norm(q - np.asarray(centre), axis=-1) < radius - clearance
    return q[ok][:n]


@pytest.mark.parametrize(("name", "params", "specs", "dim"), CASES)
def test_force_is_minus_gradient(name, params, specs, dim):
    rng = np.random.default_rng(2024)
    cfg = scenario(specs, dim)
    obstacles = cfg.obstacle_arrays()
    fld = make_field(name, params, obstacles, cfg.domain)
    ball = ((10.0,) * dim, 10.0) if name == "navigation" else None
    q = free_points(rng, obstacles, dim, 300, ball=ball)
    goal_point = np.full(dim, 14.0 if name == "navigation" else 17.0)
    q = q[np.linalg.norm(q - goal_point, axis=-1) > 0.3]
    goal = np.broadcast_to(goal_point, q.shape)
    assert len(q) > 100
    f = fld.force(q, goal)
    g = fd_force(fld, q, goal)
    assert np.all(np.isfinite(f))
    err = np.linalg.norm(f - g, axis=-1)
    assert np.all(err <= RTOL * np.linalg.norm(g, axis=-1) + ATOL), f"max error {err.max():.3g}"


@pytest.mark.parametrize(("name", "params", "specs", "dim"), ALL_CASES)
def test_forces_finite_at_singularities(name, params, specs, dim):
    """At the goal, on obstacle surfaces, at centres and corners, inside obstacles: finite, never NaN."""
    cfg = scenario(specs, dim)
    obstacles = cfg.obstacle_arrays()
    fld = make_field(name, params, obstacles, cfg.domain)
    goal_point = np.full(dim, 14.0)
    pts = [goal_point, goal_point + 1e-9]
    pts += [np.asarray(s.center) for s in specs if s.kind != "polygon"]
    for s in specs:
        if s.kind in ("circle", "sphere"):
            e = np.zeros(dim)
            e[0] = s.radius
            pts += [np.asarray(s.center) + e, np.asarray(s.center) + 0.999 * e, np.asarray(s.center) + 1.001 * e]
        if s.kind == "polygon":
            pts += [np.asarray(v) for v in s.vertices]
    # The HPF obstacle points themselves (box corners), and the workspace boundary and beyond.
    hp, _ = hpf.obstacle_points(obstacles, hpf.Params(obstacle_points="corners"))
    pts += list(hp)
    e = np.zeros(dim)
    e[1] = 10.0
    pts += [np.full(dim, 10.0) + e, np.full(dim, 10.0) + 1.2 * e, np.zeros(dim)]
    q = np.asarray(pts, float)
    goal = np.broadcast_to(goal_point, q.shape)
    assert np.all(np.isfinite(fld.force(q, goal)))
    assert np.all(np.isfinite(fld.potential(q, goal)))
    assert np.all(np.isfinite(fld.repulsive_force(q, goal)))


@pytest.mark.parametrize(("name", "params", "specs", "dim"), ALL_CASES)
def test_batched_layouts_equal_loop(name, params, specs, dim):
    """B worlds with their own layouts and per-agent goals, in one call == one point at a time."""
    rng = np.random.default_rng(7)
    cfg = scenario(specs, dim)
    B, P = 3, 5
    layouts, qs, goals = [], [], []
    for w in range(B):
        shift = np.zeros(dim)
        shift[:2] = rng.uniform(-0.5, 0.5, 2)
        moved = tuple(
            ObstacleSpec(
                s.kind,
                center=tuple(np.asarray(s.center) + shift) if s.center else (),
                radius=s.radius * (1.0 + 0.1 * w),
                half_extents=s.half_extents,
                angle=s.angle + 0.1 * w,
                vertices=tuple(tuple(np.asarray(v) + shift[:2]) for v in s.vertices),
            )
            for s in specs
        )
        lay = scenario(moved, dim).obstacle_arrays()
        layouts.append(lay)
        ball = ((10.0,) * dim, 10.0) if name == "navigation" else None
        qs.append(free_points(rng, lay, dim, P, ball=ball))
        goals.append(rng.uniform(12.0, 15.0, (P, dim)))
    q, goal = np.stack(qs), np.stack(goals)
    fld = make_field(name, params, Obstacles.stack(layouts), cfg.domain)
    batched_f, batched_u = fld.force(q, goal), fld.potential(q, goal)
    for w in range(B):
        single = make_field(name, params, layouts[w], cfg.domain)
        for p in range(P):
            np.testing.assert_allclose(batched_f[w, p], single.force(q[w, p][None], goal[w, p][None])[0], rtol=1e-12)
            np.testing.assert_allclose(batched_u[w, p], single.potential(q[w, p][None], goal[w, p][None])[0])


# -- hand-computed values ----------------------------------------------------------------------------------
def unit_circle() -> Obstacles:
    return scenario((ObstacleSpec("circle", center=(0.0, 0.0), radius=1.0),)).obstacle_arrays()


def domain2(low: float = -10.0, high: float = 10.0) -> Domain:
    return Domain(np.array([low, low]), np.array([high, high]))


def test_tapf_hand_values():
    # Unit circle at the origin, q = (1.5, 0), goal (3, 0), K_att = 0.5, K_rep = 1, d0 = 1.
    # d_i = 0.5: U_rep = 1/2 (1/0.5 - 1)^2 = 0.5, F_rep = (1/0.5 - 1) / 0.5^2 * (1, 0) = (4, 0).
    # d = 1.5: U_att = 1/2 0.5 1.5^2 = 0.5625, F_att = -0.5 (1.5 - 3, 0) = (0.75, 0).
    fld = make_field("tapf", {}, unit_circle(), domain2())
    q, g = np.array([[1.5, 0.0]]), np.array([[3.0, 0.0]])
    np.testing.assert_allclose(fld.potential(q, g), [1.0625])
    np.testing.assert_allclose(fld.force(q, g), [[4.75, 0.0]])
    np.testing.assert_allclose(fld.repulsive_force(q, g), [[4.0, 0.0]])


def test_conic_hand_values():
    # xi = 0.5, d* = 2, no obstacles. d = 4 > d*: U = d* xi d - 1/2 xi d*^2 = 4 - 1 = 3, |F| = d* xi = 1.
    # d = 1 <= d*: U = 1/2 xi d^2 = 0.25, F = -xi (q - goal).
    fld = make_field("conic", {"xi": 0.5, "d_star": 2.0}, Obstacles.empty(2), domain2())
    q, g = np.array([[4.0, 0.0], [0.0, 1.0]]), np.zeros((2, 2))
    np.testing.assert_allclose(fld.potential(q, g), [3.0, 0.25])
    np.testing.assert_allclose(fld.force(q, g), [[-1.0, 0.0], [0.0, -0.5]])


def test_pa_apf_hand_values():
    # zeta = 0.5, D = 1, d = 1: U = 1/2 0.5 [1 + 1 - 1/4] = 0.4375; |F| = zeta [d + 1/(D + d)^3] = 0.5625.
    # At the goal U = 0 and the pull just outside it tends to zeta / D^3 = 0.5 (not 0, unlike T-APF).
    fld = make_field("pa_apf", {"zeta": 0.5, "big_d": 1.0}, Obstacles.empty(2), domain2())
    q, g = np.array([[0.0, 1.0], [0.0, 0.0], [1e-4, 0.0]]), np.zeros((3, 2))
    np.testing.assert_allclose(fld.potential(q, g)[:2], [0.4375, 0.0])
    f = fld.force(q, g)
    np.testing.assert_allclose(f[0], [0.0, -0.5625])
    np.testing.assert_allclose(np.linalg.norm(f[2]), 0.5 * (1e-4 + 1.0 / (1.0 + 1e-4) ** 3), rtol=1e-12)


def test_hpf_hand_values_2d():
    # Goal at the origin, q = (1, 1), gamma = 2, k_att = 1: r^2 = 1 + 2 = 3, U = log(alpha 3),
    # F = -(2 dx, 2 gamma dy) / r^2 = -(2/3, 4/3).  A circle of radius 0.5 at (3, 1) is its centre point
    # with weight k_rep * radius = 0.5; with gamma_obs = 1 its offset is (-2, 0), r^2 = 4, so it adds
    # -0.5 log(4) to U and 0.5 * (2 (-2), 0) / 4 = (-0.5, 0) to F.
    obstacles = scenario((ObstacleSpec("circle", center=(3.0, 1.0), radius=0.5),)).obstacle_arrays()
    p = {"k_att": 1.0, "k_rep": 1.0, "gamma": 2.0, "gamma_obs": 1.0, "alpha": 2.0}
    fld = make_field("hpf", p, obstacles, domain2())
    q, g = np.array([[1.0, 1.0]]), np.zeros((1, 2))
    np.testing.assert_allclose(fld.potential(q, g), [math.log(2.0 * 3.0) - 0.5 * math.log(2.0 * 4.0)])
    np.testing.assert_allclose(fld.force(q, g), [[-2 / 3 - 0.5, -4 / 3]])
    np.testing.assert_allclose(fld.repulsive_force(q, g), [[-0.5, 0.0]])


def test_hpf_hand_values_3d_newton():
    # 3-D default kernel -1/r: goal at the origin, q = (0, 0, 2), k_att = 1: U = -1/2, F = -q/r^3 = (0, 0, -1/4).
    fld = make_field("hpf", {"k_att": 1.0}, Obstacles.empty(3), Domain(np.zeros(3) - 5, np.zeros(3) + 5))
    q, g = np.array([[0.0, 0.0, 2.0]]), np.zeros((1, 3))
    np.testing.assert_allclose(fld.potential(q, g), [-0.5])
    np.testing.assert_allclose(fld.force(q, g), [[0.0, 0.0, -0.25]])


def test_hpf_obstacle_points_corners_and_boundary():
    # A 4 x 2 box: corners mode gives its 4 corners with weight k_rep * |half| / 4 each.
    box = scenario((ObstacleSpec("box", center=(10.0, 10.0), half_extents=(2.0, 1.0)),)).obstacle_arrays()
    pts, w = hpf.obstacle_points(box, hpf.Params(k_rep=1.0))
    assert sorted(map(tuple, pts.tolist())) == [(8.0, 9.0), (8.0, 11.0), (12.0, 9.0), (12.0, 11.0)]
    np.testing.assert_allclose(w, np.full(4, math.sqrt(5.0) / 4))
    # Boundary mode: 12 points evenly spaced on the perimeter 12 (one per metre), all on the boundary.
    pts, w = hpf.obstacle_points(box, hpf.Params(obstacle_points="boundary", n_boundary=12))
    assert pts.shape == (12, 2)
    np.testing.assert_allclose(signed_distance(pts, box)[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(w.sum(), math.sqrt(5.0))
    gaps = np.linalg.norm(np.diff(np.concatenate([pts, pts[:1]]), axis=0), axis=-1)
    np.testing.assert_allclose(gaps[gaps > 0.99], 1.0)  # straight stretches one metre apart
    # Far away both representations repel like one charge of the same total weight (2-D log kernel).
    q, g = np.array([[30.0, 25.0]]), np.array([[40.0, 40.0]])
    corners = make_field("hpf", {}, box, domain2(0, 20)).repulsive_force(q, g)
    boundary = make_field("hpf", {"obstacle_points": "boundary"}, box, domain2(0, 20)).repulsive_force(q, g)
    np.testing.assert_allclose(corners, boundary, rtol=5e-3)


def test_navigation_hand_values():
    # Workspace radius 2 at the origin, no obstacles, goal at the origin, q = (1, 0), k = 2:
    # d^2 = 1, beta = 4 - 1 = 3, s = d^4 + beta = 4, phi = 1 / 4^(1/2) = 0.5.
    # grad s = 2k d^(2k-2) (q - g) + grad beta = (4, 0) + (-2, 0) = (2, 0);
    # grad phi = 2 (q - g) s^(-1/2) - (1/2) d^2 s^(-3/2) grad s = (1, 0) - (1/2)(1/8)(2, 0) = (0.875, 0),
    # which is d/dx [x^2 (x^4 - x^2 + 4)^(-1/2)] at x = 1. transform "none": U = gain phi, F = -gain grad phi;
    # "log": U = -gain log(1 - phi) = gain log 2, F = -gain grad phi / (1 - phi) = -(1.75, 0) gain.
    ws = {"workspace_center": [0.0, 0.0], "workspace_radius": 2.0, "k": 2}
    q, g = np.array([[1.0, 0.0]]), np.zeros((1, 2))
    empty = Obstacles.empty(2)
    plain = make_field("navigation", {**ws, "gain": 3.0, "transform": "none"}, empty, domain2())
    np.testing.assert_allclose(plain.potential(q, g), [1.5])
    np.testing.assert_allclose(plain.force(q, g), [[-3 * 0.875, 0.0]])
    shaped = make_field("navigation", {**ws, "gain": 3.0}, empty, domain2())
    np.testing.assert_allclose(shaped.potential(q, g), [3 * math.log(2.0)])
    np.testing.assert_allclose(shaped.force(q, g), [[-3 * 1.75, 0.0]])
    # Automatic gain: k_att beta(goal)^(1/k) / 2 = 0.5 * 4^(1/2) / 2 = 0.5.
    auto = make_field("navigation", ws, empty, domain2())
    np.testing.assert_allclose(auto.force(q, g), [[-0.5 * 1.75, 0.0]])
    # k = 1 has phi = x^2 / 4 here: grad = x / 2.
    k1 = make_field("navigation", {**ws, "k": 1, "gain": 1.0, "transform": "none"}, empty, domain2())
    np.testing.assert_allclose(k1.force(q, g), [[-0.5, 0.0]])


def test_navigation_near_goal_matches_tapf_pull():
    # With the automatic gain U ~ 1/2 k_att d^2 near the goal, whatever the layout.
    obstacles = scenario(SPHERES_2D).obstacle_arrays()
    fld = make_field("navigation", {"k": 2, **SEED002_WS2}, obstacles, domain2(0, 20))
    g = np.array([[7.0, 18.0]])
    q = g + np.array([[1e-3, 0.0]])
    np.testing.assert_allclose(fld.force(q, g), -0.5 * (q - g), rtol=1e-2, atol=1e-7)


def test_navigation_rejects_non_spheres():
    cfg = scenario(MIXED_2D)
    with pytest.raises(ValueError, match="spheres only.*box obstacle.*centred at \\(12.0, 8.0\\)"):
        make_field("navigation", SEED002_WS2, cfg.obstacle_arrays(), cfg.domain)
    poly = scenario((MIXED_2D[2],)).obstacle_arrays()
    with pytest.raises(ValueError, match="spheres only.*polygon"):
        navigation.force(np.ones((1, 2)), np.ones((1, 2)), poly, navigation.Params(**SEED002_WS2))


def test_navigation_workspace_from_domain():
    # No workspace given: the sphere through the domain's corners, grown by 5 %.
    fld = make_field("navigation", {}, Obstacles.empty(2), domain2(0, 20))
    assert fld.params.workspace_center == (10.0, 10.0)
    assert fld.params.workspace_radius == pytest.approx(10 * math.sqrt(2) * 1.05)


def test_grid_force_is_central_difference_of_its_potential():
    # Bilinear interpolation of np.gradient equals the central difference of the bilinear potential with
    # a step of one cell (both are (1 - t) (U[i+1] - U[i-1]) / 2h + t (U[i+2] - U[i]) / 2h), exactly.
    rng = np.random.default_rng(3)
    cfg = scenario(MIXED_2D)
    obstacles = cfg.obstacle_arrays()
    h = 0.1
    fld = make_field("grid", {"resolution": h}, obstacles, cfg.domain)
    q = free_points(rng, obstacles, 2, 300, clearance=0.2)
    q = q[np.all((q > 2 * h) & (q < 20 - 2 * h), axis=-1)]
    goal = np.broadcast_to([17.0, 17.0], q.shape)
    f, g = fld.force(q, goal), fd_force(fld, q, goal, step=h)
    np.testing.assert_allclose(f, g, rtol=1e-9, atol=1e-9)


def test_grid_converges_to_khatib_field():
    # The grid repulsion approximates tapf's exact one, better on finer grids (0.4 to 1 m from obstacles).
    rng = np.random.default_rng(4)
    cfg = scenario(MIXED_2D)
    obstacles = cfg.obstacle_arrays()
    q = rng.uniform(0.0, 20.0, (20000, 2))
    sd = signed_distance(q, obstacles).min(axis=-1)
    q = q[(sd > 0.4) & (sd < 1.0)][:300]
    goal = np.broadcast_to([17.0, 17.0], q.shape)
    exact = make_field("tapf", {}, obstacles, cfg.domain).repulsive_force(q, goal)
    rms = []
    for h in (0.2, 0.1, 0.05):
        approx = make_field("grid", {"resolution": h}, obstacles, cfg.domain).repulsive_force(q, goal)
        rms.append(np.sqrt(np.mean(np.sum((approx - exact) ** 2, axis=-1))))
    # At least first order: halving the cell at least nearly halves the RMS error (measured: 12.9, 1.9, 0.68).
    assert rms[1] < 0.6 * rms[0] and rms[2] < 0.6 * rms[1]
    assert rms[2] < 0.1 * np.max(np.linalg.norm(exact, axis=-1))


def test_grid_hand_values():
    # Box x in [-1, 1], y in [-9, 9], resolution 0.5 on [-10, 10]^2. The node x = 2, y = 0 is 2 cells from
    # the nearest occupied node (x = 1, on the surface): D = 2 * 0.5 - 0.25 = 0.75, and with eta = 1,
    # Q* = 1: U_rep = 1/2 (1/0.75 - 1)^2 = 1/18. Beyond Q*, U_rep = 0 and the force is the attraction alone.
    box = Obstacles(
        np.zeros((0, 2)), np.zeros(0), np.zeros((1, 2)), np.array([[1.0, 9.0]]), np.eye(2)[None], np.zeros((0, 3, 2))
    )
    fld = make_field("grid", {"resolution": 0.5}, box, domain2())
    rep = fld.repulsive_potential_matrix()
    ix, iy = 24, 20  # x = -10 + 0.5 * 24 = 2, y = 0
    assert fld.axes[0][ix] == 2.0 and fld.axes[1][iy] == 0.0
    assert rep[ix, iy] == pytest.approx(1 / 18)
    q, g = np.array([[6.0, 3.0]]), np.array([[8.0, 4.0]])
    np.testing.assert_allclose(fld.force(q, g), [[1.0, 0.5]])  # -0.5 (q - g)
    np.testing.assert_allclose(fld.potential(q, g), [0.5 * 0.5 * 5.0])
    total = fld.total_matrix([8.0, 4.0])
    assert total[ix, iy] == pytest.approx(1 / 18 + 0.25 * (36 + 16))


def test_grid_batched_layouts_share_identical_grids():
    cfg = scenario(MIXED_2D)
    shared = cfg.obstacle_arrays().broadcast_to_worlds(16)
    fld = make_field("grid", {"resolution": 0.2}, shared, cfg.domain)
    assert fld.values.shape[0] == 1 and fld.world.tolist() == [0] * 16
    with pytest.raises(ValueError, match="points must be"):
        fld.force(np.ones((3, 2, 2)), np.ones((3, 2, 2)))


def test_grid_3d_is_central_difference():
    rng = np.random.default_rng(5)
    cfg = scenario(MIXED_3D, 3)
    obstacles = cfg.obstacle_arrays()
    h = 0.25
    fld = make_field("grid", {"resolution": h}, obstacles, cfg.domain)
    q = free_points(rng, obstacles, 3, 100, clearance=0.3)
    q = q[np.all((q > 2 * h) & (q < 20 - 2 * h), axis=-1)]
    goal = np.broadcast_to([17.0, 17.0, 17.0], q.shape)
    np.testing.assert_allclose(fld.force(q, goal), fd_force(fld, q, goal, step=h), rtol=1e-9, atol=1e-9)


def test_field_params_validation():
    with pytest.raises(ValueError, match="gamma must be > 0"):
        field_params("hpf", {"gamma": -1.0})
    with pytest.raises(ValueError, match="obstacle_points must be one of"):
        field_params("hpf", {"obstacle_points": "edges"})
    with pytest.raises(ValueError, match="k must be >= 1"):
        field_params("navigation", {"k": 0.5})
    with pytest.raises(ValueError, match="workspace_center and workspace_radius go together"):
        field_params("navigation", {"workspace_radius": 3.0})
    with pytest.raises(ValueError, match="resolution must be > 0"):
        field_params("grid", {"resolution": 0.0})
    with pytest.raises(ValueError, match="big_d must be > 0"):
        field_params("pa_apf", {"big_d": 0.0})
    with pytest.raises(ValueError, match="d_star must be > 0"):
        field_params("conic", {"d_star": -2.0})
    with pytest.raises(ValueError, match="unknown key"):
        field_params("grid", {"cell": 0.1})


# -- swarm terms ---------------------------------------------------------------------------------------------
def test_agent_repulsion_hand_value_and_gradient():
    # Two agents 0.5 apart, radius 0.1: gap 0.3; gain 0.5, influence 0.5:
    # |F| = gain (1/g - 1/influence) / g^2 = 0.5 (10/3 - 2) / 0.09 = 7.407..., pushing them apart.
    pos = np.array([[[0.0, 0.0], [0.5, 0.0]]])
    src = np.ones((1, 2), bool)
    f = agent_repulsion_force(pos, src, 0.5, 0.5, 0.1)
    np.testing.assert_allclose(f[0], [[-0.5 * (4 / 3) / 0.09, 0.0], [0.5 * (4 / 3) / 0.09, 0.0]])
    # Each agent's force is minus the gradient of its own potential (the others held fixed).
    rng = np.random.default_rng(9)
    pos = rng.uniform(0, 1.5, (2, 6, 3))
    src = rng.random((2, 6)) < 0.7
    f = agent_repulsion_force(pos, src, 0.5, 0.5, 0.1)
    for a in range(3):
        e = np.zeros(3)
        e[a] = FD_STEP
        for i in range(6):
            plus, minus = pos.copy(), pos.copy()
            plus[:, i] += e
            minus[:, i] -= e
            du = agent_repulsion_potential(plus, src, 0.5, 0.5, 0.1)
            du = du - agent_repulsion_potential(minus, src, 0.5, 0.5, 0.1)
            np.testing.assert_allclose(f[:, i, a], -du[:, i] / (2 * FD_STEP), rtol=1e-5, atol=1e-6)


class _Cfg:
    goal_tolerance, stall_speed, dt = 0.1, 0.02, 0.1


def test_escape_detects_oscillation_and_slides_round_the_obstacle_on_one_side():
    # An agent jittering +-0.25 m in front of a circle, goal straight behind it (seed 002 case D).
    window = 20
    state = EscapeState.zeros(1, 1, 2, window)
    goal = np.array([[[17.0, 10.0]]])
    circle = scenario((ObstacleSpec("circle", center=(10.0, 10.0), radius=2.0),)).obstacle_arrays()
    obstacles = circle.broadcast_to_worlds(1)
    moving = np.ones((1, 1), bool)
    params = EscapeParams(gain=1.5, duration=5)
    force = np.zeros((1, 1, 2))
    for t in range(window + 1):
        pos = np.array([[[7.6 + 0.25 * (-1) ** t, 10.0]]])
        # Not yet a full window: no push.
        assert not escape_force(state, pos, goal, force, moving, params, _Cfg, obstacles=obstacles).any()
        state.record(np.linalg.norm(goal - pos, axis=-1))
    # The distances `window` steps apart are equal: no progress, a stall.
    f = escape_force(state, pos, goal, force, moving, params, _Cfg, obstacles=obstacles)
    # Goal straight behind: the fixed counter-clockwise side, tangent to the circle, at the escape gain.
    np.testing.assert_allclose(f[0, 0], [0.0, 1.5], atol=1e-12)
    # Later, at a point up the circle, the push stays on the same side and tangent to the surface, even
    # below the symmetry line, where the goal's projection on the tangent points the other way.
    turn = f[0, 0] @ np.array([0.0, -1.0])  # against the normal (-1, 0) turned counter-clockwise
    for angle in (0.6, -0.3):
        pos2 = np.array([[[10.0 - 2.5 * math.cos(angle), 10.0 + 2.5 * math.sin(angle)]]])
        f2 = escape_force(state, pos2, goal, force, moving, params, _Cfg, obstacles=obstacles)
        normal = (pos2 - 10.0)[0, 0] / np.linalg.norm((pos2 - 10.0)[0, 0])
        ccw = np.array([-normal[1], normal[0]])
        assert abs(f2[0, 0] @ normal) < 1e-9 and f2[0, 0] @ ccw == pytest.approx(turn)
    assert abs(turn) == pytest.approx(1.5)


def test_stall_test_is_progress_towards_the_goal():
    dt, speed, window, tol = 0.1, 0.02, 20, 0.1
    live = np.ones(3, bool)
    # 0.04 m/s along a face (distance unchanged) stalls; 0.04 m/s of progress does not; arrived never.
    then, now = np.array([5.0, 5.0, 5.0]), np.array([5.0, 5.0 - 0.04 * window * dt, 5.0])
    out = stalled(then, now, live & np.array([True, True, False]), speed, window, dt, tol)
    assert out.tolist() == [True, False, False]
    # Within the goal tolerance nobody stalls.
    assert not stalled(np.array([0.05]), np.array([0.05]), np.ones(1, bool), speed, window, dt, tol)[0]
    # The recorded form: a window of `window` steps, False before it is full.
    dist = np.full((30, 1), 5.0)
    steps = stall_steps(dist, np.zeros((30, 1), bool), dt, speed, window, tol)
    assert not steps[:window].any() and steps[window:].all()
    w = DistanceWindow.zeros(window, (1,))
    for d in dist[:, 0]:
        w.push(np.array([d]))
    assert w.stalled(np.array([5.0]), np.ones(1, bool), speed, dt, tol)[0]


# -- plotting -----------------------------------------------------------------------------------------------
def test_plot_helpers_return_figures():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from swarm_env.plotting import field_on_grid, plot_field, plot_force, plot_potential, plot_trajectories
    from swarm_env.scenarios import get_scenario

    cfg = get_scenario("apf_vs_nf_b")
    x, y, u, f, inside = field_on_grid(cfg, field="navigation", field_params={"k": 2}, resolution=21)
    assert u.shape == (21, 21) and f.shape == (21, 21, 2) and inside.any() and not inside.all()
    figs = [
        plot_potential(cfg, resolution=20),
        plot_potential(cfg, field="hpf", kind="surface", resolution=15),
        plot_force(cfg, resolution=10),
        plot_field(cfg, resolution=20, quiver_resolution=8),
        plot_trajectories(cfg, [np.array([[8.0, 2.0], [8.0, 5.0]]), np.array([[9.0, 2.0], [9.5, 3.0], [9.0, 4.0]])]),
        plot_trajectories(cfg, np.zeros((4, 3, 2)) + 5.0, background=False),
    ]
    for fig in figs:
        assert isinstance(fig, matplotlib.figure.Figure)
        plt.close(fig)
    with pytest.raises(ValueError, match="trajectory 0 must be"):
        plot_trajectories(cfg, [np.zeros((4, 3))])
    with pytest.raises(ValueError, match="kind must be"):
        plot_potential(cfg, kind="mesh")


def test_hpf_chunked_sums_equal_one_pass(monkeypatch):
    # Many points are summed over the obstacle points in chunks; the result must not depend on it.
    rng = np.random.default_rng(11)
    cfg = scenario(MIXED_2D)
    fld = make_field("hpf", {"obstacle_points": "boundary", "n_boundary": 40}, cfg.obstacle_arrays(), cfg.domain)
    q = rng.uniform(0, 20, (30000, 2))
    goal = np.broadcast_to([17.0, 17.0], q.shape)
    chunked_f, chunked_u = fld.force(q, goal), fld.potential(q, goal)
    monkeypatch.setattr(hpf, "_CHUNK_ELEMENTS", 1 << 40)
    # Equal to rounding: the chunks sum in another order, and how far that moves a sum depends on the CPU's
    # vector width (1e-13 held on one machine; another differed by 1.8e-12 on forces of order 0.1).
    np.testing.assert_allclose(chunked_f, fld.force(q, goal), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(chunked_u, fld.potential(q, goal), rtol=1e-10)


def test_hpf_goal_core_is_a_c1_quadratic_well():
    # goal_core c = 1, gamma = 1, k_att = 1, alpha = 1, goal at the origin. Inside the core the kernel is
    # log(c^2) + (r^2 - c^2) / c^2: at q = (0.5, 0), U = 0 + (0.25 - 1) = -0.75 and F = -2 q / c^2 = (-1, 0).
    # At the rim both pieces agree: U = log(1) = 0 and F = -2 q / r^2 = (-2, 0) at q = (1, 0).
    fld = make_field("hpf", {"k_att": 1.0, "goal_core": 1.0}, Obstacles.empty(2), domain2())
    q, g = np.array([[0.5, 0.0], [1.0, 0.0], [1.0 + 1e-9, 0.0]]), np.zeros((3, 2))
    np.testing.assert_allclose(fld.potential(q, g), [-0.75, 0.0, 2e-9], atol=1e-12)
    np.testing.assert_allclose(fld.force(q, g), [[-1.0, 0.0], [-2.0, 0.0], [-2.0, 0.0]], atol=1e-8)
    # With goal_core = 0 the slides' logarithm holds down to dist_floor.
    pure = make_field("hpf", {"k_att": 1.0, "goal_core": 0.0}, Obstacles.empty(2), domain2())
    np.testing.assert_allclose(pure.force(q[:1], g[:1]), [[-4.0, 0.0]])  # -2 q / r^2 = -(1, 0) / 0.25
