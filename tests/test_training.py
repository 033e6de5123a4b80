"""Training layer: geodesic maps, layout families, the SB3 VecEnv's semantics, the trained-policy wrapper,
and short runs of the training CLI (save, reload, same actions; --resume continues the step count)."""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan
from stable_baselines3.common.vec_env.util import obs_space_info

from baselines.metrics import wilson_interval
from swarm_env import SwarmEnv
from swarm_env.config import ScenarioConfig
from swarm_env.geometry import Obstacles
from swarm_env.single import SwarmGymEnv
from training import builders, families, geodesic
from training import policy as trained
from training import train as cli
from training.evaluation import compare, rollout
from training.vec_env import TRAIN_SEED_LOW, SwarmVecEnv

SLOW_SCALE = float(os.environ.get("SWARM_SLOW_SCALE", "1"))


# -- geodesic ------------------------------------------------------------------------------------------
def _box(center, half):
    cfg = ScenarioConfig(starts=((1.0, 1.0),), goals=((19.0, 19.0),)).replace(
        obstacles=[{"kind": "box", "center": list(center), "half_extents": list(half)}]
    )
    return cfg.obstacle_arrays()


def test_geodesic_free_space_is_euclidean_along_axes_and_diagonals():
    grid = geodesic.Grid.over(np.zeros(2), np.full(2, 10.0), 0.25)
    goal = np.array([5.0, 5.0])
    dmap = geodesic.distance_map(grid, np.zeros(grid.shape, bool), goal)
    # Cell centres on the goal's row/column or diagonal are reached by straight 8-connected moves, so the
    # graph distance is exact there: e.g. (9.125, 5.125) is 4.125 m along x and 0.125 across... use points
    # at exact multiples of the cell from the goal's nearest centres instead, read by interpolation.
    for p in ([8.875, 4.875], [4.875, 1.125], [8.875, 8.875], [1.125, 8.875]):
        d = geodesic.interpolate(dmap[None], grid, np.array([p]))[0]
        assert d == pytest.approx(np.linalg.norm(np.array(p) - goal), rel=0.01)
    # Off those lines the 8-connected metric overestimates by at most 1/cos(22.5 deg) - 1 = 8.2 %.
    p = np.array([9.0, 6.5])
    d = geodesic.interpolate(dmap[None], grid, p[None])[0]
    e = np.linalg.norm(p - goal)
    assert e * 0.99 <= d <= e * 1.083


def test_geodesic_goes_round_a_wall():
    # A wall x in [4.8, 5.2], y in [0, 8] between (2, 2) and the goal (8, 2); the way round passes its top
    # end at about (5, 8 + clearance): 6.3 m up, 6.3 m down, so at least 2 * hypot(3, 6) = 13.4 m,
    # where the straight line is 6 m.
    obstacles = _box((5.0, 4.0), (0.2, 4.0))
    grid = geodesic.Grid.over(np.zeros(2), np.full(2, 10.0), 0.2)
    blocked = geodesic.blocked_cells(grid, obstacles, inflate=0.1)
    dmap = geodesic.distance_map(grid, blocked, np.array([8.0, 2.0]))
    d = geodesic.interpolate(dmap[None], grid, np.array([[2.0, 2.0]]))[0]
    assert 2 * math.hypot(3.0, 6.0) <= d <= 1.083 * 2 * math.hypot(3.0, 6.4) + 0.5
    assert np.all(np.isfinite(dmap))
    # Blocked cells are filled from their nearest free neighbour: the map stays finite and close in value.
    inside = geodesic.interpolate(dmap[None], grid, np.array([[5.0, 4.0]]))[0]
    assert np.isfinite(inside)


def test_geodesic_map_to_a_target_area_and_round_parked_discs():
    # The area [4, 6]^2 is the goal as a whole: zero inside, the distance to the box outside (free space,
    # along an axis), and a ring of parked discs round the point of entry sends the way round them.
    grid = geodesic.Grid.over(np.zeros(2), np.full(2, 10.0), 0.25)
    free = np.zeros(grid.shape, bool)
    dmap = geodesic.distance_map(grid, free, np.array([5.0, 5.0]), half=np.array([1.0, 1.0]))
    at = geodesic.interpolate(np.stack([dmap] * 3), grid, np.array([[5.0, 5.0], [1.125, 5.0], [5.0, 8.875]]))
    np.testing.assert_allclose(at, [0.0, 4.0 - 1.125, 8.875 - 6.0], atol=0.13)
    maps = geodesic.GeodesicMaps(np.zeros(2), np.full(2, 10.0), 0.25, 0.1, 1, 2)
    goals = np.full((1, 2, 2), 5.0)
    maps.update(np.array([0]), Obstacles.empty(2, (1,)), goals, np.ones((1, 2)))
    before = maps.distance(np.array([[[2.0, 5.0], [2.0, 5.0]]]))[0, 0]
    wall = np.stack([np.full(9, 4.0), np.linspace(3.5, 6.5, 9)], axis=-1)  # parked across the left side
    maps.update(np.array([0]), Obstacles.empty(2, (1,)), goals, np.ones((1, 2)), [wall], 0.1)
    after = maps.distance(np.array([[[2.0, 5.0], [2.0, 5.0]]]))[0, 0]
    assert before == pytest.approx(2.0, abs=0.13) and after > before + 1.0
    # Discs that cover the whole area are dropped rather than leave no goal.
    cover = np.stack(np.meshgrid(np.linspace(3.8, 6.2, 9), np.linspace(3.8, 6.2, 9)), -1).reshape(-1, 2)
    maps.update(np.array([0]), Obstacles.empty(2, (1,)), goals, np.ones((1, 2)), [cover], 0.1)
    assert maps.distance(np.array([[[2.0, 5.0], [2.0, 5.0]]]))[0, 0] == pytest.approx(before, abs=1e-9)


def test_point_goal_maps_round_parked_discs_rebuild_only_the_agents_asked():
    # Two agents with goals at (8, 5) and (2, 5); a disc parked at (5, 5) on the line between them, inflated
    # by its own clearance. Agent 0's map is rebuilt round it; agent 1's, left out of the rebuild, is not.
    maps = geodesic.GeodesicMaps(np.zeros(2), np.full(2, 10.0), 0.2, 0.5, 1, 2)
    goals = np.array([[[8.0, 5.0], [2.0, 5.0]]])
    empty = Obstacles.empty(2, (1,))
    maps.update(np.array([0]), empty, goals)
    at = np.array([[[2.0, 5.0], [8.0, 5.0]]])
    before = maps.distance(at)[0]
    np.testing.assert_allclose(before, 6.0, atol=0.15)
    disc = [np.array([[5.0, 5.0]])]
    maps.update(np.array([0]), empty, goals, None, disc, 0.1, [np.array([True, False])], 0.3)
    after = maps.distance(at)[0]
    assert after[0] > before[0] + 0.1 and after[1] == before[1]
    # A goal inside a disc's clearance is planned without the discs rather than left unreachable.
    maps.update(np.array([0]), empty, goals, None, [np.array([[8.1, 5.0]])], 0.1, None, 0.3)
    assert maps.distance(at)[0, 0] == pytest.approx(before[0], abs=1e-9)


@pytest.mark.parametrize("shape", [(7, 5), (1, 4), (4, 3, 5), (1, 1, 2)])
def test_grid_graph_joins_each_cell_to_its_neighbours_in_csr_order(shape):
    grid = geodesic.Grid(np.zeros(len(shape)), 0.5, shape)
    graph = geodesic._GridGraph(grid)
    centres = graph.centres
    gap = np.abs(centres[:, None, :] - centres[None, :, :])
    near = (np.max(gap, axis=-1) <= 0.5 + 1e-9) & (np.max(gap, axis=-1) > 0)
    src, dst = np.nonzero(near)  # every neighbour pair, rows in order and each row's columns in order
    np.testing.assert_array_equal(graph.src, src)
    np.testing.assert_array_equal(graph.dst, dst)
    np.testing.assert_allclose(graph.length, np.linalg.norm(centres[src] - centres[dst], axis=-1), rtol=1e-12)
    np.testing.assert_array_equal(graph.indptr, np.searchsorted(src, np.arange(grid.size + 1)))


@pytest.mark.parametrize("half", [None, np.array([2.0, 1.0])])  # an area of 128 cells outgrows the kept buffer
def test_distances_equal_dijkstra_on_the_plain_graph_bit_for_bit(half):
    """``_GridGraph.distances`` (kept buffers, weights given once per layout) is scipy's Dijkstra on the graph built
    afresh: the grid's edges, huge where they touch a blocked cell, and a virtual source joined to the goal."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import dijkstra

    grid = geodesic.Grid.over(np.zeros(2), np.full(2, 10.0), 0.25)
    graph = geodesic._GridGraph(grid)
    blocked = geodesic.blocked_cells(grid, _box((5.0, 5.0), (0.3, 3.0)), inflate=0.2)
    weight = graph.edge_weights(blocked)
    for goal in (np.array([8.0, 5.1]), np.array([2.2, 7.7]), np.array([5.0, 5.0])):  # the last inside the wall
        got = graph.distances(blocked, goal, half, weight=weight)
        free = ~blocked.reshape(-1)
        if half is not None:
            join = np.flatnonzero(np.all(np.abs(graph.centres - goal) <= half, axis=-1) & free)
            near = np.zeros(join.size)
        if half is None or join.size == 0:
            near_all = np.linalg.norm(graph.centres - goal, axis=-1)
            join = np.flatnonzero((near_all <= 1.5 * grid.cell * np.sqrt(2)) & free)
            join = join if join.size else np.array([int(np.argmin(near_all))])
            near = near_all[join]
        n = grid.size + 1
        edges = np.where(free[graph.src] & free[graph.dst], graph.length, 1e9)
        plain = csr_matrix(
            (
                np.concatenate([edges, np.maximum(near, 1e-9)]),
                np.concatenate([graph.dst, join]),
                np.concatenate([graph.indptr, [graph.indptr[-1] + join.size]]),
            ),
            shape=(n, n),
        )
        np.testing.assert_array_equal(got, dijkstra(plain, directed=True, indices=grid.size)[: grid.size])


@pytest.mark.parametrize("family", ["cup3d", "swarm3d", "clutter3d"])
def test_cropped_maps_equal_the_whole_grids_inside_their_box_and_bound_it_outside(family):
    """A world planned on the box round its obstacles, agents and goals (``crop``) gets the whole grid's values
    on every cell of the box (no shortest path leaves it) and, outside, finite values no shorter than the straight
    line; the teacher's directions at the agents are the same."""
    cfg, sampler = families.make_family(family)
    env = SwarmVecEnv(cfg, 2, sampler=sampler, progress="euclidean")
    env.seed(3)
    env.reset()
    sim = env.sim
    low, high = np.asarray(cfg.domain_low, float), np.asarray(cfg.domain_high, float)
    whole = geodesic.GeodesicMaps(low, high, 0.25, 0.55, sim.B, sim.N)
    cropped = geodesic.GeodesicMaps(low, high, 0.25, 0.55, sim.B, sim.N, crop=1.5)
    whole.update(np.arange(sim.B), sim.obstacles, sim.goal)
    cropped.update(np.arange(sim.B), sim.obstacles, sim.goal, starts=sim.pos)
    for w in range(sim.B):
        layout = geodesic.world_layout(sim.obstacles, w)
        window = cropped._window(layout, np.concatenate([sim.goal[w], sim.pos[w]]))
        first = np.rint((window.grid.low - whole.grid.low) / whole.grid.cell).astype(int)
        count = window.grid.shape
        assert window.grid.size < 0.6 * whole.grid.size  # a fraction of the cube is planned
        box = (slice(None), *(slice(int(a), int(a + n)) for a, n in zip(first, count, strict=True)))
        np.testing.assert_allclose(cropped.maps[w][box], whole.maps[w][box], rtol=1e-12, atol=1e-9)
        # Outside: the nearest box cell's value plus the way to it, never shorter than the straight line.
        centres = whole.grid.centres().reshape(*whole.grid.shape, sim.dim)
        straight = np.linalg.norm(centres[None] - sim.goal[w][:, None, None, None, :], axis=-1)
        assert np.all(np.isfinite(cropped.maps[w])) and np.all(cropped.maps[w] >= straight - 1e-9)
    from training.shortest_path import ShortestPathFollower

    directions = []
    for crop in (0.0, 1.5):
        follower = ShortestPathFollower(margin=0.4, replan_every=0, crop=crop)
        follower.reset_sim(sim)
        directions.append(follower.direction(sim))
    np.testing.assert_allclose(directions[1], directions[0], atol=1e-9)


def test_a_crop_is_refused_where_it_cannot_apply():
    with pytest.raises(ValueError, match="geodesic crop"):
        geodesic.GeodesicMaps(np.zeros(2), np.full(2, 10.0), 0.25, 0.1, 1, 1, crop=-1.0)
    with pytest.raises(ValueError, match="imitation.crop"):
        from training.imitation import ImitationSection

        ImitationSection(teacher="shortest", crop=-0.5)
    from training.fastest_path import FastestPathFollower

    cfg, sampler = families.make_family("cup")
    env = SwarmVecEnv(cfg, 1, sampler=sampler, progress="euclidean")
    env.reset()
    with pytest.raises(ValueError, match="fastest-path follower plans on the whole grid: crop must be 0, got 1.0"):
        FastestPathFollower(crop=1.0).reset_sim(env.sim)


def test_interpolation_is_exact_on_a_linear_map():
    grid = geodesic.Grid.over(np.zeros(2), np.array([4.0, 3.0]), 0.5)
    c = grid.centres().reshape(*grid.shape, 2)
    lin = 2.0 * c[..., 0] - 3.0 * c[..., 1] + 1.0
    pts = np.array([[0.3, 0.4], [1.9, 2.1], [3.7, 0.26]])
    np.testing.assert_allclose(geodesic.interpolate(np.stack([lin] * 3), grid, pts), 2 * pts[:, 0] - 3 * pts[:, 1] + 1)


def test_interpolation_probes_each_map_at_many_points():
    """Probes ``(K, *L, dim)`` give, probe for probe, the values of one call per probe (the teacher's gradient
    asks for 2 dim probes of every agent's map in one call)."""
    rng = np.random.default_rng(3)
    grid = geodesic.Grid.over(np.zeros(2), np.array([4.0, 3.0]), 0.5)
    maps = rng.uniform(0.0, 9.0, size=(2, 3, *grid.shape))
    probes = rng.uniform(-0.5, 4.5, size=(4, 2, 3, 2))
    together = geodesic.interpolate(maps, grid, probes)
    assert together.shape == (4, 2, 3)
    for k in range(4):
        np.testing.assert_array_equal(together[k], geodesic.interpolate(maps, grid, probes[k]))


def test_layout_bounds_enclose_the_obstacles():
    obstacles = _box((5.0, 4.0), (0.2, 4.0))
    lo, hi = geodesic.layout_bounds(obstacles)
    np.testing.assert_allclose(lo, [4.8, 0.0])
    np.testing.assert_allclose(hi, [5.2, 8.0])
    turned = dataclasses.replace(obstacles, box_rot=np.array([[[0.0, -1.0], [1.0, 0.0]]]))  # a quarter turn
    np.testing.assert_allclose(np.concatenate(geodesic.layout_bounds(turned)), [1.0, 3.8, 9.0, 4.2])
    lo, hi = geodesic.layout_bounds(Obstacles.empty(2))
    assert lo.shape == hi.shape == (2,) and np.all(lo == np.inf) and np.all(hi == -np.inf)


# -- families ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", families.family_names())
def test_family_layouts_are_seeded_and_keep_their_counts(name):
    cfg, sampler = families.make_family(name)
    a = sampler(np.random.default_rng(7))
    b = sampler(np.random.default_rng(7))
    c = sampler(np.random.default_rng(8))
    assert a == b and a != c
    for s in (a, c):
        assert s.n_agents == cfg.n_agents and len(s.obstacles) == len(cfg.obstacles)


def test_cup_traps_the_pure_field_and_its_mouth_faces_the_start():
    cfg, sampler = families.make_family("cup")
    m = rollout(cfg, list(range(40)), None, sampler)
    assert m["success"].mean() == 0.0  # the trap family: the pure field never gets out
    s = sampler(np.random.default_rng(3))
    start, goal = np.array(s.starts[0]), np.array(s.goals[0])
    bottom = np.array(s.obstacles[0].center)
    sides = np.array([o.center for o in s.obstacles[1:]])
    # The bottom wall is nearer the goal than the side walls' middle: the open end faces the start.
    axis = (goal - start) / np.linalg.norm(goal - start)
    assert (bottom - sides.mean(axis=0)) @ axis > 0


def test_cup_mix_flips_or_clears_the_line():
    from swarm_env.geometry import signed_distance

    _, clear = families.make_family("cup", {"p_clear": 1.0})
    _, flip = families.make_family("cup", {"p_flip": 1.0})
    for seed in range(10):
        s = clear(np.random.default_rng(seed))
        start, goal = np.array(s.starts[0]), np.array(s.goals[0])
        line = start + np.linspace(0, 1, 200)[:, None] * (goal - start)
        # Moved 1-2.5 m clear of the straight line (measured from the walls' corners' span; >= 1 m minus 1 cm).
        assert signed_distance(line, s.obstacle_arrays()).min() >= 0.99
        f = flip(np.random.default_rng(seed))
        start, goal = np.array(f.starts[0]), np.array(f.goals[0])
        axis = (goal - start) / np.linalg.norm(goal - start)
        bottom, sides = np.array(f.obstacles[0].center), np.array([o.center for o in f.obstacles[1:]])
        assert (bottom - sides.mean(axis=0)) @ axis < 0  # closed side towards the start
    # The mix draws its extra numbers after the layout: with both probabilities 0 it is the pure trap.
    pure = families.make_family("cup")[1](np.random.default_rng(5))
    assert families.make_family("cup", {"p_flip": 0.0, "p_clear": 0.0})[1](np.random.default_rng(5)) == pure
    with pytest.raises(ValueError, match="p_flip"):
        families.make_family("cup", {"p_flip": 0.7, "p_clear": 0.7})


def test_goal_features_by_hand():
    import gymnasium
    import torch

    from training.features import GoalFeatures

    space = gymnasium.spaces.Box(-np.inf, np.inf, (8,), np.float32)
    feats = GoalFeatures(space, dim=2)
    obs = torch.zeros((1, 8))
    obs[0, 4:6] = torch.tensor([3.0, 4.0])  # goal vector at 2 dim .. 3 dim - 1: |g| = 5
    out = feats(obs)[0].numpy()
    assert out.shape == (11,) and feats.features_dim == 11
    np.testing.assert_allclose(out[:8], obs[0].numpy())
    np.testing.assert_allclose(out[8:], [0.6, 0.8, math.log(6.0)], rtol=1e-6)


def test_family_overrides_and_bad_parameters():
    cfg, _ = families.make_family("cup", sigma=0.0, u_max=1.0)
    assert cfg.sigma == 0.0 and cfg.u_max == 1.0
    with pytest.raises(ValueError, match="family must be one of"):
        families.make_family("nope")
    with pytest.raises(ValueError, match="width"):
        families.make_family("cup", {"width": [3.0, 1.0]})
    with pytest.raises(ValueError, match="bad parameters"):
        families.make_family("cup", {"colour": 1})


# -- the VecEnv ----------------------------------------------------------------------------------------
def _near_sampler(base: ScenarioConfig):
    """Start 0.5..4 m from the goal, in a random direction."""

    def sample(rng: np.random.Generator) -> ScenarioConfig:
        goal = rng.uniform(6.0, 14.0, 2)
        angle = rng.uniform(0, 2 * np.pi)
        start = goal + rng.uniform(0.5, 4.0) * np.array([np.cos(angle), np.sin(angle)])
        return base.replace(starts=(tuple(start),), goals=(tuple(goal),))

    return sample


def _near_config() -> tuple[ScenarioConfig, object]:
    # A stiff attraction (2 d m/s, capped at 2 m/s) so that, within 8 steps, near starts arrive, far ones time out.
    base, _ = families.make_family("line", horizon=8, field_params={"k_att": 2.0, "att_cap": 2.0})
    base = base.replace(obstacles=())
    sampler = _near_sampler(base)
    return sampler(np.random.default_rng(0)), sampler


def test_vec_env_matches_dummy_vec_env_of_the_gym_face_step_by_step():
    """One agent per world: slot semantics equal SB3's DummyVecEnv over the gymnasium face - observations,
    rewards, dones, terminal_observation, TimeLimit.truncated and auto-reset - with the same seeds."""
    cfg, sampler = _near_config()
    B = 6
    ours = SwarmVecEnv(cfg, B, sampler=sampler, progress="euclidean", world_seed_low=0)
    ref = DummyVecEnv([lambda: SwarmGymEnv(cfg, sampler=sampler) for _ in range(B)])
    ours.seed(11)
    ref.seed(11)
    np.testing.assert_array_equal(ours.reset(), ref.reset())
    rng = np.random.default_rng(0)
    kinds = set()
    for _ in range(40):
        act = rng.uniform(-0.3, 0.3, (B, 2)).astype(np.float32)
        o1, r1, d1, i1 = ours.step(act)
        o2, r2, d2, i2 = ref.step(act)
        np.testing.assert_allclose(o1, o2, atol=1e-6)
        np.testing.assert_allclose(r1, r2, atol=1e-6)
        np.testing.assert_array_equal(d1, d2)
        for k in np.flatnonzero(d1):
            np.testing.assert_allclose(i1[k]["terminal_observation"], i2[k]["terminal_observation"], atol=1e-6)
            assert i1[k]["TimeLimit.truncated"] == i2[k]["TimeLimit.truncated"]
            assert i1[k]["is_success"] == (not i1[k]["TimeLimit.truncated"])
            kinds.add(i1[k]["TimeLimit.truncated"])
    assert kinds == {True, False}  # both arrivals and time-outs were compared


def test_vec_env_observations_fit_sb3_buffers_and_have_no_nan():
    cfg, sampler = families.make_family("crowd")
    venv = SwarmVecEnv(cfg, 3, sampler=sampler)
    keys, shapes, dtypes = obs_space_info(venv.observation_space)
    assert keys == [None]
    checked = VecCheckNan(venv, raise_exception=True)
    checked.seed(0)
    obs = checked.reset()
    assert obs.shape == (venv.num_envs, *shapes[None]) and obs.dtype == dtypes[None]
    assert venv.num_envs == 3 * 6
    for _ in range(5):
        obs, rew, done, infos = checked.step(np.zeros((venv.num_envs, 2), np.float32))
        assert obs.shape == (18, *shapes[None]) and rew.dtype == np.float32 and done.dtype == bool
        assert len(infos) == 18


def test_arrived_slot_reports_done_then_idles_until_its_world_resets():
    # Agent 0 starts 0.3 m from its goal; field 0.5 * 0.3 = 0.15 m/s plus u = 1 m/s towards the goal moves
    # it 0.115 m in one step, to 0.185 m < goal_tolerance 0.2: it arrives at step 1. Agent 1 is 15 m away.
    base, _ = families.make_family("line", horizon=10, sigma=0.0, goal_tolerance=0.2)
    cfg = base.replace(obstacles=(), starts=((5.0, 5.0), (2.0, 15.0)), goals=((5.3, 5.0), (17.0, 15.0)))
    venv = SwarmVecEnv(cfg, 1)
    venv.seed(0)
    venv.reset()
    zero = np.zeros((2, 2), np.float32)
    obs, rew, done, infos = venv.step(np.array([[1.0, 0.0], [0.0, 0.0]], np.float32))
    assert done.tolist() == [True, False]
    assert venv.sim.pos[0, 0, 0] == pytest.approx(5.115)
    info = infos[0]
    assert info["is_success"] and not info["TimeLimit.truncated"] and "episode" in info
    np.testing.assert_array_equal(info["terminal_observation"], obs[0])
    arrival_obs = obs[0].copy()
    idle_obs = None
    for _ in range(2, 10):
        obs, rew, done, infos = venv.step(np.full((2, 2), 1.0, np.float32))  # the idle slot's action is ignored
        assert done.tolist() == [False, False] and rew[0] == 0.0 and infos[0] == {}
        # The arrived agent stands still: same position and goal vector; its velocity reads 0 from now on.
        np.testing.assert_array_equal(obs[0, [0, 1, 4, 5]], arrival_obs[[0, 1, 4, 5]])
        np.testing.assert_array_equal(obs[0, 2:4], 0.0)
        idle_obs = obs[0].copy()
    obs, rew, done, infos = venv.step(zero)  # step 10: the horizon, the world resets
    assert done.tolist() == [True, True]
    # The idle stretch ends as a terminated pseudo-episode: no bootstrap, not counted as an episode.
    assert infos[0]["TimeLimit.truncated"] is False and "episode" not in infos[0] and "is_success" not in infos[0]
    np.testing.assert_array_equal(infos[0]["terminal_observation"], idle_obs)
    # The moving agent timed out: truncated, so PPO bootstraps from its terminal observation.
    assert infos[1]["TimeLimit.truncated"] is True and infos[1]["is_success"] is False
    assert infos[1]["episode"]["l"] == 10
    assert venv.sim.t[0] == 0 and not venv.sim.arrived.any()  # auto-reset
    np.testing.assert_allclose(obs[1, :2], venv.sim.observe()[0, 1, :2])


def test_geodesic_reward_pays_for_going_round_not_into_the_cup():
    cfg, sampler = families.make_family("cup", sigma=0.0)
    geo_env = SwarmVecEnv(cfg, 1, sampler=sampler)
    straight_env = SwarmVecEnv(cfg, 1, sampler=sampler, progress="euclidean")
    for env in (geo_env, straight_env):
        env.seed(0)
        env.reset()
    geo_total = straight_total = 0.0
    for _ in range(60):  # the pure field dives straight into the cup
        geo_total += float(geo_env.step(np.zeros((1, 2), np.float32))[1][0])
        straight_total += float(straight_env.step(np.zeros((1, 2), np.float32))[1][0])
    # Straight-line progress rewards the dive; around the cup the agent got no nearer the goal (the cup's
    # bottom is farther than the start along the detour), so the shaped return is much smaller.
    assert straight_total > 2.0
    assert geo_total < 0.5 * straight_total


def test_vec_env_seeding_is_reproducible_and_layouts_avoid_eval_seeds():
    cfg, sampler = families.make_family("cup")

    def run(seed):
        venv = SwarmVecEnv(cfg, 4, sampler=sampler)
        venv.seed(seed)
        out = [venv.reset()]
        for k in range(30):
            out.append(venv.step(np.full((4, 2), 0.05 * (k % 5), np.float32))[0])
        return np.stack(out), venv.world_seeds_used

    a, seeds_a = run(3)
    b, seeds_b = run(3)
    c, _ = run(4)
    np.testing.assert_array_equal(a, b)
    assert seeds_a == seeds_b and not np.array_equal(a, c)
    assert min(seeds_a) >= TRAIN_SEED_LOW
    with pytest.raises(ValueError, match="held out"):
        rollout(cfg, [TRAIN_SEED_LOW], None, sampler)


def test_vec_env_rejects_bad_input():
    cfg, sampler = families.make_family("cup")
    with pytest.raises(ValueError, match="progress"):
        SwarmVecEnv(cfg, 2, sampler=sampler, progress="manhattan")
    venv = SwarmVecEnv(cfg, 2, sampler=sampler)
    venv.reset()
    with pytest.raises(ValueError, match="actions must have shape"):
        venv.step(np.zeros((3, 2)))
    too_big = np.zeros((2, 2))
    too_big[1, 0] = 2 * cfg.u_max
    with pytest.raises(ValueError, match=r"slot 1 \(world 1, agent 0\).*outside"):
        venv.step(too_big)
    with pytest.raises(ValueError, match="slot 0.*not finite"):
        venv.step(np.full((2, 2), np.nan))
    moving = cfg.replace(target_path={"kind": "line", "velocity": [0.1, 0.0]})
    with pytest.raises(ValueError, match="geodesic"):
        SwarmVecEnv(moving, 1)


def test_ppo_seed_is_reproducible():
    cfg, sampler = families.make_family("cup")

    def params(seed):
        venv = SwarmVecEnv(cfg, 4, sampler=sampler)
        model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=seed, device="cpu")
        model.learn(256)
        return np.concatenate([p.detach().numpy().ravel() for p in model.policy.parameters()])

    np.testing.assert_array_equal(params(0), params(0))
    assert not np.array_equal(params(0), params(1))


# -- evaluation ----------------------------------------------------------------------------------------
def test_wilson_interval_by_hand():
    # k = 0 of n = 100: upper bound z^2 / (n + z^2) = 3.8415 / 103.8415 = 0.0370.
    lo, hi = wilson_interval(0, 100)[1:]
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.0370, abs=1e-4)


def test_compare_is_paired_on_the_same_seeds():
    cfg, sampler = families.make_family("line")
    # A residual that is exactly zero must give exactly the zero residual's numbers.
    res = compare(cfg, list(range(8)), lambda obs: np.zeros((len(obs), 2)), sampler)
    assert res["learned"] == res["zero"] and res["success_gain_points"] == 0.0


# -- the CLI: short runs ---------------------------------------------------------------------------------
def _short_args(out, steps):
    return [
        "--family",
        "cup",
        "--out",
        str(out),
        "--total-steps",
        str(steps),
        "--n-worlds",
        "8",
        "--seed",
        "3",
        "--no-progress",
        "--set",
        "ppo.n_steps=64",
        "--set",
        "ppo.batch_size=256",
        "--set",
        "ppo.n_epochs=2",
        "--set",
        "train.checkpoint_every=1024",
        "--set",
        "eval.validate_every=1024",
        "--set",
        "eval.validation_episodes=8",
        "--set",
        "eval.episodes=8",
        "--set",
        "eval.easy_episodes=1",
    ]


@pytest.mark.slow
def test_short_training_saves_reloads_and_acts_the_same(tmp_path):
    steps = int(4096 * SLOW_SCALE)
    out = tmp_path / "run"
    assert cli.main(_short_args(out, steps) + ["--export", str(tmp_path / "export")]) == 0
    for name in ("model.zip", "config.toml", "eval.json", "eval.md", "curve.png", "metrics.csv", "best.zip"):
        assert (out / name).is_file(), name
    for name in cli.EXPORTED:
        assert (tmp_path / "export" / name).is_file(), name
    assert (out / "tb").is_dir() and any((out / "tb").rglob("events.out.tfevents*"))
    result = json.loads((out / "eval.json").read_text())
    assert result["train"]["learned"]["episodes"] == 8 and "apf_vs_nf_a" in result["easy"]
    assert result["training"]["env_steps"] >= steps
    # The saved config reloads to the same run config (the CLI flags and --set applied).
    cfg = cli.load_config(out / "config.toml")
    assert cfg.train.seed == 3 and cfg.env.n_worlds == 8 and cfg.ppo.n_steps == 64
    # Reload: the wrapper's actions equal the model's own deterministic ones, clipped to the bounds.
    model = PPO.load(out / "model.zip", device="cpu")
    policy = trained.load(tmp_path / "export")
    obs = np.random.default_rng(0).normal(size=(50, policy.obs_dim)).astype(np.float32) * 3
    expect = np.clip(model.predict(obs, deterministic=True)[0], -1.5, 1.5)
    np.testing.assert_array_equal(policy.act_batch(obs), expect)
    # ... and through the evaluation's Policy interface on a PettingZoo env of another scenario.
    env = SwarmEnv("apf_vs_nf_a")
    observations, _ = env.reset(seed=0)
    policy.reset(env, 0)
    actions = policy.act(observations)
    assert set(actions) == set(observations)
    for a, u in actions.items():
        assert u.shape == (2,) and u.dtype == np.float32 and env.action_space(a).contains(u)
    env.step(actions)


@pytest.mark.slow
def test_resume_continues_the_step_count(tmp_path):
    out = tmp_path / "run"
    first = int(2048 * SLOW_SCALE)
    assert cli.main(_short_args(out, first)) == 0
    state = json.loads((out / "checkpoints" / "state.json").read_text())
    assert state["steps"] >= first
    done = PPO.load(out / "checkpoints" / "last.zip", device="cpu").num_timesteps
    assert done == state["steps"]
    # Starting again into the same folder without --resume is refused.
    assert cli.main(_short_args(out, first)) == 2
    assert cli.main(["--out", str(out), "--resume", "--seed", "4"]) == 2  # a resumed run keeps its config
    assert cli.main(["--out", str(out), "--resume", "--total-steps", str(done + 1024), "--no-progress"]) == 0
    after = PPO.load(out / "checkpoints" / "last.zip", device="cpu").num_timesteps
    assert after == done + 1024
    rows = (out / "metrics.csv").read_text().splitlines()[1:]
    steps = [int(r.split(",")[0]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == after and done in steps
    assert cli.load_config(out / "config.toml").train.total_steps == done + 1024


def test_config_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ppo]\nlearning_rate = -1.0\n")
    with pytest.raises(ValueError, match="learning_rate"):
        cli.load_config(bad)
    bad.write_text("[ppo]\nlearnin_rate = 1.0\n")
    with pytest.raises(ValueError, match="unknown key"):
        cli.load_config(bad)
    cfg = cli.load_config(cli.DEFAULT_CONFIG)
    with pytest.raises(ValueError, match="section.key=value"):
        cli.apply_sets(cfg, ["lr=1"])
    changed = cli.apply_sets(cfg, ['env.scenario="apf_vs_nf_a"', "env.overrides.sigma=0.01", "ppo.net_arch=[32]"])
    assert changed.env.family == "" and changed.env.overrides["sigma"] == 0.01 and changed.ppo.net_arch == (32,)
    scenario, sampler = builders.build_scenario(changed.env)
    assert sampler is None and scenario.sigma == 0.01
    with pytest.raises(ValueError, match="overlap"):
        cli.apply_sets(cfg, ["eval.validation_seed=100"])
    with pytest.raises(ValueError, match="no trained model"):
        trained.load(tmp_path / "missing")
    assert cli.main(["--config", str(bad)]) == 2
