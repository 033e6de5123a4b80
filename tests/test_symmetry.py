"""The cube's symmetries (``training.symmetry``): the env's physics turns with them, and a student fitted with
them on one orientation acts right in the others."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_env.config import ObstacleSpec, ScenarioConfig
from swarm_env.sim import SwarmSim
from swarm_env.spaces import ObservationLayout
from training import families
from training.imitation import ImitationSection
from training.observation import ObserverConfig
from training.symmetry import Turns, cube_turns, mirror_turns, signed_permutations
from training.vec_env import SwarmVecEnv

LOW, HIGH = np.zeros(3), np.full(3, 14.0)
MID = 0.5 * (LOW + HIGH)


def test_the_group_has_every_signed_permutation_once_and_the_identity_first():
    perm, sign = signed_permutations(3)
    assert perm.shape == sign.shape == (48, 3)
    assert len({(tuple(p), tuple(s)) for p, s in zip(perm, sign, strict=True)}) == 48
    assert tuple(perm[0]) == (0, 1, 2) and tuple(sign[0]) == (1.0, 1.0, 1.0)
    assert signed_permutations(2)[0].shape == (8, 2)


def _turn_point(p, perm, sign):
    q = np.asarray(p, float) - MID
    return tuple(sign * q[perm] + MID)


def _world(perm=(0, 1, 2), sign=(1.0, 1.0, 1.0)) -> ScenarioConfig:
    """Two agents, a sphere and two axis-aligned boxes in a 14 m cube, the whole world turned by one signed
    permutation about the centre; no noise (its samples are drawn per axis and do not turn)."""
    perm, sign = np.asarray(perm), np.asarray(sign)
    turn = lambda p: _turn_point(p, perm, sign)  # noqa: E731
    boxes = (((6.0, 7.0, 7.5), (0.3, 2.0, 1.5)), ((9.0, 4.0, 6.0), (1.0, 0.4, 2.5)))
    return ScenarioConfig(
        dim=3,
        domain_low=tuple(LOW),
        domain_high=tuple(HIGH),
        starts=(turn((2.0, 7.2, 7.4)), turn((3.0, 5.0, 9.0))),
        goals=(turn((12.0, 7.0, 7.0)), turn((11.0, 9.0, 4.0))),
        obstacles=(
            ObstacleSpec("sphere", center=turn((8.0, 9.0, 8.0)), radius=1.0),
            *(ObstacleSpec("box", center=turn(c), half_extents=tuple(np.asarray(h)[perm])) for c, h in boxes),
        ),
        sigma=0.0,
        agent_repulsion=0.3,
        k_neighbors=1,
        k_obstacles=2,
        sensing_radius=6.0,
        u_max=1.5,
        horizon=200,
    )


@pytest.mark.parametrize("g", [5, 17, 30, 47])
def test_a_turned_world_observes_the_turned_observation_step_by_step(g):
    """The world turned by element g, stepped with the turned residuals, observes at every step what the turns
    make of the plain world's observation: every vector block turns, the masks stay."""
    perm, sign = signed_permutations(3)
    plain, turned = SwarmSim(_world(), 1), SwarmSim(_world(perm[g], sign[g]), 1)
    plain.reset([0])
    turned.reset([0])
    turns = Turns.of(ObservationLayout.of(plain.config))
    rng = np.random.default_rng(g)
    gs = np.full(2, g)
    for _ in range(60):
        obs, obs_t = plain.observe()[0], turned.observe()[0]
        np.testing.assert_allclose(obs_t, turns.observations(obs, gs), atol=2e-5)
        u = rng.uniform(-1.5, 1.5, (2, 3)).astype(np.float32)
        plain.step(u[None].astype(float))
        turned.step(turns.actions(u, gs)[None].astype(float))
    assert np.linalg.norm(plain.pos[0, 0] - plain.config.starts[0]) > 1.0  # the agents moved


def _fit(section: ImitationSection, x: np.ndarray, y: np.ndarray, turns: Turns | None):
    import torch as th
    from stable_baselines3 import PPO

    from training.imitation import _regress

    th.manual_seed(0)
    cfg, sampler = families.make_family("cup3d")
    env = SwarmVecEnv(cfg, 1, sampler=sampler)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [64, 64]}, seed=0, device="cpu")
    optim = th.optim.Adam(model.policy.parameters(), lr=section.learning_rate)
    _regress(model.policy, optim, x, y, section, np.random.default_rng(0), turns=turns)
    return model.policy


def test_a_student_fitted_with_the_turns_heads_for_goals_in_directions_it_never_saw():
    """Labels that head for the goal at 1.5 m/s from goals all straight along +x: with the turns the student heads
    for goals straight along -z too; without them it has only ever seen +x, and keeps heading there."""
    import torch as th

    from training.imitation import policy_mean

    cfg, sampler = families.make_family("cup3d")
    layout = ObservationLayout.of(SwarmVecEnv(cfg, 1, sampler=sampler).sim.config)
    rng = np.random.default_rng(1)

    def observations(direction, n):
        x = np.zeros((n, layout.size), np.float32)
        x[:, layout.position] = rng.uniform(-0.5, 0.5, (n, 3))
        off = direction * rng.uniform(2.0, 8.0, (n, 1))
        x[:, layout.to_goal] = off
        return x, (1.5 * off / np.linalg.norm(off, axis=1, keepdims=True)).astype(np.float32)

    x, y = observations(np.array([1.0, 0.0, 0.0]), 4000)
    test_x, test_y = observations(np.array([0.0, 0.0, -1.0]), 200)
    section = ImitationSection(teacher="shortest", epochs=30, batch_size=500, learning_rate=3e-3, symmetry="cube")
    turns = Turns.of(layout)
    cosines = {}
    for name, t in (("turned", turns), ("plain", None)):
        policy = _fit(section, x, y, t)
        with th.no_grad():
            a = policy_mean(policy, th.as_tensor(test_x)).numpy()
        cosines[name] = float(np.mean(np.sum(a * test_y, axis=1) / np.linalg.norm(a, axis=1) / 1.5))
    assert cosines["turned"] > 0.9 and cosines["plain"] < 0.5, cosines


def test_the_turns_refuse_the_residual_observer_and_a_domain_that_is_no_cube():
    cfg, sampler = families.make_family("trap_U")
    with pytest.raises(ValueError, match="needs the env's own observation"):
        cube_turns([SwarmVecEnv(cfg, 1, sampler=sampler, observer=ObserverConfig(n_rays=8))])
    flat = _world().replace(domain_high=(14.0, 14.0, 10.0))
    with pytest.raises(ValueError, match=r"cube-shaped domain .* spans \(14.0, 14.0, 10.0\)"):
        cube_turns([SwarmVecEnv(flat, 1)])
    with pytest.raises(ValueError, match="imitation.symmetry must be one of"):
        ImitationSection(teacher="shortest", symmetry="sphere")


def _mirror_world(flip: bool) -> ScenarioConfig:
    """Five agents (four neighbours each), a box wall at an angle and a circle in 2-D, mirrored (y -> 14 - y) when
    ``flip``; no noise."""
    fy = (lambda p: (p[0], 14.0 - p[1])) if flip else (lambda p: tuple(p))  # noqa: E731
    s = -1.0 if flip else 1.0
    return ScenarioConfig(
        dim=2,
        domain_low=(0.0, 0.0),
        domain_high=(14.0, 14.0),
        starts=(fy((2.0, 6.0)), fy((2.5, 8.0)), fy((3.5, 5.0)), fy((3.0, 7.0)), fy((1.5, 4.5))),
        goals=(fy((12.0, 7.5)), fy((11.0, 4.0)), fy((12.0, 10.0)), fy((10.0, 12.0)), fy((12.5, 2.0))),
        obstacles=(
            ObstacleSpec("box", center=fy((7.0, 7.0)), half_extents=(0.3, 2.5), angle=s * 0.4),
            ObstacleSpec("circle", center=fy((9.0, 3.5)), radius=0.8),
        ),
        sigma=0.0,
        agent_repulsion=0.3,
        sensing_radius=6.0,
        u_max=1.5,
        horizon=200,
    )


@pytest.mark.parametrize(
    "observer", [ObserverConfig(n_rays=12, ray_range=6.0), ObserverConfig(n_rays=7, velocity=False)]
)
def test_a_mirrored_world_observes_the_mirrored_goal_frame_observation(observer):
    """The world mirrored across a line, stepped with the mirrored goal-frame actions, observes at every step the
    mirror of the plain world's residual observation: the across components flip and the rays reverse."""
    plain = SwarmVecEnv(_mirror_world(False), 1, observer=observer)
    mirrored = SwarmVecEnv(_mirror_world(True), 1, observer=observer)
    turns = mirror_turns([plain])
    assert len(turns) == 2
    obs, obs_m = plain.reset(), mirrored.reset()
    rng = np.random.default_rng(3)
    one = np.ones(5, np.intp)
    for _ in range(80):
        np.testing.assert_allclose(obs_m, turns.observations(obs, one), atol=2e-5)
        np.testing.assert_array_equal(turns.observations(obs, 0 * one), obs)
        a = rng.uniform(-1.5, 1.5, (5, 2)).astype(np.float32)
        obs = plain.step(a)[0]
        obs_m = mirrored.step(turns.actions(a, one))[0]
    assert np.linalg.norm(plain.sim.pos[0, 0] - np.array([2.0, 6.0])) > 1.0  # the agents moved


def test_the_mirror_refuses_the_world_frame_observation_and_the_heading_block():
    cfg, sampler = families.make_family("trap_U")
    with pytest.raises(ValueError, match="needs the residual observer's goal frame"):
        mirror_turns([SwarmVecEnv(cfg, 1, sampler=sampler)])
    with pytest.raises(ValueError, match="observer.heading"):
        mirror_turns([SwarmVecEnv(cfg, 1, sampler=sampler, observer=ObserverConfig(n_rays=8, heading=True))])
    envs = [SwarmVecEnv(cfg, 1, sampler=sampler, observer=ObserverConfig(n_rays=n)) for n in (8, 16)]
    with pytest.raises(ValueError, match="observers differ"):
        mirror_turns(envs)
