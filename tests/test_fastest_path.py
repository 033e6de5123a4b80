"""The minimum-time follower (``training.fastest_path``): the box's speed, its time maps, and what it reaches."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env.sim import SwarmSim
from training import families
from training.evaluation import run_episodes
from training.fastest_path import FastestPathFollower, box_speed
from training.geodesic import _UNREACHABLE, blocked_cells, world_layout
from training.imitation import Teacher
from training.observation import ObserverConfig
from training.suite import as_sim_policy, make_policy
from training.suite_rows import ROWS
from training.vec_env import SwarmVecEnv

ROW = {r.name: r for r in ROWS}


def _row_sim(name: str, episodes: int) -> SwarmSim:
    cfg, sampler = ROW[name].build()
    sim = SwarmSim(cfg, episodes, sampler=sampler)
    sim.reset(ROW[name].seeds(episodes, 0))
    return sim


def test_box_speed_is_the_largest_speed_along_a_direction_the_box_reaches():
    """Against a brute-force search over speeds: the largest v with |v d - F| <= u_max per axis and v <= cap."""
    rng = np.random.default_rng(0)
    force = rng.uniform(-3.0, 3.0, (500, 2))
    angle = rng.uniform(0.0, 2 * np.pi, 500)
    d = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    v = box_speed(force, d, 1.5, 2.0)
    grid = np.linspace(0.0, 2.0, 4001)
    ok = np.all(np.abs(grid[None, :, None] * d[:, None, :] - force[:, None, :]) <= 1.5, axis=-1)
    best = np.where(ok.any(axis=1), np.max(np.where(ok, grid[None], -1.0), axis=1), 0.0)
    np.testing.assert_allclose(v, best, atol=1e-3)
    assert 0.2 < np.mean(v > 0) < 0.8  # both kinds of cases are drawn
    # An attraction of 2 m/s along x against a box of 1.5: no way back nor across; forward up to the cap.
    f = np.array([2.0, 0.0])
    assert box_speed(f, np.array([-1.0, 0.0]), 1.5, 2.0) == 0.0
    assert box_speed(f, np.array([0.0, 1.0]), 1.5, 2.0) == 0.0
    assert box_speed(f, np.array([1.0, 0.0]), 1.5, 2.0) == 2.0
    assert box_speed(np.array([1.0, 0.0]), np.array([0.0, 1.0]), 1.5, 2.0) == 1.5


def test_in_free_space_the_time_map_is_the_distance_at_the_speeds_the_box_allows():
    sim = _row_sim("free", 4)
    follower = FastestPathFollower()
    follower.reset_sim(sim)
    rng = np.random.default_rng(1)
    probe = rng.uniform(3.0, 17.0, (50, 4, 1, 2))
    dist = np.linalg.norm(probe - sim.goal[None], axis=-1)
    t = follower.maps.distance(probe)
    cfg = sim.config
    # Never faster than the speed cap; along the attraction the box adds at least u_max (the 8-neighbour grid
    # lengthens a straight line by up to 8 %, plus a cell of interpolation).
    assert np.all(t >= dist / cfg.speed_cap - 0.1)
    assert np.all(t <= 1.09 * dist / cfg.u_max + 0.2)


def test_the_time_map_walls_in_an_agent_the_attraction_holds_and_the_geodesic_map_does_not():
    """``inside_u_cap2``: inside a U whose back wall stands between the agent and its goal, an attraction of 2 m/s
    against a box of 1.5 allows no way out; the time map says so where the start is a free cell, while the
    geodesic map is finite everywhere."""
    sim = _row_sim("inside_u_cap2", 20)
    follower = FastestPathFollower(margin=0.1)
    follower.reset_sim(sim)
    maps = follower.maps
    walled, free_starts = 0, 0
    for w in range(sim.B):
        blocked = blocked_cells(maps.grid, world_layout(sim.obstacles, w), maps.inflate, maps._graph.centres)
        start = int(np.argmin(np.linalg.norm(maps._graph.centres - sim.pos[w, 0], axis=-1)))
        if blocked.reshape(-1)[start]:
            continue
        free_starts += 1
        goal = sim.goal[w, 0]
        times = maps._graph.distances(blocked, goal, None, maps._graph.edge_weights(blocked, maps._edge_cost(w, goal)))
        lengths = maps._graph.distances(blocked, goal)
        assert lengths[start] < _UNREACHABLE
        walled += times[start] >= _UNREACHABLE
    assert free_starts >= 10 and walled >= 0.8 * free_starts


def test_the_fastest_follower_frees_held_out_traps_the_field_alone_cannot():
    sim = _row_sim("trap_u", 24)
    zero = run_episodes(sim, as_sim_policy(make_policy("zero")))
    sim = _row_sim("trap_u", 24)
    fastest = run_episodes(sim, as_sim_policy(make_policy("fastest")))
    assert np.mean(zero["success"] > 0) == 0.0
    assert np.mean(fastest["success"] > 0) >= 0.7


def test_the_fastest_follower_is_2d_only_and_says_so():
    sim = _row_sim("trap3d_u", 2)
    with pytest.raises(ValueError, match="2-D only.*3-D"):
        FastestPathFollower().reset_sim(sim)


def test_a_fastest_teacher_labels_its_followers_directions_and_follows_resets():
    cfg, sampler = families.make_family("trap_U")
    env = SwarmVecEnv(cfg, 3, sampler=sampler, observer=ObserverConfig(n_rays=8, action="path"), grid_cell=0.25)
    env.seed(4)
    env.reset()
    teacher = Teacher(env, margin=0.4, replan_every=0, kind="fastest")
    assert isinstance(teacher.follower, FastestPathFollower)
    env._reset_worlds(np.array([1]))  # a new layout in world 1: its field and map are rebuilt
    reference = FastestPathFollower(margin=0.4, replan_every=0)
    reference.reset_sim(env.sim)
    np.testing.assert_allclose(teacher.follower.maps.maps, reference.maps.maps)
    labels = teacher.labels().reshape(env.B, env.N, 2).astype(float)
    expected = env.observer.to_goal_frame(env.sim, reference.direction(env.sim))
    np.testing.assert_allclose(labels, expected, atol=1e-5)
    teacher.close()
