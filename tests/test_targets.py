"""Moving targets (seed 004): every path kind against hand-computed offsets, the random walk's seeding and
spread, the field re-evaluated against the current target every step, and the stop rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.metrics import MetricParams
from baselines.runner import agent_metrics, run_episode
from swarm_env import SwarmSim, get_scenario
from swarm_env.config import ScenarioConfig, TargetPath
from swarm_env.targets import TargetMotion


def _offset(path: TargetPath, t: float, dim: int = 2) -> np.ndarray:
    motion = TargetMotion(path, dim)
    return motion.offset(np.array([t]), np.zeros((1, dim)), np.zeros(1, np.uint64), np.array([1]), 0.1)[0]


def test_line():
    # p(t) - p(0) = v t: (0.5, -0.2) * 2 s = (1, -0.4)
    np.testing.assert_allclose(_offset(TargetPath("line", velocity=(0.5, -0.2)), 2.0), [1.0, -0.4])


def test_circle_passes_through_the_start():
    path = TargetPath("circle", radius=2.0, speed=0.5)
    # angle a = 0.5 * pi = pi/2: (2 (cos a - 1), 2 sin a) = (-2, 2); a full turn (t = 4 pi) is back at 0.
    np.testing.assert_allclose(_offset(path, math.pi), [-2.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(_offset(path, 4 * math.pi), [0.0, 0.0], atol=1e-12)
    # Every point lies on the circle of radius 2 centred at (-2, 0).
    for t in np.linspace(0, 10, 7):
        assert np.linalg.norm(_offset(path, t) - [-2.0, 0.0]) == pytest.approx(2.0, rel=1e-12)


def test_lemniscate_figure_eight():
    path = TargetPath("lemniscate", radius=3.0, speed=1.0)
    # Gerono: (r sin a, r sin a cos a) at a = pi/4: (3/sqrt 2, 3/2) = (2.12132, 1.5)
    np.testing.assert_allclose(_offset(path, math.pi / 4), [3 / math.sqrt(2), 1.5], rtol=1e-12)
    # at a = pi it crosses the start again, at a = 3 pi / 2 it is the far lobe's tip (-3, 0)
    np.testing.assert_allclose(_offset(path, math.pi), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(_offset(path, 1.5 * math.pi), [-3.0, 0.0], atol=1e-12)


def test_waypoints_piecewise_linear_then_hold():
    path = TargetPath("waypoints", speed=1.0, waypoints=((0.0, 0.0), (3.0, 0.0), (3.0, 4.0)))
    # arc length s = t: at s = 2 on the first leg, at s = 5 two metres up the second, then held at (3, 4)
    np.testing.assert_allclose(_offset(path, 2.0), [2.0, 0.0])
    np.testing.assert_allclose(_offset(path, 5.0), [3.0, 2.0])
    np.testing.assert_allclose(_offset(path, 100.0), [3.0, 4.0])


def test_random_walk_is_seeded_and_has_the_stated_spread():
    path = TargetPath("random_walk", step_std=0.5)
    motion = TargetMotion(path, 2)
    B, steps, dt = 4000, 25, 0.1
    keys = np.arange(B, dtype=np.uint64) * np.uint64(7919) + np.uint64(1)

    def walk(k):
        off = np.zeros((len(k), 2))
        for n in range(1, steps + 1):
            off = motion.offset(np.full(len(k), n * dt), off, k, np.full(len(k), n), dt)
        return off

    a, b = walk(keys), walk(keys)
    np.testing.assert_array_equal(a, b)  # same keys, same walk
    assert not np.allclose(walk(keys + np.uint64(1)), a)
    # Variance after n steps: n * (step_std^2 dt) = 25 * 0.25 * 0.1 = 0.625 per axis; 4000 samples give a
    # standard error of about 0.625 * sqrt(2 / 4000) = 0.014, so 10 % is > 4 standard errors.
    assert a.var(axis=0) == pytest.approx([0.625, 0.625], rel=0.1)
    assert np.abs(a.mean(axis=0)).max() < 0.1


def test_path_vectors_must_match_the_dimension():
    with pytest.raises(ValueError, match="target_path.velocity"):
        ScenarioConfig(target_path=TargetPath("line", velocity=(1.0, 0.0, 0.0)))
    with pytest.raises(ValueError, match=r"target_path.waypoints\[1\]"):
        ScenarioConfig(target_path=TargetPath("waypoints", speed=1.0, waypoints=((0.0, 0.0), (1.0,))))
    with pytest.raises(ValueError, match="target_path.kind"):
        TargetPath("spiral")


def test_field_is_re_evaluated_against_the_moving_target():
    cfg = get_scenario("moving_target")
    sim = SwarmSim(cfg, 1)
    sim.reset([0])
    start_goal = np.asarray(cfg.goals[0])
    motion = TargetMotion(cfg.target_path, 2)
    for n in range(1, 31):
        sim.step(np.zeros((1, 1, 2)))
        expected = start_goal + motion.offset(np.array([n * cfg.dt]), None, sim.keys, sim.t, cfg.dt)[0]
        np.testing.assert_allclose(sim.goal[0, 0], expected, rtol=0, atol=1e-12)
        # the force the next step uses is the field at the current position against the current target
        np.testing.assert_allclose(sim.force, sim.field.force(sim.pos, sim.goal), rtol=0, atol=1e-12)
    assert np.linalg.norm(sim.goal[0, 0] - start_goal) > 0.5  # it really moved


def test_seed004_stop_rule_and_tracking_metrics():
    cfg = get_scenario("moving_target")
    ep = run_episode(cfg, "zero", 0)
    tol = cfg.goal_tolerance
    # The episode stops at the first step the distance to the target is under the threshold.
    assert ep.dist[-1] <= tol and np.all(ep.dist[:-1] > tol)
    per_agent = agent_metrics(ep, MetricParams(track_range=1.0))
    assert per_agent["stop_time"][0] == pytest.approx(ep.steps * cfg.dt)
    assert per_agent["stop_time"][0] == per_agent["time_to_goal"][0]
    within = np.sum(ep.dist[1:] <= 1.0) * cfg.dt
    assert per_agent["time_within_range"][0] == pytest.approx(within) and within > 0
    assert per_agent["mean_target_distance"][0] == pytest.approx(ep.dist.mean())
    # The target moved while the drone chased it: its recorded goal is not the start's.
    assert np.linalg.norm(ep.goal[-1, 0] - np.asarray(cfg.goals[0])) > 1.0
    assert per_agent["collisions_obstacle"][0] == 0


def test_free_edge_points_match_a_per_agent_search():
    """The batched search (shared candidates checked once per world) against a loop over agents: for each
    moving agent, the nearest of its own point and the points one gap either side of a parked agent that
    is at least ``gap`` from every parked agent; its own point if none is."""
    from swarm_env.perimeter import arc, free_edge_points, perimeter_coordinate, perimeter_point, snap_to_boundary

    rng = np.random.default_rng(4)
    for _ in range(60):
        B, N = int(rng.integers(1, 3)), int(rng.integers(1, 10))
        center, half = rng.uniform(-2, 2, (B, 1, 2)), rng.uniform(0.3, 3, (B, 1, 2))
        closest = center + rng.uniform(-1.2, 1.2, (B, N, 2)) * half
        parked, gap = rng.random((B, N)) < 0.6, float(rng.uniform(0.05, 1.0))
        got = free_edge_points(closest, center, half, parked, gap)
        for b in range(B):
            hx, hy = half[b, 0]
            per = 4 * (hx + hy)
            s = perimeter_coordinate(snap_to_boundary(closest[b] - center[b], hx, hy), hx, hy)
            for i in range(N):
                if parked[b, i]:
                    np.testing.assert_array_equal(got[b, i], closest[b, i])
                    continue
                cands = [s[i] % per] + [(s[j] + d) % per for d in (-gap, gap) for j in range(N) if parked[b, j]]
                ok = [c for c in cands if all(arc(c, s[j], per) >= gap - 1e-9 for j in range(N) if parked[b, j])]
                best = min(ok, key=lambda c: arc(c, s[i], per)) if ok else s[i]
                np.testing.assert_allclose(got[b, i], center[b, 0] + perimeter_point(best, hx, hy), atol=1e-9)
