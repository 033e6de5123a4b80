"""DAgger from the shortest-path teacher (``training.imitation``): labels, maps, config and a short run."""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from swarm_env.sim import SwarmSim
from training import config as train_config
from training import families
from training import policy as trained
from training import train as cli
from training.evaluation import rollout
from training.imitation import ImitationSection, Teacher
from training.observation import ObserverConfig, ResidualObserver
from training.shortest_path import ShortestPathFollower
from training.vec_env import SwarmVecEnv

SLOW_SCALE = float(os.environ.get("SWARM_SLOW_SCALE", "1"))


def _trap_env(n_worlds=4):
    cfg, sampler = families.make_family("trap_U")
    env = SwarmVecEnv(cfg, n_worlds, sampler=sampler, observer=ObserverConfig(n_rays=8))
    env.seed(7)
    env.reset()
    return env


def test_teacher_labels_turn_back_into_the_followers_residual():
    env = _trap_env()
    teacher = Teacher(env, margin=0.4)
    labels = teacher.labels().reshape(env.B, env.N, 2).astype(float)
    world = ShortestPathFollower(margin=0.4)
    world.reset_sim(env.sim)
    u = world.act_sim(env.sim)
    inside = np.all(np.abs(labels) < env.action_space.high[0] - 1e-6, axis=-1)
    assert inside.any() and np.abs(u).max() > 0.1
    back = env.observer.to_world(env.sim, labels)
    np.testing.assert_allclose(back[inside], u[inside], atol=1e-5)
    # The force beside the labels is in their frame: its length is the field's, its goal-ward part F . g.
    force = teacher.forces().reshape(env.B, env.N, 2).astype(float)
    np.testing.assert_allclose(np.linalg.norm(force, axis=-1), np.linalg.norm(env.sim.force, axis=-1), rtol=1e-5)
    to_goal = env.sim.goal - env.sim.pos
    to_goal /= np.linalg.norm(to_goal, axis=-1, keepdims=True)
    np.testing.assert_allclose(force[..., 0], np.sum(env.sim.force * to_goal, axis=-1), rtol=1e-4, atol=1e-5)
    teacher.close()
    assert env.reset_hooks == []


def test_teacher_maps_follow_the_worlds_that_reset():
    env = _trap_env()
    teacher = Teacher(env, margin=0.4)
    before = teacher.follower.maps.distance(env.sim.pos).copy()
    env._reset_worlds(np.array([1]))  # world 1 draws a new layout; the others keep theirs
    fresh = ShortestPathFollower(margin=0.4)
    fresh.reset_sim(env.sim)
    now = teacher.follower.maps.distance(env.sim.pos)
    np.testing.assert_allclose(now, fresh.maps.distance(env.sim.pos))
    assert not np.allclose(now[1], before[1])
    np.testing.assert_array_equal(now[[0, 2, 3]], before[[0, 2, 3]])
    teacher.close()


def test_imitation_config_is_checked_and_named():
    with pytest.raises(ValueError, match="imitation.teacher"):
        ImitationSection(teacher="oracle")
    bad = [({"beta_decay": 1.5}, "imitation.beta_decay"), ({"beta_decay": "0.5"}, "imitation.beta_decay.*0.5"),
           ({"final_lr_fraction": 0.0}, "imitation.final_lr_fraction"),
           ({"replan_every": -1}, "imitation.replan_every"), ({"loss": "huber"}, "imitation.loss.*'huber'"),
           ({"action_noise": -0.1}, "imitation.action_noise.*-0.1"), ({"noise_steps": 0}, "imitation.noise_steps"),
           ({"shortfall_weight": 0.5}, "imitation.shortfall_weight.*0.5"),
           ({"shortfall_axis": "side"}, "imitation.shortfall_axis.*'side'"),
           ({"stall_weight": 0.5}, "imitation.stall_weight.*0.5"), ({"stall_distance": 0}, "imitation.stall_distance"),
           ({"stall_clear": -1.0}, "imitation.stall_clear"), ({"still_speed": -0.1}, "imitation.still_speed"),
           ({"symmetry": "ball"}, "imitation.symmetry.*'ball'"), ({"mode_kappa": 0.0}, "imitation.mode_kappa"),
           ({"loss": "mode", "shortfall_weight": 9.0}, "loss = 'mode' fits directions.*shortfall_weight"),
           ({"fit_threads": -1}, "imitation.fit_threads.*-1"), ({"fresh_start": 1.5}, "imitation.fresh_start.*1.5"),
           ({"fresh_start": True}, "imitation.fresh_start.*True")]  # fmt: skip
    for changes, match in bad:
        with pytest.raises(ValueError, match=match):
            ImitationSection(teacher="shortest", **changes)
    # The shipped config keeps the teacher its model learned from; the parked variant replans.
    configs = cli.Path(cli.__file__).parent / "configs"
    assert train_config.load_config(configs / "mix_dagger.toml").imitation.replan_every == 0
    assert train_config.load_config(configs / "mix_dagger_parked.toml").imitation.replan_every == 10
    # The variants of the README's "Why the student pushes too weakly": each changes one thing of its base, the
    # second version (mix_dagger_v2.toml) or the shipped third (mix_dagger.toml: v2 with the shortfall weight 9).
    v2 = train_config.load_config(configs / "mix_dagger_v2.toml")
    shipped = train_config.load_config(configs / "mix_dagger.toml")
    assert v2.imitation.shortfall_weight == 1.0 and v2.imitation.loss == "mse"
    variants = {"": (v2, {"shortfall_weight": 9.0}), "_l1": (v2, {"loss": "l1"}),
                "_noise": (v2, {"action_noise": 0.25, "noise_steps": 10}),
                "_travel": (shipped, {"shortfall_axis": "travel"}), "_it16": (shipped, {"iterations": 16})}  # fmt: skip
    variants["_stall"] = (train_config.load_config(configs / "mix_dagger_it16.toml"), {"stall_weight": 4.0})
    variants["_stall_clear"] = (train_config.load_config(configs / "mix_dagger_stall.toml"), {"stall_clear": 2.0})
    variants["_still"] = (variants["_stall"][0], {"still_speed": 0.1})
    for name, (base, changed) in variants.items():
        variant = train_config.load_config(configs / f"mix_dagger{name}.toml")
        assert variant.imitation == dataclasses.replace(base.imitation, **changed), name
        assert variant.env == base.env and variant.ppo == base.ppo and variant.train == base.train, name
    # The 3-D variants: each changes cup3d_dagger.toml's imitation section alone.
    cup3d = train_config.load_config(configs / "cup3d_dagger.toml")
    for name, changed in (("_sym", {"symmetry": "cube"}), ("_sw9", {"shortfall_weight": 9.0}),
                          ("_sym_sw9", {"symmetry": "cube", "shortfall_weight": 9.0})):  # fmt: skip
        variant = train_config.load_config(configs / f"cup3d_dagger{name}.toml")
        assert variant.imitation == dataclasses.replace(cup3d.imitation, **changed), name
        assert variant.env == cup3d.env and variant.ppo == cup3d.ppo and variant.train == cup3d.train, name
    novel = train_config.load_config(configs / "mix_dagger_novel.toml")
    assert novel.env.observer == {**v2.env.observer, "velocity": False}
    # The path action's variants of the shipped config: the observer's action (and the shortfall it makes
    # meaningless), then the mode loss; and the mirror, the shipped config with one change.
    path = train_config.load_config(configs / "mix_dagger_path.toml")
    assert path.env == dataclasses.replace(shipped.env, observer={**shipped.env.observer, "action": "path"})
    assert path.imitation == dataclasses.replace(shipped.imitation, shortfall_weight=1.0)
    path_mode = train_config.load_config(configs / "mix_dagger_path_mode.toml")
    assert path_mode.env == path.env and path_mode.imitation == dataclasses.replace(
        path.imitation, loss="mode", mode_kappa=8.0, fit_threads=2
    )
    mirror = train_config.load_config(configs / "mix_dagger_mirror.toml")
    assert mirror.env == shipped.env and mirror.imitation == dataclasses.replace(shipped.imitation, symmetry="mirror")
    for variant in (path, path_mode, mirror):
        assert variant.ppo == shipped.ppo and variant.train == shipped.train
    agree = train_config.load_config(configs / "mix_dagger_path_agree.toml")
    assert agree.env == dataclasses.replace(path_mode.env, observer={**path_mode.env.observer, "path_agree": 1.0})
    assert agree.imitation == path_mode.imitation and agree.ppo == path_mode.ppo and agree.train == path_mode.train
    # The fifth version: the fourth's rollouts (so its weights), acted by the rule of 1.0.
    cancel = train_config.load_config(configs / "mix_dagger_path_cancel.toml")
    assert cancel.env == agree.env
    assert cancel.imitation == dataclasses.replace(path_mode.imitation, rollout_path_agree=0.85)
    assert cancel.ppo == path_mode.ppo and cancel.train == path_mode.train and cancel.eval == path_mode.eval
    # The sixth version: the fifth's rollouts (so its weights), opened by TangentBug's rule.
    tangent = train_config.load_config(configs / "mix_dagger_tangent.toml")
    assert tangent.env == dataclasses.replace(cancel.env, observer={**cancel.env.observer, "opening": "tangent"})
    assert tangent.imitation == dataclasses.replace(cancel.imitation, rollout_opening="policy")
    assert tangent.ppo == cancel.ppo and tangent.train == cancel.train and tangent.eval == cancel.eval
    # The sight-gate variant of the sixth (measured, not shipped): its rollouts (so its weights), the gate on.
    sight = train_config.load_config(configs / "mix_dagger_sight.toml")
    assert sight.env == dataclasses.replace(tangent.env, observer={**tangent.env.observer, "sight_margin": 1.0})
    assert sight.imitation == dataclasses.replace(tangent.imitation, rollout_sight_margin=0.0)
    assert sight.ppo == tangent.ppo and sight.train == tangent.train and sight.eval == tangent.eval
    # The seventh version (shipped): the sixth's rollouts (so its weights), acted with the stand escape.
    stand = train_config.load_config(configs / "mix_dagger_stand.toml")
    assert stand.env == dataclasses.replace(tangent.env, observer={**tangent.env.observer, "stand_escape": 0.2})
    assert stand.imitation == dataclasses.replace(tangent.imitation, rollout_stand_escape=0.0)
    assert stand.ppo == tangent.ppo and stand.train == tangent.train and stand.eval == tangent.eval
    # The eighth version (shipped): the seventh's rollouts (so the sixth's weights), acted with the field check.
    field = train_config.load_config(configs / "mix_dagger_field.toml")
    assert field.env == dataclasses.replace(stand.env, observer={**stand.env.observer, "field_check": 10})
    assert field.imitation == dataclasses.replace(stand.imitation, rollout_field_check=0)
    assert field.ppo == stand.ppo and field.train == stand.train and field.eval == stand.eval
    # The seventh with the sight gate and its release (measured, not shipped): its rollouts, so its weights.
    release = train_config.load_config(configs / "mix_dagger_release.toml")
    released = {**stand.env.observer, "sight_margin": 1.0, "sight_release": 0.5}
    assert release.env == dataclasses.replace(stand.env, observer=released)
    assert release.imitation == dataclasses.replace(stand.imitation, rollout_sight_margin=0.0)
    assert release.ppo == stand.ppo and release.train == stand.train and release.eval == stand.eval
    # The sixth with the teacher's margin 0.3 (measured, not shipped): new labels, so new weights.
    margin = train_config.load_config(configs / "mix_dagger_margin03.toml")
    assert margin.env == tangent.env and margin.imitation == dataclasses.replace(tangent.imitation, margin=0.3)
    assert margin.ppo == tangent.ppo and margin.train == tangent.train and margin.eval == tangent.eval
    # The sixth with a ninth family, agents parking on an area's edge: its own labels, so new weights.
    edge = train_config.load_config(configs / "mix_dagger_edge.toml")
    parking = {"family": "swarm_edge", "n_worlds": 4, "splits": 2, "overrides": {"reward": {"effort": 0.05}}}
    assert [dict(c) for c in edge.env.mixture] == [dict(c) for c in tangent.env.mixture] + [parking]
    assert edge.env == dataclasses.replace(tangent.env, mixture=edge.env.mixture)
    assert edge.imitation == tangent.imitation and edge.ppo == tangent.ppo and edge.train == tangent.train
    # ... and with rays that stop at parked agents, which the teacher plans round.
    seen = train_config.load_config(configs / "mix_dagger_edge_parked.toml")
    assert seen.env == dataclasses.replace(edge.env, observer={**edge.env.observer, "parked": True})
    assert seen.imitation == edge.imitation and seen.ppo == edge.ppo and seen.train == edge.train
    # ... and with trap_L on tapf 12 -> 18 worlds, 350 steps an iteration (the cap raised with them).
    more_l = train_config.load_config(configs / "mix_dagger_edge_parked_l18.toml")
    mixture = [
        {**c, "n_worlds": 18, "splits": 3} if c["family"] == "trap_L" and c.get("field", "tapf") == "tapf" else c
        for c in seen.env.mixture
    ]
    assert sum(c["n_worlds"] for c in mixture) == sum(c["n_worlds"] for c in seen.env.mixture) + 6
    assert more_l.env == dataclasses.replace(seen.env, mixture=tuple(mixture))
    assert more_l.imitation == dataclasses.replace(seen.imitation, steps_per_iteration=350, max_samples=1_750_000)
    assert more_l.ppo == seen.ppo and more_l.train == seen.train and more_l.eval == seen.eval
    # The L-share variant of the fifth version: trap_L on tapf 12 -> 20 worlds, trap_C on tapf 16 -> 8.
    share = train_config.load_config(configs / "mix_dagger_path_cancel_l20c8.toml")
    worlds = {("trap_L", 12): 20, ("trap_C", 16): 8}
    mixture = [
        {**c, "n_worlds": worlds[(c["family"], c["n_worlds"])]}
        if c.get("field", "tapf") == "tapf" and (c["family"], c["n_worlds"]) in worlds
        else c
        for c in cancel.env.mixture
    ]
    assert sum(c["n_worlds"] for c in mixture) == sum(c["n_worlds"] for c in cancel.env.mixture) == 110
    assert share.env == dataclasses.replace(cancel.env, mixture=tuple(mixture))
    assert share.imitation == cancel.imitation and share.ppo == cancel.ppo and share.train == cancel.train
    # The near-goal variants of the fourth version: each trap component draws its goal 1-6 / 1-4 m behind the trap.
    for name, behind in (("near6", [1.0, 6.0]), ("near4", [1.0, 4.0])):
        near = train_config.load_config(configs / f"mix_dagger_{name}.toml")
        mixture = [
            {**c, "family_params": {"behind": behind}} if c["family"].startswith("trap_") else c
            for c in path_mode.env.mixture
        ]
        assert sum(c["family"].startswith("trap_") for c in mixture) == 6
        assert near.env == dataclasses.replace(path_mode.env, mixture=tuple(mixture)), name
        assert near.imitation == path_mode.imitation and near.ppo == path_mode.ppo and near.train == path_mode.train
    with pytest.raises(ValueError, match="imitation.iterations"):
        train_config.config_from_mapping({"imitation": {"teacher": "shortest", "iterations": 0}})
    with pytest.raises(ValueError, match="total_steps = 0 trains nothing"):
        train_config.config_from_mapping({"train": {"total_steps": 0}})
    with pytest.raises(ValueError, match="backend 'sb3' only"):
        train_config.config_from_mapping({"imitation": {"teacher": "shortest"}, "train": {"backend": "rllib"}})


@pytest.mark.slow
def test_short_imitation_frees_held_out_cups_and_resumes(tmp_path):
    """A few DAgger iterations on the cup family, no PPO: the student frees held-out cups the zero
    residual never leaves, the run reloads, and a resume after it trains nothing again."""
    out = tmp_path / "run"
    iters = max(4, int(6 * SLOW_SCALE))
    args = [
        "--family", "cup", "--out", str(out), "--total-steps", "0", "--n-worlds", "48", "--seed", "2",
        "--no-progress", "--set", "env.observer={n_rays=16, ray_range=8.0}",
        "--set", 'imitation.teacher="shortest"', "--set", f"imitation.iterations={iters}",
        "--set", "imitation.steps_per_iteration=300", "--set", "imitation.epochs=10",
        "--set", "imitation.final_lr_fraction=0.1",
        "--set", "ppo.net_arch=[128, 128]",
        "--set", "eval.episodes=40", "--set", "eval.easy_episodes=2", "--set", "eval.validation_episodes=16",
        "--set", "ppo.n_steps=32", "--set", "ppo.batch_size=256",
    ]  # fmt: skip
    assert cli.main(args) == 0
    result = json.loads((out / "eval.json").read_text())
    rows = [r for r in result["training"]["imitation"] if "iteration" in r]
    # (the loss may rise: later iterations label the harder states the student reaches itself)
    assert len(rows) == iters and rows[0]["beta"] == 1.0 and all(np.isfinite(r["loss"]) for r in rows)
    rates = [r["learning_rate"] for r in rows]  # the linear decay to a tenth
    assert rates[0] == pytest.approx(1e-3) and rates[-1] == pytest.approx(1e-4) and rates == sorted(rates)[::-1]
    values = [r["value_loss"] for r in result["training"]["imitation"] if "value_round" in r]
    assert len(values) == 2 and all(np.isfinite(values))
    learned, zero = result["train"]["learned"]["success_rate"], result["train"]["zero"]["success_rate"]
    assert zero == 0.0 and learned >= 0.5, (learned, zero)
    report = (out / "eval.md").read_text()
    # No PPO step ran: the report says so instead of a step count of 0 and an unset validation score.
    assert "Imitation before PPO" in report and "no PPO step" in report and "at step -1" not in report, report
    # The saved model acts the same when reloaded as data.
    policy = trained.load(out)
    cfg, sampler = families.make_family("cup")
    seeds = list(range(200, 216))
    assert rollout(cfg, seeds, policy, sampler)["success"].mean() >= 0.4
    mtime = (out / "model.zip").stat().st_mtime_ns
    assert cli.main(["--out", str(out), "--resume", "--no-progress"]) == 0
    assert (out / "model.zip").stat().st_mtime_ns >= mtime
    again = json.loads((out / "eval.json").read_text())
    assert again["train"]["learned"]["success_rate"] == learned
    # PPO continues from the imitated policy, which is validated first as the candidate PPO must beat.
    assert cli.main(["--out", str(out), "--resume", "--total-steps", "1536", "--no-progress"]) == 0
    metrics = (out / "metrics.csv").read_text().splitlines()
    assert metrics[1].startswith("0,") and metrics[1].split(",")[-1] != ""
    final = json.loads((out / "eval.json").read_text())
    assert final["training"]["env_steps"] >= 1536 and len(final["training"]["imitation"]) == len(rows) + 2
    report = (out / "eval.md").read_text()
    assert "env steps in" in report and "Best validation success" in report and "no PPO step" not in report, report


def test_heading_block_shows_where_the_world_axes_lie():
    from swarm_env.config import ScenarioConfig
    from swarm_env.sim import SwarmSim
    from training.observation import ResidualObserver

    cfg = ScenarioConfig(starts=((5.0, 5.0), (5.0, 5.0 + 1.0)), goals=((5.0, 15.0), (15.0, 6.0)))
    sim = SwarmSim(cfg, 1)
    sim.reset([0])
    plain, with_heading = ObserverConfig(n_rays=8), ObserverConfig(n_rays=8, heading=True)
    assert with_heading.obs_dim == plain.obs_dim + 2 and with_heading.blocks()["heading"].stop == with_heading.obs_dim
    obs = ResidualObserver(with_heading, 1, 2)
    obs.reset(sim)
    f = obs.features(sim)[0, :, with_heading.blocks()["heading"]]
    # Agent 0 heads along +y: the x axis lies to its right (-e_perp); agent 1 heads along +x.
    np.testing.assert_allclose(f, [[0.0, -1.0], [1.0, 0.0]], atol=1e-6)
    other = ResidualObserver(plain, 1, 2)
    other.reset(sim)
    np.testing.assert_array_equal(other.features(sim), obs.features(sim)[..., :-2])
    blank = obs.blank(obs.features(sim), ("heading",))[0, :, with_heading.blocks()["heading"]]
    np.testing.assert_array_equal(blank, [[1.0, 0.0], [1.0, 0.0]])


def test_cup3d_layouts_trap_the_field_and_keep_their_ends_clear():
    from swarm_env.geometry import signed_distance

    cfg, sampler = families.make_family("cup3d")
    rng = np.random.default_rng(3)
    layouts = [sampler(rng) for _ in range(40)]
    assert len({c.starts for c in layouts}) == len(layouts)
    for c in layouts:
        assert c.dim == 3 and len(c.obstacles) == 5
        ends = np.asarray([*c.starts, *c.goals])
        assert np.all(signed_distance(ends, c.obstacle_arrays()) > c.agent_radius)
        assert np.all((ends > 0) & (ends < 14))
    zero = rollout(cfg, list(range(40)), None, sampler)["success"].mean()
    assert zero <= 0.4, zero  # most layouts hold the field; the rest (cups moved clear) it passes
    with pytest.raises(ValueError, match="3-D base"):
        families.make_family("cup3d", dim=2, domain_low=(0.0, 0.0), domain_high=(10.0, 10.0),
                             starts=((1.0, 1.0),), goals=((9.0, 9.0),))  # fmt: skip


def test_swarm3d_puts_a_lattice_before_the_cup_that_holds_part_of_it_and_one_agent_draws_as_before():
    from swarm_env.geometry import signed_distance

    cfg, sampler = families.make_family("swarm3d")
    rng = np.random.default_rng(3)
    for c in [sampler(rng) for _ in range(20)]:
        starts, goals = np.asarray(c.starts), np.asarray(c.goals)
        assert starts.shape == goals.shape == (8, 3) and len(c.obstacles) == 5 and c.agent_repulsion == 0.5
        ends = np.concatenate([starts, goals])
        assert np.all(signed_distance(ends, c.obstacle_arrays()) > c.agent_radius)
        gaps = np.linalg.norm(starts[:, None] - starts[None], axis=-1) + np.eye(8) * 9.0
        assert gaps.min() >= 0.7  # the lattice's 1 m spacing, jittered by up to 0.15 m a side
        # one lattice shifted as a whole: each agent's goal lies along the same offset from its start
        np.testing.assert_allclose((goals - starts).mean(0), (goals - starts)[0], atol=0.45)
    res = rollout(cfg, list(range(12)), None, sampler)
    assert res["success"].mean() <= 0.5 and 0.0 < res["arrived"].mean() < 1.0, res  # the cup holds some agents
    # The single cup's random stream is the one its shipped models were trained on (n_agents = 1 draws no lattice).
    single = families.make_family("cup3d")[1](np.random.default_rng(3))
    np.testing.assert_allclose(single.starts, [[10.032547472504566, 6.218459258407456, 7.609358665556718]])
    np.testing.assert_allclose(single.goals, [[4.20767853617144, 6.4754053246608025, 7.56303573098748]])


def test_clutter3d_crosses_open_clutter_in_any_direction_where_the_field_mostly_arrives():
    """``clutter3d``: six drones on a lattice across a random direction, each goal on a lattice along it, two spheres
    and two boxes round the way and clear of every end; the field alone brings most episodes in (so the mixture
    shows the student where to leave the field to itself), and bad parameters are refused by name."""
    from swarm_env.geometry import signed_distance

    cfg, sampler = families.make_family("clutter3d")
    rng = np.random.default_rng(5)
    directions = []
    for c in [sampler(rng) for _ in range(20)]:
        starts, goals = np.asarray(c.starts), np.asarray(c.goals)
        assert starts.shape == goals.shape == (6, 3) and c.agent_repulsion == 0.5
        assert [o.kind for o in c.obstacles] == ["sphere", "box", "sphere", "box"]
        ends = np.concatenate([starts, goals])
        assert np.all(signed_distance(ends, c.obstacle_arrays()) > c.agent_radius + 0.15)
        travel = (goals - starts).mean(0)
        assert 5.5 <= np.linalg.norm(travel) <= 11.5
        directions.append(travel / np.linalg.norm(travel))
    assert np.ptp(np.asarray(directions), axis=0).min() > 1.0  # directions spread over the sphere, not one axis
    res = rollout(cfg, list(range(40)), None, sampler)
    assert res["success"].mean() >= 0.7 and res["arrived"].mean() >= 0.9, res
    with pytest.raises(ValueError, match="needs a 3-D base scenario"):
        families.Clutter3DFamily(families.make_family("clutter")[0])
    with pytest.raises(ValueError, match="size must be"):
        families.make_family("clutter3d", {"size": (1.0, 0.5)})


@pytest.mark.slow
def test_recurrent_comparison_runs_both_memories_on_the_suite(tmp_path):
    from training import recurrent

    args = [
        "--config", str(cli.Path(cli.__file__).parent / "configs" / "mix.toml"), "--steps", "512",
        "--episodes", "2", "--rows", "free", "--rows", "trap_u", "--out", str(tmp_path),
        "--set", 'env.mixture=[{family="trap_U", n_worlds=4, splits=1}]',
        "--set", "ppo.n_steps=64", "--set", "ppo.batch_size=128", "--set", "ppo.n_epochs=1",
    ]  # fmt: skip
    assert recurrent.main(args) == 0
    result = json.loads((tmp_path / "recurrent.json").read_text())
    assert [r["row"] for r in result["rows"]] == ["free", "trap_u"]
    for row in result["rows"]:
        assert set(row["results"]) == {"zero", "mlp_history", "lstm"}
    assert result["rows"][0]["results"]["zero"]["success"] == 1.0
    assert "| `free` |" in (tmp_path / "recurrent.md").read_text()
    assert recurrent.main(["--config", args[1], "--steps", "0", "--out", str(tmp_path)]) == 2


def _fit_one_observation(section: ImitationSection, labels_of, force=None, weight=None) -> np.ndarray:
    """The push ``(2,)`` a small policy fits, by ``section``'s loss, to 2000 labels ``labels_of(rng)`` of one
    observation (``force``: the field's force beside each label; ``weight``: each label's weight)."""
    import torch as th
    from stable_baselines3 import PPO

    from training.imitation import _regress, policy_mean

    th.manual_seed(0)
    cfg, sampler = families.make_family("trap_U")
    env = SwarmVecEnv(cfg, 1, sampler=sampler, observer=ObserverConfig(n_rays=8))
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, seed=0, device="cpu")
    rng = np.random.default_rng(0)
    x = np.tile(env.reset()[:1], (2000, 1))
    y = labels_of(rng)
    optim = th.optim.Adam(model.policy.parameters(), lr=section.learning_rate)
    _regress(model.policy, optim, x, y, section, rng, force, None if weight is None else weight(y))
    with th.no_grad():
        return policy_mean(model.policy, th.as_tensor(x[:1]))[0].numpy()


def test_weighted_labels_pull_the_fit_toward_them_and_weights_of_one_change_nothing():
    """One observation labelled 1 across (30 %) or -1 (70 %): the squared error fits the mean, -0.4; the labels of
    1 weighing 4 times pull it to the weighted mean (4 0.3 - 0.7) / (4 0.3 + 0.7) = 0.26. Weights of one fit what
    no weights fit, to float rounding."""

    def labels(rng):
        y = np.zeros((2000, 2), np.float32)
        y[:, 1] = np.where(rng.random(2000) < 0.3, 1.0, -1.0)
        return y

    section = ImitationSection(teacher="shortest", epochs=60, batch_size=500, learning_rate=3e-3)
    plain = _fit_one_observation(section, labels)
    ones = _fit_one_observation(section, labels, weight=lambda y: np.ones(len(y), np.float32))
    heavy = _fit_one_observation(section, labels, weight=lambda y: np.where(y[:, 1] > 0, 4.0, 1.0).astype(np.float32))
    assert -0.45 < plain[1] < -0.35, plain
    np.testing.assert_allclose(ones, plain, atol=1e-4)
    assert 0.2 < heavy[1] < 0.32, heavy
    with pytest.raises(ValueError, match=r"one per label, shape \(2000,\)"):
        _fit_one_observation(section, labels, weight=lambda y: np.ones(10, np.float32))


def _one_dagger_iteration(**changes) -> dict:
    """The row of one teacher-only DAgger iteration (40 steps unless changed, 4 cup worlds, a small net) with
    ``changes``."""
    import torch as th
    from stable_baselines3 import PPO

    from training.imitation import imitate

    th.manual_seed(0)
    cfg, sampler = families.make_family("cup")
    env = SwarmVecEnv(cfg, 4, sampler=sampler, observer=ObserverConfig(n_rays=8, lags=(5, 10)))
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, seed=0, device="cpu")
    section = ImitationSection(teacher="shortest", iterations=1, epochs=1, value_rounds=0,
                               **{"steps_per_iteration": 40, **changes})  # fmt: skip
    return imitate(model, env, section, seed=0)[0]


def test_a_second_fit_thread_gives_the_same_weights_and_the_rollouts_keep_the_runs_threads():
    """Two DAgger iterations (the second rolls the student out) fitted with one torch thread or two end on the
    same weights bit for bit; the run's thread count holds outside the fit."""
    import torch as th
    from stable_baselines3 import PPO

    from training.imitation import imitate

    cfg, sampler = families.make_family("trap_U")
    weights = []
    before = th.get_num_threads()
    th.set_num_threads(1)  # the run's threads, as train.threads = 1 sets them
    for threads in (1, 2):
        th.manual_seed(0)
        env = SwarmVecEnv(cfg, 16, sampler=sampler, observer=ObserverConfig(n_rays=8, lags=(5, 10)))
        model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [128, 128]}, seed=0, device="cpu")
        section = ImitationSection(teacher="shortest", iterations=2, steps_per_iteration=120, epochs=2,
                                   batch_size=1024, value_rounds=0, fit_threads=threads)  # fmt: skip
        rows = imitate(model, env, section, seed=0)
        assert th.get_num_threads() == 1 and rows[-1]["samples"] > 3000
        weights.append({k: v.clone() for k, v in model.policy.state_dict().items()})
    th.set_num_threads(before)
    assert all(th.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_dagger_alone_skips_the_geodesic_reward_maps_and_ends_on_the_same_weights():
    """A run whose steps read no reward (no PPO step, no value rounds) rolls out with straight-line progress; the
    geodesic maps it skips change no weight: two DAgger iterations end on the same weights bit for bit."""
    import torch as th
    from stable_baselines3 import PPO

    from training.builders import rollout_env
    from training.imitation import imitate

    shipped = train_config.load_config(cli.Path(cli.__file__).parent / "configs" / "mix_dagger_path_cancel.toml")
    assert shipped.env.progress == "geodesic"
    assert rollout_env(shipped) == dataclasses.replace(shipped.env, progress="euclidean")
    for reads in ({"train": {"total_steps": 4096}}, {"imitation": {"value_rounds": 1}}):
        changed = train_config.apply_sets(shipped, [f"{k}.{n}={v}" for k, d in reads.items() for n, v in d.items()])
        assert rollout_env(changed) is changed.env

    cfg, sampler = families.make_family("trap_U")
    weights = []
    for progress in ("geodesic", "euclidean"):
        th.manual_seed(0)
        env = SwarmVecEnv(cfg, 8, sampler=sampler, progress=progress, observer=ObserverConfig(n_rays=8, lags=(5,)))
        model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32]}, seed=0, device="cpu")
        section = ImitationSection(teacher="shortest", iterations=2, steps_per_iteration=80, epochs=1,
                                   batch_size=512, value_rounds=0)  # fmt: skip
        rows = imitate(model, env, section, seed=0)
        assert rows[-1]["episodes"] > 0 and (env.geo is None) == (progress == "euclidean")
        weights.append({k: v.clone() for k, v in model.policy.state_dict().items()})
    assert all(th.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_dagger_leaves_out_the_labels_of_a_standing_teacher_and_counts_stalls():
    """With ``still_speed``, the labels whose teacher drift (field plus label) is slower are not kept: the same
    teacher-only rollout keeps that share fewer (the cup teacher drives at 1.5-2 m/s, so 1.9 m/s leaves some out).
    With a stall weight, the share of stalled labels is recorded."""
    plain = _one_dagger_iteration()
    assert _one_dagger_iteration(still_speed=1.0)["still"] == 0.0
    still = _one_dagger_iteration(still_speed=1.9)
    assert "still" not in plain and "stalled" not in plain
    assert 0.0 < still["still"] < 1.0
    assert still["samples"] == plain["samples"] - round(still["still"] * plain["samples"])
    stalled = _one_dagger_iteration(stall_weight=2.0)
    assert stalled["samples"] == plain["samples"] and 0.0 <= stalled["stalled"] < 1.0


def test_the_labels_of_an_episodes_first_step_weigh_the_start_weight(monkeypatch):
    """With ``start_weight``, the labels taken where a world has just been reset weigh that much in the fit and
    every other label 1: one per agent of the four worlds at the start, then one per episode begun since."""
    from training import imitation

    assert "starts" not in _one_dagger_iteration()
    fits = []
    real = imitation._regress
    monkeypatch.setattr(imitation, "_regress", lambda *a, **k: (fits.append(a[7].copy()), real(*a, **k))[1])
    row = _one_dagger_iteration(start_weight=6.0, steps_per_iteration=240)
    (weight,) = fits
    # (an episode that ends at the iteration's last step leaves no first step labelled)
    assert row["episodes"] >= 1 and row["episodes"] <= row["starts"] <= 4 + row["episodes"], row
    assert (weight == 6.0).sum() == row["starts"] and ((weight == 6.0) | (weight == 1.0)).all()
    assert len(weight) == row["samples"]
    with pytest.raises(ValueError, match=r"imitation.start_weight must be a number >= 1, got 0.5"):
        ImitationSection(start_weight=0.5)


def test_the_opening_resets_add_the_teachers_labels_of_fresh_worlds_at_rest(monkeypatch):
    """With ``opening_resets = k``, each iteration's fit holds, after the rollouts' labels, k draws of a second env
    of the same make: its observations at rest (no velocity, no history) and the teacher's labels there, from
    worlds the rollouts never drew. Without the second env the option is refused by name."""
    import torch as th
    from stable_baselines3 import PPO

    from training import imitation
    from training.imitation import OPENING_SEED, fresh_columns, imitate

    fits = []
    real = imitation._regress
    keep = lambda *a, **k: (fits.append((a[2].copy(), a[3].copy())), real(*a, **k))[1]  # noqa: E731
    monkeypatch.setattr(imitation, "_regress", keep)
    cfg, sampler = families.make_family("trap_L")
    observer = ObserverConfig(n_rays=8, lags=(5, 10), action="path")

    def env() -> SwarmVecEnv:
        return SwarmVecEnv(cfg, 4, sampler=sampler, observer=observer)

    th.manual_seed(0)
    rollouts, opening = env(), env()
    model = PPO("MlpPolicy", rollouts, policy_kwargs={"net_arch": [16]}, seed=0, device="cpu")
    section = ImitationSection(teacher="shortest", iterations=1, epochs=1, value_rounds=0, steps_per_iteration=30,
                               loss="mode", opening_resets=3)  # fmt: skip
    (row,) = imitate(model, rollouts, section, seed=0, opening=opening)
    (x, y), plain = fits[0], _one_dagger_iteration()
    assert row["openings"] == 12 and row["samples"] == len(x) == 30 * 4 + 12 and "openings" not in plain

    # The same draws again: a fresh env of the make, seeded as imitate seeds it, reset three times.
    again = env()
    again.seed(0 + OPENING_SEED)
    teacher = Teacher(again, section.margin, section.replan_every)
    draws = [(again.reset(), teacher.labels()) for _ in range(3)]
    assert np.array_equal(x[-12:], np.concatenate([d[0] for d in draws]))
    assert np.array_equal(y[-12:], np.concatenate([d[1] for d in draws]))
    assert np.all(x[-12:, fresh_columns([again])] == 0.0) and np.allclose(np.linalg.norm(y[-12:], axis=1), 1.0)
    assert not set(opening.world_seeds_used) & set(rollouts.world_seeds_used)
    with pytest.raises(ValueError, match=r"imitation.opening_resets needs an opening env"):
        imitate(model, env(), section, seed=0)
    with pytest.raises(ValueError, match=r"imitation.opening_resets must be"):
        ImitationSection(opening_resets=-1)


def test_the_observer_tells_a_stall_from_its_history():
    """An agent that moved less than the distance over the observer's longest lag is stalled; one moving, or one
    whose world's history is shorter than that lag, is not."""
    from types import SimpleNamespace

    observer = ResidualObserver(ObserverConfig(n_rays=8, lags=(2, 4)), n_worlds=2, n_agents=2)
    sim = SimpleNamespace(dim=2, B=2, pos=np.zeros((2, 2, 2)), config=SimpleNamespace(name="test"))
    observer.reset(sim)
    for step in range(4):
        assert not observer.stalled(sim, 0.5).any(), step
        sim.pos = sim.pos + np.array([[[0.1, 0.0], [0.0, 0.0]], [[0.0, 1.0], [0.0, 0.05]]])
        observer.push(sim)
    # Over the 4 steps: 0.4 m, none, 4 m and 0.2 m.
    assert observer.stalled(sim, 0.5).tolist() == [[True, True], [False, True]]
    assert observer.stalled(sim, 0.3).tolist() == [[False, True], [False, True]]
    observer.reset(sim, np.array([1]))  # world 1 starts again: no history yet
    assert observer.stalled(sim, 0.5).tolist() == [[True, True], [False, False]]
    # In a crowd, a stall counts only with no other agent within ``clear`` m (at ``clear`` counts as within).
    cfg, sampler = families.make_family("swarm_own")
    env = SwarmVecEnv(cfg, 2, sampler=sampler, observer=ObserverConfig(n_rays=8, lags=(2, 4)))
    env.reset()
    teacher = Teacher(env, 0.4)
    env.observer.hist[:] = env.sim.pos[:, :, None, :]  # everyone held at the current position for the whole lag
    env.observer.age[:] = 4
    pos = env.sim.pos
    gap = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) + np.where(np.eye(pos.shape[1]), np.inf, 0.0)
    nearest = gap.min(axis=-1).reshape(-1)
    assert teacher.stalled(0.5).all() and teacher.stalled(0.5, clear=1e-6).all()
    np.testing.assert_array_equal(teacher.stalled(0.5, clear=float(np.median(nearest))), nearest > np.median(nearest))
    assert not teacher.stalled(0.5, clear=1e6).any()
    teacher.close()
    cfg, sampler = families.make_family("trap_U")
    with pytest.raises(ValueError, match="stall_weight needs the residual observer"):
        Teacher(SwarmVecEnv(cfg, 1, sampler=sampler), 0.4).stalled(0.5)


@pytest.mark.parametrize(
    ("loss", "weight", "upper", "pushes"),
    [("mse", 1.0, -1.0, (0.2, 0.6)), ("l1", 1.0, -1.0, (0.95, 1.05)),
     ("mse", 1.0, 0.0, (0.65, 0.75)), ("mse", 9.0, 0.0, (0.9, 1.0))],
)  # fmt: skip
def test_the_student_fits_the_mean_the_median_or_an_expectile_of_its_labels(loss, weight, upper, pushes):
    """One observation labelled 1 across (70 %) or ``upper`` (30 %). Against -1 the squared error fits the mean,
    0.4, the absolute error the median, the majority's whole push. Against no push the squared error fits 0.7,
    and a shortfall weight w the expectile 0.7 w / (0.7 w + 0.3), 0.95 for w = 9."""

    def labels(rng):
        y = np.zeros((2000, 2), np.float32)
        y[:, 1] = np.where(rng.random(2000) < 0.7, 1.0, upper)
        return y

    section = ImitationSection(teacher="shortest", loss=loss, shortfall_weight=weight, epochs=60, batch_size=500,
                               learning_rate=3e-3)  # fmt: skip
    across = float(_fit_one_observation(section, labels)[1])
    assert pushes[0] < across < pushes[1], (loss, weight, across)


@pytest.mark.parametrize(("weight", "axis", "along"), [(1.0, "label", (-0.85, -0.75)), (9.0, "label", (-2.0, -1.5)),
                                                     (9.0, "travel", (0.0, 1.0))])  # fmt: skip
def test_a_shortfall_along_the_teachers_travel_does_not_brake_where_its_labels_split(weight, axis, along):
    """The field pushes 1 m/s along the goal; the labels brake 0.8 and sidestep 1 m/s to the left or to the right,
    half each. The squared error fits the shared braking, -0.8, and no side. Along the labels the shortfall adds up
    their braking: the fit brakes harder than any label, and with the field's 1 m/s the agent stalls. Along the
    teacher's travel (force plus label, ahead on both sides) it adds up their progress: the fit brakes less."""
    from training.imitation import _regress

    def labels(rng):
        return np.stack([np.full(2000, -0.8), np.where(rng.random(2000) < 0.5, 1.0, -1.0)], axis=1).astype(np.float32)

    force = np.tile(np.float32([1.0, 0.0]), (2000, 1))
    section = ImitationSection(teacher="shortest", shortfall_weight=weight, shortfall_axis=axis, epochs=60,
                               batch_size=500, learning_rate=3e-3)  # fmt: skip
    push = _fit_one_observation(section, labels, force)
    assert along[0] < push[0] < along[1] and abs(push[1]) < 0.05, (weight, axis, push)
    if axis == "travel":
        with pytest.raises(ValueError, match="travel.*force"):
            _regress(None, None, force, force, section, np.random.default_rng(0))


def test_the_rollout_disturbance_has_its_spread_and_correlation_time():
    from training.imitation import disturbance_step

    rng = np.random.default_rng(0)
    keep = float(np.exp(-1.0 / 10))
    noise = rng.normal(0.0, 0.5, (4000, 2))
    trace = []
    for _ in range(60):
        noise = disturbance_step(noise, keep, 0.5, rng)
        trace.append(noise)
    trace = np.asarray(trace)  # (T, M, 2)
    assert abs(trace.std() - 0.5) < 0.01
    lag10 = np.mean(trace[10:] * trace[:-10]) / trace.var()
    assert abs(lag10 - np.exp(-1.0)) < 0.03  # correlation e^-1 after the correlation time


def test_a_fresh_start_shows_a_moving_agent_as_one_starting_where_it_stands():
    """The columns ``imitation.fresh_start`` zeroes are exactly what tells a moving agent from one that starts its
    episode at the same place at rest: the velocity and history blocks, nothing of the world."""
    from training.imitation import fresh_columns

    cfg, sampler = families.make_family("trap_U")
    env = SwarmVecEnv(cfg, 2, sampler=sampler, observer=ObserverConfig(n_rays=8, lags=(5, 10)))
    sim, observer = env.sim, env.observer
    sim.reset([3, 4])
    observer.reset(sim)
    for _ in range(12):
        sim.step(np.full((2, sim.N, 2), 0.4))
        observer.push(sim)
    moving = observer.features(sim)
    sim.set_positions(sim.pos.copy())  # the same place, at rest
    fresh = ResidualObserver(observer.config, 2, sim.N)
    fresh.reset(sim)
    at_rest = fresh.features(sim)
    cols = fresh_columns([env])
    assert list(cols) == [5, 6, *range(15, 20)]  # velocity, then the history after 8 rays
    assert np.abs(moving[..., cols]).max() > 0.05
    zeroed = moving.copy()
    zeroed[..., cols] = 0.0
    np.testing.assert_allclose(zeroed, at_rest, atol=1e-6)
    plain = SwarmVecEnv(cfg, 1, sampler=sampler)
    with pytest.raises(ValueError, match="fresh_start needs the residual observer"):
        fresh_columns([plain])


def test_a_fresh_start_share_teaches_the_label_where_the_history_is_empty():
    """One moving agent's observation labelled one way: fitted as it is, the empty-history observation of the same
    place is left to chance; with a share shown fresh (``imitation.fresh_start``), the student also answers the
    label there, and the stored observations stay as they were."""
    import torch as th
    from stable_baselines3 import PPO

    from training.imitation import _regress, fresh_columns, policy_mean

    cfg, sampler = families.make_family("trap_U")
    env = SwarmVecEnv(cfg, 1, sampler=sampler, observer=ObserverConfig(n_rays=8, lags=(5, 10)))
    env.seed(0)
    env.reset()
    for _ in range(12):
        obs, *_ = env.step(np.array([[-1.0, 1.0]]))
    cols = fresh_columns([env])
    x = np.tile(obs[:1], (2000, 1))
    y = np.tile(np.array([[0.0, 1.0]], np.float32), (2000, 1))
    # Elsewhere, with the same empty history, the label points the other way: the history alone tells them apart.
    other = x.copy()
    other[:, cols] = 0.0
    x_all, y_all = np.concatenate([x, other]), np.concatenate([y, -y])
    x_all[2000:, 0] += 0.5  # the other place: another distance to the goal
    stored = x_all.copy()
    probe = x[:1].copy()
    probe[:, cols] = 0.0

    def fitted(share: float) -> np.ndarray:
        th.manual_seed(0)
        model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
        section = ImitationSection(teacher="shortest", epochs=40, batch_size=500, learning_rate=3e-3, loss="mse",
                                   fresh_start=share)  # fmt: skip
        optim = th.optim.Adam(model.policy.parameters(), lr=section.learning_rate)
        _regress(model.policy, optim, x_all, y_all, section, np.random.default_rng(0), fresh=cols)
        with th.no_grad():
            return policy_mean(model.policy, th.as_tensor(probe))[0].numpy()

    assert fitted(0.3)[1] > 0.6
    np.testing.assert_array_equal(x_all, stored)
    assert fitted(0.0)[1] < 0.3  # without the share the empty history reads as the other place


def test_an_observer_without_velocity_drops_just_those_two_columns():
    cfg, sampler = families.make_family("trap_U")
    sim = SwarmSim(cfg, 2, sampler=sampler)
    sim.reset([3, 4])
    with_v, without = ObserverConfig(n_rays=8), ObserverConfig(n_rays=8, velocity=False)
    observers = [ResidualObserver(c, 2, sim.N) for c in (with_v, without)]
    for o in observers:
        o.reset(sim)
    for _ in range(6):
        sim.step(np.full((2, sim.N, 2), 0.3))
        for o in observers:
            o.push(sim)
    full, reduced = (o.features(sim) for o in observers)
    assert without.obs_dim == with_v.obs_dim - 2 == reduced.shape[-1]
    assert np.abs(full[..., 5:7]).max() > 0.05  # the agents move: the dropped columns were not empty
    np.testing.assert_array_equal(reduced, np.delete(full, [5, 6], axis=-1))
    assert without.blocks()["rays"] == slice(5, 13) and with_v.blocks()["rays"] == slice(7, 15)
    with pytest.raises(ValueError, match="observer.velocity"):
        ObserverConfig(velocity="no")


# -- the shipped imitation models ------------------------------------------------------------------------
MODELS = cli.Path(cli.__file__).parent / "models"


def test_shipped_imitation_models_free_held_out_traps_and_keep_easy_cases():
    """The suite's own held-out generators (no seed or code shared with training), 16 episodes a row."""
    import torch

    from training import suite

    torch.set_num_threads(1)
    # The third version (mix_dagger), kept for comparison, is held to its losses by the tests below.
    students = ("mix_dagger_field", "mix_dagger_path_cancel")
    policies = {name: str(MODELS / name) for name in (*students, "cup3d_dagger", "cup3d_sym_sw9", "mix3d_path_crowd")}
    rows = suite.select_rows(["trap_v", "trap_l", "inside_u", "clutter", "scenario:apf_vs_nf_c",
                              "scenario:single_robot", "scenario:hpf_escape", "trap3d_u",
                              "scenario:sphere3d_single"])  # fmt: skip
    res = {r["row"]: r["results"] for r in suite.run_suite(policies, rows, 16, baselines=("zero",))["rows"]}
    for row in ("trap_v", "trap_l", "inside_u"):
        for model in students:
            assert res[row]["zero"]["success"] == 0.0 and res[row][model]["success"] >= 0.6, (row, model, res[row])
    # single_robot's 0.2 m/s cap (u_max / speed_cap = 5) is far outside training: the saturated input keeps
    # the policy on what it knows (the first shipped student stalled there in every episode).
    for row in ("clutter", "scenario:apf_vs_nf_c", "scenario:single_robot"):
        for model in students:
            assert res[row][model]["success"] >= res[row]["zero"]["success"] == 1.0, (row, model, res[row])
    # hpf_escape's two robots meet head on: the third version stands there with its push cancelling the field
    # (the next test); the path action, whose push is the teacher's rule on a direction, goes round.
    escape = res["scenario:hpf_escape"]
    assert escape["zero"]["success"] == 0.0 and all(escape[model]["success"] >= 0.9 for model in students), escape
    assert res["trap3d_u"]["zero"]["success"] == 0.0 and res["trap3d_u"]["cup3d_dagger"]["success"] >= 0.45
    assert res["trap3d_u"]["cup3d_sym_sw9"]["success"] >= 0.8 and res["trap3d_u"]["mix3d_path_crowd"]["success"] >= 0.8
    for model in ("cup3d_dagger", "cup3d_sym_sw9", "mix3d_path_crowd"):
        assert res["scenario:sphere3d_single"][model]["success"] == 1.0, model
    for model in students:
        assert "refused" in res["trap3d_u"][model], model
    assert "refused" in res["trap_v"]["cup3d_dagger"]


def test_the_shipped_3d_path_student_brings_the_quadrotor_swarm_in_where_the_residual_student_stalls():
    """``swarm16_3d`` (16 quadrotors round two spheres and a column, u_max 1, never trained on): the field alone
    brings every drone in; the world-frame path student (``mix3d_path_crowd``) too, on paths no longer than the field's
    by 5 %, while the single-cup residual student (``cup3d_sym_sw9``) leaves drones short in every episode."""
    import torch

    from training import suite

    torch.set_num_threads(1)
    policies = {name: str(MODELS / name) for name in ("cup3d_sym_sw9", "mix3d_path_crowd")}
    (row,) = suite.run_suite(policies, suite.select_rows(["scenario:swarm16_3d"]), 8, baselines=("zero",))["rows"]
    res = row["results"]
    shipped = res["mix3d_path_crowd"]
    assert res["zero"]["success"] == shipped["success"] == 1.0, res
    assert shipped["path_ratio"] <= 1.05 and shipped["contacts"] <= res["zero"]["contacts"], res
    assert res["cup3d_sym_sw9"]["success"] == 0.0 and res["cup3d_sym_sw9"]["arrived"] < 0.95, res


class _LastPush:
    """A shipped actor that keeps its last push and the field's force under it, ``(B, N, dim)`` m/s each, and the
    simulator it acted on."""

    def __init__(self, actor) -> None:
        self.actor = actor

    def reset_sim(self, sim) -> None:
        self.actor.reset_sim(sim)

    def act_sim(self, sim) -> np.ndarray:
        u = self.actor.act_sim(sim)
        self.push, self.force, self.arrived = u.copy(), sim.force.copy(), sim.arrived.copy()
        self.sim = sim
        return u


def test_the_shipped_students_losses_where_the_field_arrives_include_stalls_against_the_field():
    """In ``hpf_escape`` the two robots meet head on and stay; in one lost ``clutter`` episode (suite seed 97 of
    the row) the robot stands before a circle; in five lost ``trap_l`` episodes the teacher frees (offsets 26, 59,
    95, 114 and 128) it stands before the trap. Each time the push cancels the field: the stall a shortfall along
    split labels makes (README, the ``travel`` variant and "Stalls weighing more")."""
    from training import suite
    from training.evaluation import rollout

    for row_name, offsets in (("scenario:hpf_escape", [0, 1]), ("clutter", [97]), ("trap_l", [26, 59, 95, 114, 128])):
        row = suite.select_rows([row_name])[0]
        cfg, sampler = row.build()
        seeds = [row.seeds(200)[o] for o in offsets]
        last = _LastPush(trained.load(MODELS / "mix_dagger").actor)
        assert not rollout(cfg, seeds, last, sampler)["success"].any(), row_name
        out = ~last.arrived
        push = np.linalg.norm(last.push[out], axis=-1)
        drift = np.linalg.norm(last.push[out] + last.force[out], axis=-1)
        assert push.min() > 0.5 and drift.max() < 0.05, (row_name, push, drift)


def test_the_first_3d_students_losses_stand_in_the_cup_where_the_attraction_reaches_u_max():
    """``cup3d_dagger`` on the suite's 200 ``trap3d_u`` episodes loses 36. 29 of them end 2.5-3.3 m from the goal,
    where tapf's attraction (0.5 m/s per m of distance) reaches u_max = 1.5 m/s, 23 inside the cup, and 26 stand
    (push plus field under 0.05 m/s). The cups lie along a coordinate axis, so along it no push in the box of
    +-1.5 m/s per axis beats the attraction farther out: the cup had to be avoided at its mouth (README, "The
    3-D residual")."""
    from training import suite
    from training.evaluation import rollout

    row = suite.select_rows(["trap3d_u"])[0]
    cfg, sampler = row.build()
    seeds = list(row.seeds(200))
    last = _LastPush(suite.as_sim_policy(suite.make_policy(str(MODELS / "cup3d_dagger"))))
    ep = rollout(cfg, seeds, last, sampler)
    lost = np.flatnonzero(ep["success"] == 0)
    assert len(lost) == 36, len(lost)
    sim = last.sim
    pos, goal = sim.pos[lost, 0], sim.goal[lost, 0]
    low = np.min(sim.obstacles.box_center - sim.obstacles.box_half, axis=1)[lost]  # each cup's bounding box
    high = np.max(sim.obstacles.box_center + sim.obstacles.box_half, axis=1)[lost]
    inside = np.all((pos > low) & (pos < high), axis=-1)
    dist = np.linalg.norm(goal - pos, axis=-1)
    drift = np.linalg.norm(last.push[lost, 0] + last.force[lost, 0], axis=-1)
    held = (dist > 2.5) & (dist < 3.3)
    assert (held.sum(), inside.sum(), (drift < 0.05).sum()) == (29, 23, 26), (len(lost), dist, inside, drift)


def test_the_ablation_lets_the_rays_pass_parked_agents(monkeypatch):
    import dataclasses

    shipped = trained.load(MODELS / "mix_dagger")
    assert not shipped.actor.config.parked  # the shipped (second) version never saw parked agents
    with pytest.raises(ValueError, match="unknown block"):
        trained.load(f"{MODELS / 'mix_dagger'}#blank=parked")
    # A model whose rays stop at parked agents (the parked variant): `parked` lets them through.
    seeing = dataclasses.replace(shipped.actor.config, parked=True)
    monkeypatch.setattr(trained, "observer_of", lambda model: seeing)
    hidden = trained.load(f"{MODELS / 'mix_dagger'}#blank=parked+history")
    assert not hidden.actor.config.parked and hidden.actor.blank == ("history",)
    assert hidden.actor.config.n_rays == seeing.n_rays


def test_the_copycat_probe_shows_the_second_student_repeating_its_last_push(capsys):
    """At the start of a held-out trap episode the second version's history is empty and it pushes much less than
    its teacher; shown the history the teacher's own pushes would have made, it pushes nearly as hard. The shipped
    third, which fits an expectile of the labels' push, starts with twice the push."""
    from training import copycat

    rows = copycat.probe(str(MODELS / "mix_dagger_v2"), "trap_u", 24, [0])
    at = {r["probe"]: r for r in rows}
    assert set(at) == set(copycat.PROBES) and at["actual"]["labels"] >= 5
    assert at["actual"]["push_ratio"] < 0.6 < at["both"]["push_ratio"], at
    assert at["both"]["rmse"] < 0.6 * at["actual"]["rmse"], at
    third = {r["probe"]: r for r in copycat.probe(str(MODELS / "mix_dagger"), "trap_u", 24, [0])}
    assert third["actual"]["push_ratio"] > 1.6 * at["actual"]["push_ratio"], (third, at)
    # Pushes times 1 are the policy itself: the suite's own rollout of it gives the same success.
    from training import suite

    row = suite.select_rows(["trap_u"])[0]
    cfg, sampler = row.build()
    plain = suite.rollout(cfg, sampler, row.seeds(12), trained.load(MODELS / "mix_dagger"))["success"].mean()
    assert copycat.gained_success(str(MODELS / "mix_dagger"), "trap_u", 12, 1.0) == plain
    with pytest.raises(SystemExit, match="one suite row"):
        copycat.main(["--policy", str(MODELS / "mix_dagger"), "--row", "trap_*"])
    with pytest.raises(SystemExit, match="--steps"):
        copycat.main(["--policy", str(MODELS / "mix_dagger"), "--steps", "a,b"])
    with pytest.raises(SystemExit, match="residual observer"):
        copycat.main(["--policy", str(MODELS / "cup3d_dagger"), "--row", "trap_u", "--episodes", "2"])


def test_standardised_inputs_take_the_first_iterations_statistics_and_travel_with_the_weights(tmp_path, monkeypatch):
    """``ppo.input_norm``: DAgger fixes the observer's standardisation once, to the mean and spread of its first
    iteration's observations; the archive carries it, and the policy rebuilt from it (as data) acts as trained."""
    import torch as th

    from training import imitation
    from training.archive import read_archive
    from training.builders import make_model, make_vec_env
    from training.checkpoints import atomic_save_model
    from training.features import MIN_SPREAD

    cfg = train_config.config_from_mapping({
        "env": {"family": "cup", "n_worlds": 4, "observer": {"n_rays": 8, "lags": [5, 10]}},
        "ppo": {"net_arch": [16], "input_norm": True},
        "imitation": {"teacher": "shortest", "iterations": 2, "steps_per_iteration": 30, "epochs": 1,
                      "value_rounds": 0},
        "train": {"total_steps": 0},
    })  # fmt: skip
    venv = make_vec_env(cfg.env)
    model = make_model(cfg, venv, None)
    seen, real = [], imitation.input_statistics
    monkeypatch.setattr(imitation, "input_statistics", lambda x, turns=None: (seen.append(x.copy()), real(x, turns))[1])
    imitation.imitate(model, venv, cfg.imitation, seed=0)
    assert len(seen) == 1 and len(seen[0]) == 4 * 30  # the first iteration's labels only, no agent arrives so soon
    features = model.policy.features_extractor
    x = seen[0].astype(np.float64)
    np.testing.assert_allclose(features.shift.numpy(), x.mean(0), atol=1e-5)
    np.testing.assert_allclose(features.scale.numpy(), 1 / np.maximum(x.std(0), MIN_SPREAD), rtol=1e-4)
    path = tmp_path / "norm.zip"
    atomic_save_model(model, path, cfg)
    assert read_archive(path).spec.input_norm
    loaded = trained.load(path)
    obs = np.random.default_rng(0).normal(size=(32, loaded.obs_dim)).astype(np.float32)
    with th.no_grad():
        got = loaded.model.extract_features(th.as_tensor(obs), loaded.model.features_extractor).numpy()
        np.testing.assert_allclose(got, (obs - x.mean(0)) / np.maximum(x.std(0), MIN_SPREAD), rtol=1e-4, atol=1e-4)
        want = imitation.policy_mean(model.policy, th.as_tensor(obs)).numpy()
        np.testing.assert_allclose(imitation.policy_mean(loaded.model, th.as_tensor(obs)).numpy(), want, atol=1e-6)


def test_standardised_inputs_keep_the_mirror_and_are_refused_where_nothing_sets_them():
    """The statistics under the mirror symmetry are those of the data and its mirror image together; input_norm
    without DAgger, with RLlib, on a model without the observer or as a non-boolean is refused by name."""
    from training.archive import ModelSpec
    from training.imitation import input_statistics
    from training.symmetry import Turns

    config = ObserverConfig(n_rays=8, lags=(5, 10))
    turns = Turns.mirror(config)
    x = np.random.default_rng(1).normal(0.5, 0.3, (500, config.obs_dim)).astype(np.float32)
    both = np.concatenate([x, x[:, turns.obs_index[1]] * turns.obs_sign[1]])
    mean, std = input_statistics(x, turns)
    np.testing.assert_allclose(mean, both.mean(0, dtype=np.float64), atol=1e-6)
    np.testing.assert_allclose(std, both.std(0, dtype=np.float64), atol=1e-6)
    assert np.allclose(mean[turns.obs_sign[1] < 0], 0.0)  # an across component averages out with its mirror
    with pytest.raises(ValueError, match="ppo.input_norm takes its statistics from DAgger"):
        train_config.config_from_mapping({"ppo": {"input_norm": True}, "train": {"total_steps": 64}})
    with pytest.raises(ValueError, match=r"\[ppo\]: key 'input_norm' must be of type .*bool.*, got 'yes'"):
        train_config.config_from_mapping({"ppo": {"input_norm": "yes"}})
    with pytest.raises(ValueError, match="input_norm standardises the residual observer's inputs"):
        ModelSpec(obs_dim=10, dim=2, u_max=1.0, net_arch=(8,), log_std_init=0.0, goal_features=True, input_norm=True)
