"""The compiled kernels against their numpy reference: closest points, sphere tracing, Khatib repulsion, noise,
obstacle observations, and whole trajectories of every registered scenario, equal bit for bit on both paths."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys

import numpy as np
import pytest

from swarm_env import geometry, jit, noise, observation_rows
from swarm_env.config import ObstacleSpec, ScenarioConfig, obstacles_from_specs
from swarm_env.fields import _common
from swarm_env.fields._common import khatib_force
from swarm_env.geometry import Obstacles, closest_point, free_distance
from swarm_env.scenarios import get_scenario, scenario_names
from swarm_env.sim import SwarmSim

SPECS_2D = (
    ObstacleSpec("circle", center=(0.0, 0.0), radius=1.0),
    ObstacleSpec("box", center=(4.0, 0.0), half_extents=(1.0, 0.5)),
    ObstacleSpec("box", center=(0.0, 4.0), half_extents=(1.0, 1.0), angle=np.pi / 4),
    ObstacleSpec("polygon", vertices=((6.0, 4.0), (8.0, 4.0), (7.0, 6.0))),
    ObstacleSpec("polygon", vertices=((-5.0, -5.0), (-3.0, -5.0), (-3.0, -3.0), (-5.0, -3.0))),
)
SPECS_3D = (
    ObstacleSpec("sphere", center=(0.0, 0.0, 0.0), radius=1.0),
    ObstacleSpec("box", center=(3.0, 0.0, 1.0), half_extents=(1.0, 0.5, 0.7), angle=0.4),
    ObstacleSpec("box", center=(-3.0, 2.0, 0.0), half_extents=(0.5, 0.5, 0.5)),
)


@pytest.fixture(autouse=True)
def kernel_calls(monkeypatch) -> dict[str, int]:
    """Counts the calls of every compiled kernel, so each test can show that its kernel ran; the compiled path
    is on whatever SWARM_APF_JIT says, so that these tests compare both paths in every run."""
    monkeypatch.setattr(jit, "_enabled", True)
    calls: dict[str, int] = {}
    for module, name in [
        (geometry, "_closest_kernel"),
        (geometry, "_trace_kernel"),
        (_common, "_khatib_force_kernel"),
        (noise, "_uniform_kernel"),
        (observation_rows, "obstacle_obs_kernel"),
    ]:
        monkeypatch.setattr(module, name, _counted(getattr(module, name), name, calls))
    return calls


def _counted(fn, name: str, calls: dict[str, int]):
    def spy(*args):
        calls[name] = calls.get(name, 0) + 1
        return fn(*args)

    return spy


def _both(fn):
    """``fn()`` on the compiled path and on the numpy path."""
    fast = fn()
    with jit.disabled():
        ref = fn()
    return fast, ref


def _points(rng: np.random.Generator, specs, shape: tuple[int, ...]) -> np.ndarray:
    """Random points around the obstacles plus the awkward ones: centres (ties between faces, a sphere's
    degenerate direction) and points on a box face."""
    dim = len(specs[0].center)
    q = rng.uniform(-6.0, 9.0, size=(*shape, dim))
    flat = q.reshape(-1, dim)
    centres = [np.asarray(s.center) for s in specs if s.center]
    flat[: len(centres)] = centres
    flat[len(centres)] = np.asarray(specs[1].center) + np.asarray(specs[1].half_extents) * np.eye(dim)[0]
    return q


@pytest.mark.parametrize("specs", [SPECS_2D, SPECS_3D], ids=["2d", "3d"])
@pytest.mark.parametrize("shape", [(200,), (3, 70), (2, 3, 40)], ids=["P", "BP", "B2P"])
def test_closest_point_equals_reference_for_one_layout(specs, shape, rng, kernel_calls):
    obs = obstacles_from_specs(specs, len(specs[0].center))
    q = _points(rng, specs, shape)
    (c1, s1), (c0, s0) = _both(lambda: closest_point(q, obs))
    np.testing.assert_array_equal(c1, c0)
    np.testing.assert_array_equal(s1, s0)
    assert c1.shape == (*shape, obs.count, q.shape[-1])
    assert kernel_calls == {"_closest_kernel": 1}


@pytest.mark.parametrize("specs", [SPECS_2D, SPECS_3D], ids=["2d", "3d"])
def test_closest_point_equals_reference_for_per_world_and_broadcast_layouts(specs, rng, kernel_calls):
    dim = len(specs[0].center)
    base = obstacles_from_specs(specs, dim)
    # per-world layouts: every world's obstacles moved and scaled differently
    shifts = rng.uniform(-1.0, 1.0, size=(4, dim))
    worlds = [
        Obstacles(
            base.sphere_center + s,
            base.sphere_radius * (1 + 0.1 * w),
            base.box_center - s,
            base.box_half,
            base.box_rot,
            base.poly_vertices + s[:2] if dim == 2 else base.poly_vertices,
        )
        for w, s in enumerate(shifts)
    ]
    q = _points(rng, specs, (4, 50))
    for layout in (Obstacles.stack(worlds), base.broadcast_to_worlds(4)):
        (c1, s1), (c0, s0) = _both(lambda layout=layout: closest_point(q, layout))
        np.testing.assert_array_equal(c1, c0)
        np.testing.assert_array_equal(s1, s0)
    assert kernel_calls == {"_closest_kernel": 2}


def test_closest_point_with_no_obstacles_and_float32_points(rng):
    q32 = rng.uniform(-5, 5, size=(30, 2)).astype(np.float32)
    obs = obstacles_from_specs(SPECS_2D, 2)
    (c1, s1), (c0, s0) = _both(lambda: closest_point(q32, obs))
    np.testing.assert_array_equal(s1, s0)
    np.testing.assert_array_equal(c1, c0)
    (c1, s1), _ = _both(lambda: closest_point(q32, Obstacles.empty(2)))
    assert c1.shape == (30, 0, 2) and s1.shape == (30, 0)


@pytest.mark.parametrize("specs", [SPECS_2D, SPECS_3D], ids=["2d", "3d"])
def test_free_distance_equals_reference(specs, rng, kernel_calls):
    """Rays from random points (some inside obstacles), per-ray and scalar limits, one layout shared by the worlds
    and one per world: the same distances on both paths, the traces that stop early included."""
    dim = len(specs[0].center)
    base = obstacles_from_specs(specs, dim)
    origin = _points(rng, specs, (3, 60))
    direction = rng.normal(size=origin.shape)
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    limits = (rng.uniform(0.0, 15.0, size=(3, 60)), 12.0)
    layouts = (base, base.broadcast_to_worlds(3), Obstacles.stack([base, base, base]))
    for layout, limit, steps in itertools.product(layouts, limits, (3, 40)):
        t1, t0 = _both(lambda a=(limit, layout, steps): free_distance(origin, direction, a[0], a[1], 0.1, a[2]))
        np.testing.assert_array_equal(t1, t0)
        assert t1.shape == (3, 60) and np.all((t1 >= 0) & (t1 <= np.broadcast_to(limit, t1.shape)))
    assert kernel_calls == {"_trace_kernel": 12}
    assert np.any(t1 == 0.0) and np.any(t1 == 12.0) and np.any((t1 > 0) & (t1 < 12.0))


def test_free_distance_without_obstacles_is_the_limit():
    limit = np.array([[1.0, 2.5]])
    t = free_distance(np.zeros((1, 2, 2)), np.ones((1, 2, 2)) / np.sqrt(2), limit, Obstacles.empty(2), 0.1, 10)
    np.testing.assert_array_equal(t, limit)


@pytest.mark.parametrize("specs", [SPECS_2D, SPECS_3D], ids=["2d", "3d"])
def test_khatib_force_equals_reference(specs, rng, kernel_calls):
    dim = len(specs[0].center)
    obs = obstacles_from_specs(specs, dim)
    q = _points(rng, specs, (5, 80))  # some inside obstacles (the floor), some at their centres
    f1, f0 = _both(lambda: khatib_force(q, obs, 1.3, 1.5, 1e-3))
    np.testing.assert_array_equal(f1, f0)
    assert np.all(np.isfinite(f1)) and np.any(f1 != 0.0)
    many = obstacles_from_specs(specs * 4, dim)  # 12-20 obstacles: a long sum, still in the same order
    f1, f0 = _both(lambda: khatib_force(q, many, 1.3, 1.5, 1e-3))
    np.testing.assert_array_equal(f1, f0)
    assert kernel_calls["_khatib_force_kernel"] == 2


def test_noise_equals_reference(kernel_calls):
    keys = np.random.default_rng(7).integers(0, 2**63, size=33, dtype=np.uint64)
    steps = np.arange(33, dtype=np.int64) * 1000
    z1, z0 = _both(lambda: noise.gaussian(keys, steps, (5, 3), stream=2))
    np.testing.assert_array_equal(z1, z0)
    assert z1.shape == (33, 5, 3)
    assert kernel_calls == {"_uniform_kernel": 1}


@pytest.mark.parametrize("k_obstacles", [1, 3, 8])
def test_obstacle_observations_equal_reference(k_obstacles, kernel_calls):
    # Two equal circles at equal distance from the agents on their bisector: a tie, kept in obstacle order.
    specs = (
        ObstacleSpec("circle", center=(5.0, 3.0), radius=1.0),
        ObstacleSpec("circle", center=(5.0, 7.0), radius=1.0),
        ObstacleSpec("box", center=(12.0, 5.0), half_extents=(1.0, 2.0), angle=0.3),
        ObstacleSpec("polygon", vertices=((15.0, 15.0), (17.0, 15.0), (16.0, 17.0))),
    )
    grid = np.stack(np.meshgrid(np.arange(1.0, 19.0, 2.5), np.arange(1.0, 19.0, 2.5)), -1).reshape(-1, 2)
    free = grid[closest_point(grid, obstacles_from_specs(specs, 2))[1].min(axis=-1) > 0.5]
    starts = [(2.0, 5.0), (8.0, 5.0)] + [tuple(p) for p in free[:10]]
    cfg = ScenarioConfig(
        starts=tuple(starts),
        goals=((18.0, 18.0),) * 12,
        obstacles=specs,
        k_obstacles=k_obstacles,
        sensing_radius=6.0,
        sigma=0.0,
    )

    def observe():
        sim = SwarmSim(cfg, 2)
        sim.reset([0, 1])
        return sim.observe()

    o1, o0 = _both(observe)
    np.testing.assert_array_equal(o1, o0)
    assert kernel_calls["obstacle_obs_kernel"] == 1


def _assert_same_trajectory(cfg: ScenarioConfig, seeds: list[int], steps: int, u_scale: float) -> None:
    """Positions, observations, rewards and contacts of ``steps`` steps with random inputs, equal on both paths."""

    def run():
        sim = SwarmSim(cfg, len(seeds))
        sim.reset(seeds)
        rng = np.random.default_rng(0)
        out = []
        for _ in range(steps):
            res = sim.step(rng.uniform(-1.0, 1.0, size=(sim.B, sim.N, sim.dim)) * u_scale)
            out.append((sim.pos.copy(), sim.observe(), res.reward, res.collisions_obstacle))
        return out

    fast, ref = _both(run)
    for a, b in zip(fast, ref, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("name", scenario_names())
def test_whole_trajectories_equal_reference(name):
    """40 steps of every registered scenario, 3 worlds, random inputs: positions, observations, rewards."""
    cfg = get_scenario(name)
    _assert_same_trajectory(cfg, seeds=[1, 2, 3], steps=40, u_scale=cfg.u_max)


def test_large_swarm_trajectory_equals_reference():
    """300 agents in one world (cell lists compiled, KD-tree in numpy), agent repulsion and observations on."""
    grid = np.stack(np.meshgrid(np.arange(15) * 1.3 + 1.0, np.arange(20) * 1.3 + 1.0), -1).reshape(-1, 2)
    cfg = ScenarioConfig(
        domain_low=(0.0, 0.0),
        domain_high=(40.0, 40.0),
        starts=tuple(map(tuple, grid)),
        goals=tuple(map(tuple, grid[::-1] + 10.0)),
        obstacles=(ObstacleSpec("circle", center=(30.0, 8.0), radius=2.0),),
        agent_repulsion=0.5,
        sigma=0.05,
        k_neighbors=6,
        sensing_radius=3.0,
    )

    assert SwarmSim(cfg, 1)._neighbors().large_swarm  # the large-swarm path
    _assert_same_trajectory(cfg, seeds=[4], steps=15, u_scale=0.0)


def test_environment_variable_selects_the_numpy_path():
    code = "from swarm_env import jit; print(jit.enabled())"
    env = {**os.environ, "SWARM_APF_JIT": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    env["SWARM_APF_JIT"] = "1"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"
    env["SWARM_APF_JIT"] = "maybe"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode != 0 and "SWARM_APF_JIT must be one of" in out.stderr and "'maybe'" in out.stderr
