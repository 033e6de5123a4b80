"""The generalising residual's training side: trap, clutter and swarm families, the goal-frame observer
(range scan, progress history, neighbours), the mixture VecEnv and a short mixture run of the CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.policies import SimPolicy
from swarm_env import SwarmEnv
from swarm_env.config import ObstacleSpec, ScenarioConfig
from swarm_env.sim import SwarmSim
from training import config as train_config
from training import families
from training import policy as trained
from training import train as cli
from training.evaluation import rollout
from training.mixture import Component, GainRanges, MixtureVecEnv
from training.observation import ObserverConfig, ResidualObserver, goal_frame, range_scan


# -- families ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("shape", families.TRAP_SHAPES)
def test_traps_hold_the_pure_field_and_stay_in_the_domain(shape):
    cfg, sampler = families.make_family(f"trap_{shape}")
    seeds = list(range(60))
    for s in seeds[:20]:
        layout = sampler(np.random.default_rng(s))
        pts = np.array([*layout.starts, *layout.goals])
        assert np.all(pts > 0.0) and np.all(pts < 30.0)
    # The tapf field alone is trapped in nearly every layout (the L's open side lets a few slide out).
    assert rollout(cfg, seeds, None, sampler)["success"].mean() <= 0.15


def test_trap_starts_inside_when_the_approach_is_negative():
    cfg, sampler = families.make_family("trap_U", {"approach": (-0.8, -0.3), "tilt": 0.0, "offset": 0.0})
    layout = sampler(np.random.default_rng(3))
    sim = SwarmSim(layout, 1)
    sim.reset([0])
    # Inside the U: walls on three sides within the trap's size, the open side towards -goal.
    _, e, _ = goal_frame(sim.pos, sim.goal)
    ranges = range_scan(sim, e, 4, 20.0)[0, 0]  # towards the goal, left, back, right
    assert ranges[0] < 4.0 and ranges[1] < 4.5 and ranges[3] < 4.5 and ranges[2] == 20.0


def test_clutter_leaves_the_field_alone_arriving_and_swarms_keep_their_counts():
    cfg, sampler = families.make_family("clutter")
    assert rollout(cfg, list(range(60)), None, sampler)["success"].mean() >= 0.9
    for name, n in (("swarm_own", 8), ("swarm_shared", 8)):
        cfg, sampler = families.make_family(name, {"n_agents": n})
        layout = sampler(np.random.default_rng(1))
        assert layout.n_agents == n and (layout.target_area is not None) == (name == "swarm_shared")
        starts = np.asarray(layout.starts)
        gaps = np.linalg.norm(starts[:, None] - starts[None], axis=-1) + np.eye(n) * 9
        assert gaps.min() > 0.5  # a lattice of 1 m spacing, jittered by at most 0.15 m per axis


def test_edge_parking_worlds_hold_part_of_the_swarm_that_the_teacher_parks():
    """swarm_edge (seed 000 case B's parking rule): eight agents from random bearings, some from one side, a
    target area's edge as goal, two circles between; the field alone leaves agents standing in 12 worlds where
    the shortest-path teacher (a map to each agent's sliding point of the edge) parks nearly all of them. The
    geodesic progress there is towards the area's boundary: in free space, the distance to the box."""
    from training.shortest_path import ShortestPathFollower
    from training.vec_env import SwarmVecEnv

    cfg, sampler = families.make_family("swarm_edge")
    layouts = [sampler(np.random.default_rng(seed)) for seed in range(12)]
    for layout in layouts:
        starts, area = np.asarray(layout.starts), layout.target_area
        assert layout.n_agents == 8 and len(layout.obstacles) == 2 and area is not None and area.mode == "edge"
        gaps = np.linalg.norm(starts[:, None] - starts[None], axis=-1) + np.eye(8) * 99
        assert gaps.min() >= 1.0 and np.all(np.abs(starts - area.center).max(axis=1) > area.half_extents[0] + 1)
    arrived = {}
    for name, policy in (("zero", None), ("shortest", ShortestPathFollower(replan_every=0))):
        sim = SwarmSim(cfg, 12, sampler=sampler)
        sim.reset(list(range(12)))
        if policy is not None:
            policy.reset_sim(sim)
        for _ in range(cfg.horizon):
            u = np.zeros(sim.pos.shape) if policy is None else policy.act_sim(sim)
            sim.step(np.clip(u, -cfg.u_max, cfg.u_max))
        arrived[name] = sim.arrived.mean()
    assert arrived["zero"] < 0.95 and arrived["shortest"] >= 0.98, arrived
    free, free_sampler = families.make_family("swarm_edge", {"n_circles": 0})
    env = SwarmVecEnv(free, 1, sampler=free_sampler, progress="geodesic")
    env.seed(3)
    env.reset()
    c, h = env.sim.area_center[0], env.sim.area_half[0]
    box = np.linalg.norm(np.maximum(np.abs(env.sim.pos[0] - c) - h, 0.0), axis=-1)
    # An 8-connected grid's paths are up to 8.2 % longer than the straight line off its axes and diagonals.
    assert np.all(env._geo_prev[0] >= box - 0.25) and np.all(env._geo_prev[0] <= 1.083 * box + 0.25)
    with pytest.raises(ValueError, match="ring"):
        families.make_family("swarm_edge", {"ring": (4.0, 9.0)})


def test_new_family_parameters_are_checked():
    with pytest.raises(ValueError, match="shape"):
        families.make_family("trap_U", {"shape": "Z"})
    with pytest.raises(ValueError, match="approach"):
        families.make_family("trap_V", {"approach": (-2.0, 1.0)})
    with pytest.raises(ValueError, match="n_obstacles"):
        families.make_family("clutter", {"n_obstacles": -1})


# -- the observer --------------------------------------------------------------------------------------
def _world(start, goal, obstacles, **kw):
    cfg = ScenarioConfig(starts=(tuple(start),), goals=(tuple(goal),), obstacles=tuple(obstacles), sigma=0.0, **kw)
    sim = SwarmSim(cfg, 1)
    sim.reset([0])
    return sim


def test_range_scan_measures_the_free_distance_to_a_wall():
    wall = ObstacleSpec("box", center=(8.0, 5.0), half_extents=(0.5, 5.5))
    sim = _world((3.0, 5.0), (15.0, 5.0), [wall], agent_radius=0.1)
    _, e, _ = goal_frame(sim.pos, sim.goal)
    r = range_scan(sim, e, 8, 10.0)[0, 0]
    # Towards the goal the wall's face is at x = 7.5: 4.5 m, less the agent's radius; behind, nothing.
    assert r[0] == pytest.approx(4.4, abs=0.02)
    assert r[4] == 10.0
    assert r[1] == pytest.approx(4.4 * math.sqrt(2), abs=0.05)  # 45 degrees, the same face


def test_range_scan_sees_parked_agents_only_when_asked():
    # Agent 1 sits on its goal 3 m ahead of agent 0 and parks; agent 2 moves 2 m to its left.
    cfg = ScenarioConfig(
        starts=((2.0, 5.0), (5.0, 5.0), (2.0, 7.0)), goals=((15.0, 5.0), (5.0, 5.0), (2.0, 15.0)),
        obstacles=(), sigma=0.0, agent_radius=0.1, arrived_repel=True,
    )  # fmt: skip
    sim = SwarmSim(cfg, 1)
    sim.reset([0])
    sim.set_positions(np.asarray(cfg.starts)[None])
    sim.arrived[0, 1] = True
    _, e, _ = goal_frame(sim.pos, sim.goal)
    plain, seen = range_scan(sim, e, 4, 10.0)[0, 0], range_scan(sim, e, 4, 10.0, parked=True)[0, 0]
    np.testing.assert_array_equal(plain, 10.0)
    # Ahead: the parked agent's centre less two radii (contact); to the left the moving agent is no obstacle.
    assert seen[0] == pytest.approx(3.0 - 0.2, abs=1e-9) and seen[1] == seen[2] == seen[3] == 10.0
    sim.arrived[0, 1] = False
    np.testing.assert_array_equal(range_scan(sim, e, 4, 10.0, parked=True)[0, 0], 10.0)
    with pytest.raises(ValueError, match="observer.parked"):
        ObserverConfig(parked=1)


def test_observation_is_invariant_to_turning_the_world():
    cfg = ObserverConfig(k_neighbors=0)
    theta = 0.7
    rot = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    centre = np.array([10.0, 10.0])

    def turned(p):
        return tuple((np.asarray(p) - centre) @ rot.T + centre)

    wall = dict(center=(12.0, 10.0), half_extents=(0.3, 2.0))
    a = _world((7.0, 10.5), (16.0, 10.0), [ObstacleSpec("box", **wall)], domain_low=(0, 0), domain_high=(20, 20))
    b = _world(
        turned((7.0, 10.5)),
        turned((16.0, 10.0)),
        [ObstacleSpec("box", center=turned(wall["center"]), half_extents=wall["half_extents"], angle=theta)],
        domain_low=(0, 0),
        domain_high=(20, 20),
    )
    fa, fb = ResidualObserver(cfg, 1, 1), ResidualObserver(cfg, 1, 1)
    fa.reset(a)
    fb.reset(b)
    for _ in range(15):
        np.testing.assert_allclose(fa.features(a), fb.features(b), atol=2e-4)
        ua = fa.to_world(a, np.array([[[0.5, 0.3]]]))
        ub = fb.to_world(b, np.array([[[0.5, 0.3]]]))
        np.testing.assert_allclose(ua[0, 0] @ rot.T, ub[0, 0], atol=1e-9)
        a.step(ua)
        b.step(ub)
        fa.push(a)
        fb.push(b)


def test_history_shows_progress_and_a_stall():
    cfg = ObserverConfig(rays=False, k_neighbors=0, lags=(5, 10))
    sim = _world((3.0, 5.0), (15.0, 5.0), [], speed_cap=2.0)
    obs = ResidualObserver(cfg, 1, 1)
    obs.reset(sim)
    hist = slice(7, 11)  # after the goal (2), field (3) and velocity (2) blocks
    assert np.all(obs.features(sim)[0, 0, hist] == 0.0)
    for _ in range(10):  # the field pulls at its 2 m/s cap towards the goal: progress along the frame's x
        sim.step(np.zeros((1, 1, 2)))
        obs.push(sim)
    f = obs.features(sim)[0, 0]
    assert f[7] == pytest.approx(1.0, abs=0.02) and abs(f[8]) < 1e-6 and f[11] == 1.0
    # Held in place by an opposing residual, the displacement over the lags falls to zero.
    for _ in range(10):
        sim.step(-sim.force)
        obs.push(sim)
    assert np.all(np.abs(obs.features(sim)[0, 0, hist]) < 1e-6)


def test_neighbours_appear_in_the_goal_frame_and_3d_is_refused():
    cfg = ScenarioConfig(starts=((5.0, 5.0), (5.0, 6.0)), goals=((15.0, 5.0), (15.0, 6.0)), sigma=0.0)
    sim = SwarmSim(cfg, 1)
    sim.reset([0])
    obs = ResidualObserver(ObserverConfig(rays=False, history=False, k_neighbors=2), 1, 2)
    obs.reset(sim)
    f = obs.features(sim)[0, 0]
    # Agent 0's neighbour is 1 m to its left (the goal along +x): (0, 1) / sensing radius, mask (1, 0).
    np.testing.assert_allclose(f[7:11], [0.0, 1.0 / cfg.sensing_radius, 0.0, 0.0], atol=1e-7)
    np.testing.assert_array_equal(f[11:13], [1.0, 0.0])
    with pytest.raises(ValueError, match="2-D only"):
        sim3 = SwarmSim(
            ScenarioConfig(
                dim=3,
                domain_low=(0, 0, 0),
                domain_high=(10, 10, 10),
                starts=((1.0, 1.0, 1.0),),
                goals=((9.0, 9.0, 9.0),),
            ),
            1,
        )
        ResidualObserver(ObserverConfig(), 1, 1).reset(sim3)
    with pytest.raises(ValueError, match="observer.n_rays"):
        ObserverConfig(n_rays=0)


# -- the mixture ---------------------------------------------------------------------------------------
def _mixture(seed=0):
    comps = [
        Component("trap_U", n_worlds=2, splits=2),
        Component("swarm_own", "hpf", n_worlds=1, splits=1, family_params={"n_agents": 3}),
    ]
    return MixtureVecEnv(comps, ObserverConfig(n_rays=8), mix_seed=seed)


def test_mixture_concatenates_its_worlds_and_is_reproducible():
    a, b = _mixture(), _mixture()
    assert a.num_envs == 2 + 3 and len(a.envs) == 3
    assert a.envs[0].config.field_params != a.envs[1].config.field_params  # two gain draws of one family
    assert {e.config.field for e in a.envs} == {"tapf", "hpf"}
    for env in (a, b):
        env.seed(5)
    oa, ob = a.reset(), b.reset()
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-1.0, 1.0, (a.num_envs, 2))
        a.step_async(act)
        b.step_async(act)
        (oa, ra, da, _), (ob, rb, db, _) = a.step_wait(), b.step_wait()
        np.testing.assert_array_equal(da, db)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, rb)
    assert oa.shape == (5, ObserverConfig(n_rays=8).obs_dim) and np.all(np.isfinite(oa))
    a.step_async(np.full((a.num_envs, 2), 9.0))
    with pytest.raises(ValueError, match="within"):
        a.step_wait()


def test_mixture_config_is_validated():
    cfg = cli.load_config(cli.Path(cli.__file__).parent / "configs" / "mix.toml")
    assert cfg.env.mixture and cfg.env.family == "" and cfg.env.observer["n_rays"] == 16
    with pytest.raises(ValueError, match="exactly one of family, scenario and mixture"):
        cli.apply_sets(cfg, ['env.family="cup"'])
    with pytest.raises(ValueError, match="mixture.field"):
        train_config.config_from_mapping({"env": {"family": "", "mixture": [{"family": "trap_U", "field": "grid"}]}})
    with pytest.raises(ValueError, match="observer"):
        train_config.config_from_mapping({"env": {"observer": {"n_rays": -3}}})


def test_a_3d_mixture_reads_the_envs_own_observation_and_dimensions_do_not_mix():
    from swarm_env.spaces import ObservationLayout

    cfg = cli.load_config(cli.Path(cli.__file__).parent / "configs" / "mix3d_dagger.toml")
    assert cfg.env.observer is None and [c["family"] for c in cfg.env.mixture] == ["cup3d", "swarm3d"]
    comps = [Component("cup3d", n_worlds=2, splits=1), Component("swarm3d", n_worlds=1, splits=1)]
    venv = MixtureVecEnv(comps, None, gains=GainRanges(u_max=(1.5, 1.5)))
    assert venv.dim == 3 and venv.num_envs == 2 + 8
    venv.seed(1)
    obs = venv.reset()
    assert obs.shape == (10, ObservationLayout(3, 4, 4).size) and np.all(np.isfinite(obs))
    mixed = {"env": {"family": "", "mixture": [{"family": "cup3d"}, {"family": "trap_U"}]}}
    with pytest.raises(ValueError, match="mixes 2-D and 3-D families"):
        train_config.config_from_mapping(mixed)
    with pytest.raises(ValueError, match="needs one u_max"):
        MixtureVecEnv([Component("cup3d", n_worlds=2, splits=2)], None, gains=GainRanges(u_max=(1.0, 1.5)))
    seen = {"env": {"family": "", "mixture": [{"family": "swarm3d"}], "observer": {"n_rays": 8}}}
    with pytest.raises(ValueError, match="env.observer is 2-D only"):
        train_config.config_from_mapping(seen)


def test_a_mixture_keeps_its_progress_and_refuses_a_single_familys_settings():
    """``env.progress`` reaches every component env (a 3-D mixture's ``euclidean`` builds no distance maps for its
    reward); ``env.field``, ``env.overrides``, ``env.family_params`` and ``env.n_worlds`` belong to a component and
    are refused by name at the env's level, where they would reach no world; so is the RLlib backend."""
    from training.builders import make_vec_env

    comps = [{"family": "cup3d", "n_worlds": 2, "splits": 1}, {"family": "swarm3d", "n_worlds": 1, "splits": 1}]
    for progress, maps in (("euclidean", False), ("geodesic", True)):
        env = {"family": "", "mixture": comps, "gains": {"u_max": [1.5, 1.5]}, "progress": progress}
        venv = make_vec_env(train_config.config_from_mapping({"env": env}).env)
        assert [e.progress for e in venv.envs] == [progress] * 2
        assert all((e.geo is not None) == maps for e in venv.envs), progress
        venv.seed(0)
        obs = venv.reset()
        venv.step_async(np.zeros((venv.num_envs, 3)))
        _, reward, _, _ = venv.step_wait()
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    settings = (("field", "hpf"), ("overrides", {"u_max": 1.0}), ("family_params", {"n_agents": 4}), ("n_worlds", 8))
    for name, value in settings:
        bad = {"env": {"family": "", "mixture": [{"family": "trap_U"}], name: value}}
        with pytest.raises(ValueError, match=rf"env\.{name} = .*\(env\.mixture\[i\]\.{name}"):
            train_config.config_from_mapping(bad)
    cfg = cli.load_config(cli.Path(cli.__file__).parent / "configs" / "mix_dagger_path_cancel.toml")
    with pytest.raises(ValueError, match="env.field"):
        cli.apply_sets(cfg, ['env.field="hpf"'])
    # RLlib's env is one family or scenario: a mixture is refused by name there, not deep in a Ray env runner.
    with pytest.raises(ValueError, match="env.mixture runs with train.backend 'sb3' only"):
        cli.apply_sets(cfg, ['imitation.teacher=""', 'train.backend="rllib"'])


def test_gain_ranges_widen_the_draws_and_the_defaults_draw_as_before():
    from training.mixture import field_gains

    # The defaults draw u_max and then the field's three gains, as configs written before the ranges did.
    rng, legacy = np.random.default_rng(3), np.random.default_rng(3)
    g = field_gains("tapf", rng)
    assert g["u_max"] == legacy.uniform(1.0, 1.5)
    assert [g["field_params"][k] for k in ("k_att", "k_rep", "d0")] == [
        legacy.uniform(0.3, 1.0),
        legacy.uniform(0.5, 2.0),
        legacy.uniform(0.7, 1.5),
    ]
    assert g["field_params"]["att_cap"] == 2.0 and rng.uniform() == legacy.uniform()
    wide = GainRanges(u_max=(1.0, 2.0), att_cap=(0.8, 2.0))
    draws = [field_gains("tapf", np.random.default_rng(k), wide) for k in range(200)]
    u = np.array([d["u_max"] for d in draws])
    cap = np.array([d["field_params"]["att_cap"] for d in draws])
    assert u.min() >= 1.0 and u.max() <= 2.0 and u.max() > 1.9 and cap.min() < 0.9 and cap.max() > 1.9
    env = MixtureVecEnv([Component("trap_U", n_worlds=2, splits=2)], ObserverConfig(n_rays=8), gains=wide)
    assert env.action_space.high[0] == np.float32(2.0)  # the box is the widest u_max
    for bad, where in (({"u_max": [2.0, 1.0]}, "gains.u_max"), ({"att_cap": "x"}, "att_cap"),
                       ({"u_max": [0.0, 1.0]}, "gains.u_max"), ({"cap": [1, 2]}, "unknown")):  # fmt: skip
        with pytest.raises(ValueError, match=where):
            train_config.config_from_mapping({"env": {"family": "", "mixture": [{"family": "trap_U"}], "gains": bad}})
    with pytest.raises(ValueError, match="env.gains applies to a mixture only"):
        train_config.config_from_mapping({"env": {"gains": {"u_max": [1.0, 2.0]}}})


def test_authority_input_saturates_at_the_speed_cap():
    # single_robot: u_max 1 m/s over a 0.2 m/s cap. Past the cap a wider box adds nothing the cap lets
    # through, so the input reads 1, inside the range the policy trained on, not 5.
    from swarm_env.scenarios import get_scenario

    for name, expected in (("single_robot", 1.0), ("hpf_area", 0.5)):
        sim = SwarmSim(get_scenario(name))
        sim.reset(seeds=[0])
        obs = ResidualObserver(ObserverConfig(n_rays=4), 1, sim.N)
        obs.reset(sim)
        assert np.all(obs.features(sim)[..., 1] == np.float32(expected))


def test_short_mixture_run_reloads_with_its_observer(tmp_path):
    out = tmp_path / "run"
    args = [
        "--config", str(cli.Path(cli.__file__).parent / "configs" / "mix.toml"),
        "--out", str(out), "--total-steps", "2000", "--no-progress",
        "--set", 'env.mixture=[{family="trap_U", n_worlds=2, splits=1}, {family="clutter", field="hpf", n_worlds=2}]',
        "--set", "ppo.n_steps=32", "--set", "ppo.batch_size=64", "--set", "ppo.n_epochs=1",
        "--set", "eval.episodes=4", "--set", "eval.validation_episodes=4", "--set", "eval.validate_every=1000",
        "--set", 'eval.easy=["apf_vs_nf_a", "sphere3d_single"]', "--set", "eval.easy_episodes=1",
    ]  # fmt: skip
    assert cli.main(args) == 0
    import json

    result = json.loads((out / "eval.json").read_text())
    assert set(result["families"]) == {"trap_U/tapf", "clutter/hpf"}
    assert "skipped" in result["easy"]["sphere3d_single"] and "learned" in result["easy"]["apf_vs_nf_a"]
    policy = trained.load(out)
    assert isinstance(policy, SimPolicy) and policy.actor.config.n_rays == 16
    env = SwarmEnv("swarm4_point")
    observations, _ = env.reset(seed=0)
    policy.reset(env, 0)
    for _ in range(3):
        actions = policy.act(observations)
        assert set(actions) == set(observations)
        assert all(env.action_space(a).contains(u) for a, u in actions.items())
        observations, *_ = env.step(actions)
    with pytest.raises(ValueError, match="2-D only"):
        policy.reset(SwarmEnv("sphere3d_single"), 0)
    # The input ablation: the same model with blocks shown empty; unknown blocks are refused.
    blanked = trained.load(f"{out}#blank=rays+neighbors")
    assert blanked.actor.blank == ("rays", "neighbors")
    with pytest.raises(ValueError, match="unknown block"):
        trained.load(f"{out}#blank=eyes")
    with pytest.raises(ValueError, match="unknown block"):  # its rays never saw parked agents
        trained.load(f"{out}#blank=parked")


def test_blanked_blocks_show_an_empty_world():
    wall = ObstacleSpec("box", center=(6.0, 5.0), half_extents=(0.5, 3.0))
    cfg = ScenarioConfig(starts=((3.0, 5.0), (3.0, 6.0)), goals=((15.0, 5.0), (15.0, 6.0)), obstacles=(wall,))
    sim = SwarmSim(cfg, 1)
    sim.reset([0])
    obs = ResidualObserver(ObserverConfig(n_rays=8, k_neighbors=2), 1, 2)
    obs.reset(sim)
    for _ in range(5):
        sim.step(np.zeros((1, 2, 2)))
        obs.push(sim)
    f = obs.features(sim)
    blocks = obs.config.blocks()
    assert set(blocks) == {"rays", "history", "neighbors"} and blocks["rays"] == slice(7, 15)
    assert f[..., blocks["rays"]].min() < 1.0 and np.abs(f[..., blocks["neighbors"]]).max() > 0
    b = obs.blank(f, ("rays", "neighbors"))
    assert np.all(b[..., blocks["rays"]] == 1.0) and np.all(b[..., blocks["neighbors"]] == 0.0)
    np.testing.assert_array_equal(b[..., blocks["history"]], f[..., blocks["history"]])


# -- the shipped model ---------------------------------------------------------------------------------
MODEL = cli.Path(cli.__file__).parent / "models" / "mix"
#: The shipped model measured +66 and +72 points on these families over 200 seeds (its eval.md).
TRAP_GAIN = 0.35


def test_shipped_mixture_model_frees_traps_and_leaves_clutter_alone():
    policy = trained.load(MODEL)
    seeds = list(range(24))
    for family, gain in (("trap_V", TRAP_GAIN), ("trap_L", TRAP_GAIN)):
        cfg, sampler = families.make_family(family)
        zero = rollout(cfg, seeds, None, sampler)["success"].mean()
        learned = rollout(cfg, seeds, policy, sampler)["success"].mean()
        assert learned >= zero + gain, (family, zero, learned)
    cfg, sampler = families.make_family("clutter")
    zero, learned = (rollout(cfg, seeds, act, sampler) for act in (None, policy))
    assert learned["success"].mean() >= zero["success"].mean() - 0.05
    assert learned["collisions"].sum() <= zero["collisions"].sum() + 1
