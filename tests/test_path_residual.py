"""The path action (``observer.action = "path"`` in the goal frame; ``env.action = "path"`` on the env's own
observation, in the world frame): a student that outputs a direction of travel acts by the shortest-path teacher's
own rule, so it never holds itself in place against a field the box can beat."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from training import families
from training.imitation import Teacher
from training.observation import ObserverConfig, goal_frame
from training.path_residual import AGREE, HELD, direction_residual, path_residual
from training.shortest_path import ShortestPathFollower
from training.vec_env import SwarmVecEnv

PATH = ObserverConfig(n_rays=8, ray_range=6.0, action="path")


def _env(family: str, n_worlds: int = 6, observer: ObserverConfig = PATH, **overrides) -> SwarmVecEnv:
    cfg, sampler = families.make_family(family, **overrides)
    env = SwarmVecEnv(cfg, n_worlds, sampler=sampler, observer=observer, grid_cell=0.25)
    env.seed(4)
    env.reset()
    return env


@pytest.mark.parametrize("family", ["trap_U", "swarm_own"])
def test_the_teachers_direction_as_the_policys_output_is_the_teachers_residual(family):
    """Stepped by its teacher's goal-frame directions (the labels), the path-action env applies exactly the residual
    the teacher's own act_sim gives, step after step, one agent or a swarm with repulsion."""
    env = _env(family)
    teacher = Teacher(env, margin=0.2, replan_every=0)
    reference = ShortestPathFollower(margin=0.2, replan_every=0)
    reference.reset_sim(env.sim)
    assert float(env.action_space.high[0]) >= 1.0  # a unit direction fits the action box unclipped
    for _ in range(40):
        labels = teacher.labels()
        np.testing.assert_allclose(np.linalg.norm(labels, axis=-1), 1.0, atol=1e-6)  # unit directions
        u = env.observer.to_world(env.sim, labels.reshape(env.B, env.N, 2).astype(float))
        expected = np.clip(reference.act_sim(env.sim), -env.sim.config.u_max, env.sim.config.u_max)
        np.testing.assert_allclose(u, expected, atol=1e-5)
        env.step(labels)


def test_whatever_direction_it_picks_the_agent_moves_along_it_where_the_box_beats_the_field():
    """For every output direction, the drift F + u advances along the chosen direction wherever the field is
    weaker than the box; the residual action's "cancel the field" output, the imitated students' stall,
    leaves the same agents standing."""
    env = _env("trap_L", n_worlds=32, u_max=2.0)
    sim, rng = env.sim, np.random.default_rng(0)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))
        a = rng.normal(size=(env.B, env.N, 2))
        u = env.observer.to_world(sim, a)
        assert np.all(np.abs(u) <= sim.config.u_max + 1e-9)
        _, e, e_perp = goal_frame(sim.pos, sim.goal)
        s = a[..., :1] * e + a[..., 1:] * e_perp
        s /= np.linalg.norm(s, axis=-1, keepdims=True)
        weak = np.max(np.abs(sim.force), axis=-1) < sim.config.u_max
        drift = np.sum((sim.force + u) * s, axis=-1)
        assert weak.sum() > 20
        assert np.all(drift[weak] > 0.0), drift[weak].min()
    stand = np.clip(-sim.force, -sim.config.u_max, sim.config.u_max)
    assert np.allclose((sim.force + stand)[weak], 0.0)


def test_the_rule_never_brakes_a_field_already_heading_along_the_path():
    """Where the chosen direction is the field's and the field is at least the wanted speed, the residual is zero:
    the path action stays out of the field's way where the field works."""
    env = _env("clutter", n_worlds=8)
    sim = env.sim
    f = sim.force
    s = f / np.linalg.norm(f, axis=-1, keepdims=True)
    speed = np.minimum(sim.config.speed_cap, 0.8 * np.linalg.norm(sim.goal - sim.pos, axis=-1) / sim.config.dt)
    fast = np.linalg.norm(f, axis=-1) >= speed
    u = path_residual(sim, s)
    np.testing.assert_allclose(u[fast], 0.0, atol=1e-12)
    assert fast.any()


def test_observer_action_is_checked_and_travels_with_the_observer_settings():
    with pytest.raises(ValueError, match="observer.action must be one of .*'push'"):
        ObserverConfig(action="push")
    assert ObserverConfig(**PATH.to_mapping()).action == "path"
    assert ObserverConfig().action == "residual"
    for bad in (1.5, -2.0, True, "1"):
        with pytest.raises(ValueError, match=f"observer.path_agree must be a cosine in \\[-1, 1\\], got {bad!r}"):
            ObserverConfig(action="path", path_agree=bad)
    always = ObserverConfig(**{**PATH.to_mapping(), "path_agree": 1})
    assert ObserverConfig(**always.to_mapping()).path_agree == 1.0
    old = {k: v for k, v in PATH.to_mapping().items() if k != "path_agree"}  # a model saved before the setting
    assert ObserverConfig(**old).path_agree == AGREE == 0.85


def test_with_path_agree_one_the_agent_moves_along_the_direction_it_chose():
    """Directions 10-25 degrees off the field: with the teacher's 0.85 the rule leaves the field's sideways part,
    so the agent drifts off the chosen direction towards the field's; with 1 the drift F + u lies along it."""
    drifts = {}
    for agree in (AGREE, 1.0):
        observer = ObserverConfig(**{**PATH.to_mapping(), "path_agree": agree})
        env = _env("clutter", n_worlds=16, observer=observer)
        sim = env.sim
        f = sim.force
        _, e, e_perp = goal_frame(sim.pos, sim.goal)
        turn = np.radians(np.linspace(10, 25, env.B))[:, None, None]
        unit = f / np.linalg.norm(f, axis=-1, keepdims=True)
        s = np.cos(turn) * unit + np.sin(turn) * np.stack([-unit[..., 1], unit[..., 0]], axis=-1)
        a = np.concatenate([np.sum(s * e, -1, keepdims=True), np.sum(s * e_perp, -1, keepdims=True)], axis=-1)
        u = env.observer.to_world(sim, a)
        drift = f + u
        across = drift - np.sum(drift * s, axis=-1, keepdims=True) * s
        drifts[agree] = np.linalg.norm(across, axis=-1)[0]  # (B,): one agent a world
    # Up to 25 degrees off a field of at most 2 m/s, cancelling its sideways part fits the box unclipped.
    assert np.max(np.abs(f)) <= 2.0 + 1e-9 and sim.config.u_max >= 1.0
    np.testing.assert_allclose(drifts[1.0], 0.0, atol=1e-9)
    assert np.all(drifts[AGREE] > 0.01), drifts[AGREE]


def _fit_direction(loss: str, labels: np.ndarray, steps: int = 400) -> np.ndarray:
    """The one output vector minimising ``loss`` over ``labels`` ``(M, 2)`` by Adam (``mode``: the imitation's
    direction loss; ``mse``: the squared error)."""
    import torch as th

    from training.imitation import _mode_loss

    th.manual_seed(0)
    out = th.nn.Parameter(th.tensor([[0.3, -0.1]]))
    y = th.as_tensor(labels, dtype=th.float32)
    optim = th.optim.Adam([out], lr=0.05)
    for _ in range(steps):
        pred = out.expand(len(y), 2)
        value = th.mean(_mode_loss(pred, y, 4.0)) if loss == "mode" else th.mean((pred - y) ** 2)
        optim.zero_grad()
        value.backward()
        optim.step()
    return out.detach().numpy()[0]


def test_the_mode_loss_picks_one_way_round_where_the_mean_points_back_against_the_field():
    """Labels split 60 / 40 between two ways round a trap, 80 degrees either side of straight back: the squared
    error's answer is their mean, a short vector pointing back (the stall's direction); the mode loss ends on
    one of the two ways, and it ranks the majority's way best and the mean's direction worst."""
    import torch as th

    from training.imitation import _mode_loss

    back = np.pi
    angles = np.r_[np.full(60, back - np.radians(80)), np.full(40, back + np.radians(80))]
    labels = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    mean = _fit_direction("mse", labels)
    mode = _fit_direction("mode", labels)
    assert np.linalg.norm(mean) < 0.4 and mean[0] < 0  # short, and pointing back
    ways = np.array([labels[0], labels[-1]])
    assert np.max(ways @ mode) / np.linalg.norm(mode) > 0.999
    assert abs(np.linalg.norm(mode) - 1.0) < 0.05

    def total(direction):
        d = th.as_tensor(np.broadcast_to(direction, labels.shape).copy(), dtype=th.float32)
        return float(th.mean(_mode_loss(d, th.as_tensor(labels, dtype=th.float32), 4.0)))

    assert total(ways[0]) < total(ways[1]) < total(mean / np.linalg.norm(mean))


def test_a_saved_path_model_acts_by_another_agree_cosine_on_request():
    """``#path_agree=1`` on a model path: the same weights, the rule of the cosine asked for; bad requests are
    refused with the option and the value named."""
    from pathlib import Path

    from training.policy import load

    model = Path(__file__).resolve().parents[1] / "training" / "models" / "mix_dagger_path_mode"
    assert load(model).actor.config.path_agree == AGREE
    always = load(f"{model}#path_agree=1")
    assert always.actor.config.path_agree == 1.0 and always.actor.config.action == "path"
    both = load(f"{model}#path_agree=1#blank=history")
    assert both.actor.config.path_agree == 1.0 and both.actor.blank == ("history",)
    for spec, message in ((f"{model}#path_agree=2", r"observer.path_agree must be a cosine in \[-1, 1\], got 2.0"),
                          (f"{model}#path_agree=x", "#path_agree= must be a number, got 'x'"),
                          (f"{model}#agree=1", "unknown model option"),
                          (f"{model}#path_agree=1#path_agree=0", "given twice"),
                          (f"{model.parent / 'mix_dagger'}#path_agree=1", "needs a path-action model")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            load(spec)
    # The suite takes the option on a labelled or bare --policy; the "=" of the option is no label's.
    from training.suite import make_policy, parse_policies

    specs = parse_policies([f"a={model}#path_agree=1", f"{model}#path_agree=1"])
    assert specs == {"a": f"{model}#path_agree=1", "mix_dagger_path_mode#path_agree=1": f"{model}#path_agree=1"}
    assert make_policy(specs["a"]).actor.config.path_agree == 1.0


def _imitated_weights(observer: ObserverConfig, family: str = "trap_U", **changes) -> tuple[dict, ObserverConfig]:
    """The actor's weights after two short DAgger iterations of the mode loss on ``family`` with ``observer``, and
    the observer settings the env holds afterwards."""
    import torch as th
    from stable_baselines3 import PPO

    from training.imitation import ImitationSection, imitate

    th.manual_seed(0)
    env = _env(family, n_worlds=8, observer=observer)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32]}, seed=0, device="cpu")
    section = ImitationSection(teacher="shortest", iterations=2, steps_per_iteration=60, epochs=1, batch_size=512,
                               value_rounds=0, **{"loss": "mode", **changes})  # fmt: skip
    imitate(model, env, section, seed=0)
    return {k: v.clone() for k, v in model.policy.state_dict().items()}, env.observer.config


def _assert_rollouts_as_plain(plain: ObserverConfig, own: ObserverConfig, family: str = "trap_U", **rollout) -> None:
    """An observer ``own`` rolled out with the setting ``rollout`` ends on the weights of ``plain`` bit for bit and
    keeps its own settings afterwards; rolled out by its own settings, the states and so the weights differ."""
    import torch as th

    plains, _ = _imitated_weights(plain, family)
    rolled, after = _imitated_weights(own, family, **rollout)
    owns, _ = _imitated_weights(own, family)
    assert after == own
    assert all(th.equal(plains[k], rolled[k]) for k in plains)
    assert not all(th.equal(plains[k], owns[k]) for k in plains)


def test_rollouts_by_the_teachers_rule_train_its_weights_for_a_model_that_acts_by_another():
    """``imitation.rollout_path_agree``: DAgger's rollouts act by that cosine, so an observer of 1 rolled out by the
    teacher's 0.85 ends on the weights of an observer of 0.85 bit for bit, and keeps its own 1 afterwards; rolled
    out by 1 itself, the states and so the weights differ. Bad values are refused by name."""
    from training.imitation import ImitationSection

    always = ObserverConfig(**{**PATH.to_mapping(), "path_agree": 1.0})
    _assert_rollouts_as_plain(PATH, always, rollout_path_agree=AGREE)
    for bad in (1.5, True, "0.85"):
        message = f"imitation.rollout_path_agree must be a cosine in \\[-1, 1\\], got {bad!r}"
        with pytest.raises(ValueError, match=message):
            ImitationSection(teacher="shortest", rollout_path_agree=bad)
    with pytest.raises(ValueError, match="rollout_path_agree sets the path rule: it needs the observer's action"):
        _imitated_weights(ObserverConfig(n_rays=8, ray_range=6.0), loss="mse", rollout_path_agree=AGREE)


def test_rollouts_with_the_policys_opening_train_the_weights_of_a_model_that_opens_by_tangentbug():
    """``imitation.rollout_opening``: an observer that opens by TangentBug's rule, rolled out with the policy's
    opening, ends on the weights of one that never does, bit for bit, and keeps its own opening afterwards; rolled
    out with its own, the first steps and so the weights differ. Bad values are refused by name."""
    from training.imitation import ImitationSection

    _assert_rollouts_as_plain(PATH, dataclasses.replace(PATH, opening="tangent"), rollout_opening="policy")
    with pytest.raises(ValueError, match="imitation.rollout_opening must be one of"):
        ImitationSection(teacher="shortest", rollout_opening="bug2")


def test_rollouts_without_the_sight_gate_train_the_weights_of_a_model_that_has_none():
    """``imitation.rollout_sight_margin``: an observer with the sight gate, rolled out without it, ends on the
    weights of one that has none, bit for bit, and keeps its own gate afterwards; rolled out with its own gate,
    the states and so the weights differ. Bad values and a model the gate cannot act on are refused by name."""
    from training.imitation import ImitationSection

    wide = dataclasses.replace(PATH, ray_range=12.0)
    _assert_rollouts_as_plain(wide, dataclasses.replace(wide, sight_margin=1.0), rollout_sight_margin=0.0)
    for bad in (-1.0, "far"):
        with pytest.raises(ValueError, match="imitation.rollout_sight_margin must be"):
            ImitationSection(teacher="shortest", rollout_sight_margin=bad)
    with pytest.raises(ValueError, match="rollout_sight_margin sets the observer's sight gate: it needs the residual"):
        _imitated_weights(ObserverConfig(n_rays=8, ray_range=6.0), loss="mse", rollout_sight_margin=0.0)


def test_rollouts_without_the_stand_escape_train_the_weights_of_a_model_that_has_none():
    """``imitation.rollout_stand_escape``: an observer with the stand escape, rolled out without it, ends on the
    weights of one that has none, bit for bit, and keeps its own escape afterwards; rolled out with its own (a reach
    at which the short rollouts' agents do stand), the states and so the weights differ. Bad values and a model
    without the residual observer are refused by name."""
    from stable_baselines3 import PPO

    from training.imitation import ImitationSection, imitate

    _assert_rollouts_as_plain(PATH, dataclasses.replace(PATH, stand_escape=2.0), rollout_stand_escape=0.0)
    for bad in (-0.2, "still"):
        with pytest.raises(ValueError, match="imitation.rollout_stand_escape must be"):
            ImitationSection(teacher="shortest", rollout_stand_escape=bad)
    world = _world_env("cup3d", n_worlds=2)  # the env's own observation: no residual observer
    model = PPO("MlpPolicy", world, policy_kwargs={"net_arch": [32]}, seed=0, device="cpu")
    section = ImitationSection(teacher="shortest", iterations=1, steps_per_iteration=5, loss="mode",
                               value_rounds=0, rollout_stand_escape=0.0)  # fmt: skip
    with pytest.raises(ValueError, match="rollout_stand_escape sets the observer's stand escape: it needs the resid"):
        imitate(model, world, section, seed=0)


def test_rollouts_without_the_field_check_train_the_weights_of_a_model_that_has_none():
    """``imitation.rollout_field_check``: an observer with the field check, rolled out without it, ends on the
    weights of one that has none, bit for bit, and keeps its own check afterwards; rolled out with its own (on
    clutter, where the field alone arrives and the check zeroes the residual), the states and so the weights differ.
    A model without the residual observer is refused by name (bad values: ``tests/test_field_check.py``)."""
    from stable_baselines3 import PPO

    from training.imitation import ImitationSection, imitate

    _assert_rollouts_as_plain(PATH, dataclasses.replace(PATH, field_check=20), "clutter", rollout_field_check=0)
    world = _world_env("cup3d", n_worlds=2)
    model = PPO("MlpPolicy", world, policy_kwargs={"net_arch": [32]}, seed=0, device="cpu")
    section = ImitationSection(teacher="shortest", iterations=1, steps_per_iteration=5, loss="mode",
                               value_rounds=0, rollout_field_check=0)  # fmt: skip
    with pytest.raises(ValueError, match="rollout_field_check sets the observer's field check: it needs the residual"):
        imitate(model, world, section, seed=0)


def test_the_shipped_fifth_version_is_the_fourths_weights_acted_by_the_rule_of_one():
    """``training/models/mix_dagger_path_cancel`` (rolled out by 0.85, saved with 1.0) holds the fourth version's
    weights bit for bit and acts by ``path_agree`` 1; ``#path_agree=`` still overrides it."""
    from pathlib import Path

    import torch as th

    from training.policy import load

    models = Path(__file__).resolve().parents[1] / "training" / "models"
    fifth, fourth = load(models / "mix_dagger_path_cancel"), load(models / "mix_dagger_path_mode")
    assert fifth.actor.config.path_agree == 1.0 and fourth.actor.config.path_agree == AGREE
    assert fifth.actor.config == dataclasses.replace(fourth.actor.config, path_agree=1.0)
    a, b = fifth.model.state_dict(), fourth.model.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)
    assert load(f"{models / 'mix_dagger_path_cancel'}#path_agree=0.85").actor.config.path_agree == AGREE


def test_the_corner_push_advances_farthest_along_the_direction_where_the_rule_would_stand():
    """``push = "corner"``: where the rule's drift would not advance along ``s``, the residual is the box corner
    ``u_max sign(s)``, which maximises the advance ``(F + u).s`` over the whole box; at random states round L
    traps, most fallbacks advance more than 0.1 m/s faster by it than by the teacher's parallel push.
    ``freeing`` takes the corner only where it advances and the parallel push would not."""
    env = _env("trap_L", n_worlds=64)
    sim, rng = env.sim, np.random.default_rng(1)
    u_max = sim.config.u_max
    gains, freed = [], []
    for _ in range(6):
        env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))
        s = rng.normal(size=(env.B, env.N, 2))
        s /= np.linalg.norm(s, axis=-1, keepdims=True)
        parallel, corner = path_residual(sim, s), path_residual(sim, s, push="corner")
        fallback = ~np.all(np.isclose(parallel, corner), axis=-1)
        np.testing.assert_allclose(corner[fallback], u_max * np.sign(s[fallback]))
        np.testing.assert_array_equal(parallel[~fallback], corner[~fallback])  # the rule itself is unchanged
        advance = {name: np.sum((sim.force + u) * s, axis=-1) for name, u in (("p", parallel), ("c", corner))}
        boxes = rng.uniform(-u_max, u_max, (256, *s.shape))  # any residual in the box advances no farther
        best_random = np.max(np.sum((sim.force + boxes) * s, axis=-1), axis=0)
        assert np.all(advance["c"][fallback] >= best_random[fallback] - 1e-9)
        assert np.all(advance["c"][fallback] >= advance["p"][fallback] - 1e-9)
        gains.append(advance["c"][fallback] - advance["p"][fallback])
        # freeing: the corner only where it advances by HELD u_max and the parallel push would not
        freeing = path_residual(sim, s, push="freeing")
        fires = ~np.all(np.isclose(freeing, parallel), axis=-1)
        np.testing.assert_allclose(freeing[fires], corner[fires])
        assert np.all(advance["c"][fires] >= HELD * u_max) and np.all(advance["p"][fires] < HELD * u_max)
        kept = fallback & ~fires  # corner pushes that freeing leaves parallel: the corner would not free them
        assert np.all((advance["c"][kept] < HELD * u_max) | (advance["p"][kept] >= HELD * u_max))
        freed.append(fires.sum())
    gains = np.concatenate(gains)
    assert gains.size > 20 and np.mean(gains > 0.1) > 0.5, gains
    assert sum(freed) > 5, freed
    with pytest.raises(ValueError, match="push must be one of \\('parallel', 'corner', 'freeing'\\), got 'box'"):
        path_residual(sim, s, push="box")


def test_observer_path_push_is_checked_travels_with_the_settings_and_acts_in_to_world():
    for bad in ("box", 1, None):
        message = f"observer.path_push must be one of \\['parallel', 'corner', 'freeing'\\], got {bad!r}"
        with pytest.raises(ValueError, match=message):
            ObserverConfig(action="path", path_push=bad)
    corner = ObserverConfig(**{**PATH.to_mapping(), "path_push": "corner"})
    assert ObserverConfig(**corner.to_mapping()).path_push == "corner"
    old = {k: v for k, v in PATH.to_mapping().items() if k != "path_push"}  # a model saved before the setting
    assert ObserverConfig(**old).path_push == "parallel"
    env = _env("trap_L", n_worlds=16, observer=corner)
    sim = env.sim
    a = np.random.default_rng(2).normal(size=(env.B, env.N, 2))
    _, e, e_perp = goal_frame(sim.pos, sim.goal)
    s = a[..., :1] * e + a[..., 1:] * e_perp
    s /= np.linalg.norm(s, axis=-1, keepdims=True)
    np.testing.assert_allclose(env.observer.to_world(sim, a), path_residual(sim, s, AGREE, push="corner"))


def test_a_saved_path_model_acts_by_the_corner_push_on_request_with_the_same_weights():
    from pathlib import Path

    import torch as th

    from training.policy import load

    model = Path(__file__).resolve().parents[1] / "training" / "models" / "mix_dagger_path_cancel"
    plain, corner = load(model), load(f"{model}#path_push=corner")
    assert plain.actor.config.path_push == "parallel"
    assert corner.actor.config == dataclasses.replace(plain.actor.config, path_push="corner")
    a, b = plain.model.state_dict(), corner.model.state_dict()
    assert all(th.equal(a[k], b[k]) for k in a)
    residual_model = model.parent / "mix_dagger"
    for spec, message in ((f"{model}#path_push=box", "observer.path_push must be one of"),
                          (f"{residual_model}#path_push=corner", "needs a path-action model")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            load(spec)


# -- the path action on the env's own observation (``env.action = "path"``: the 3-D residual) --------------------
def _world_env(family: str = "swarm3d", n_worlds: int = 3, **overrides) -> SwarmVecEnv:
    cfg, sampler = families.make_family(family, **overrides)
    env = SwarmVecEnv(cfg, n_worlds, sampler=sampler, progress="euclidean", grid_cell=0.25, action="path")
    env.seed(5)
    env.reset()
    return env


@pytest.mark.parametrize("family", ["cup3d", "swarm3d"])
def test_the_env_path_action_steps_the_teachers_world_directions_as_its_residual(family):
    """Without an observer the labels are the teacher's world-frame unit directions, and stepping them applies the
    teacher's own residual, in 3-D, one drone or eight with repulsion."""
    env = _world_env(family)
    assert env.path_action and env.observer is None
    teacher = Teacher(env, margin=0.2, replan_every=0)
    reference = ShortestPathFollower(margin=0.2, replan_every=0)
    reference.reset_sim(env.sim)
    for _ in range(25):
        labels = teacher.labels()
        np.testing.assert_allclose(np.linalg.norm(labels, axis=-1), 1.0, atol=1e-6)
        np.testing.assert_allclose(labels.reshape(env.B, env.N, 3), reference.direction(env.sim), atol=1e-6)
        before = env.sim.pos.copy()
        expected = reference.act_sim(env.sim)
        u = direction_residual(env.sim, labels.reshape(env.B, env.N, 3).astype(float))
        np.testing.assert_allclose(u, expected, atol=1e-5)
        env.step(labels)
        moved = ~env.sim.arrived
        assert np.all(np.isfinite(env.sim.pos)) and np.any(np.linalg.norm(env.sim.pos - before, axis=-1)[moved] > 0)


def test_a_zero_direction_means_the_goals_and_the_rule_keeps_the_box():
    """An output shorter than 1e-6 is read as the goal's direction; any output's residual stays in the box."""
    env = _world_env("cup3d", n_worlds=4)
    sim = env.sim
    to_goal = sim.goal - sim.pos
    goal_way = path_residual(sim, to_goal / np.linalg.norm(to_goal, axis=-1, keepdims=True))
    np.testing.assert_allclose(direction_residual(sim, np.zeros_like(sim.pos)), goal_way)
    rng = np.random.default_rng(1)
    u = direction_residual(sim, rng.normal(size=sim.pos.shape) * 5.0)
    assert np.all(np.abs(u) <= sim.config.u_max + 1e-12)


def test_env_path_action_is_checked_by_name_where_it_is_set():
    """``action`` of the env, the config's ``env.action`` and a model spec's: a bad value, a path action with the
    observer (which says it itself) and a path action on RLlib are refused, each naming the field."""
    from training.archive import ModelSpec
    from training.config import EnvSection, TrainConfig, TrainSection

    cfg, sampler = families.make_family("cup3d")
    with pytest.raises(ValueError, match="action must be one of"):
        SwarmVecEnv(cfg, 1, sampler=sampler, progress="euclidean", action="direction")
    with pytest.raises(ValueError, match="path_agree must be a cosine"):
        SwarmVecEnv(cfg, 1, sampler=sampler, progress="euclidean", action="path", path_agree=2.0)
    trap, trap_sampler = families.make_family("trap_U")
    with pytest.raises(ValueError, match="with an observer set observer.action"):
        SwarmVecEnv(trap, 1, sampler=trap_sampler, observer=PATH, action="path")
    with pytest.raises(ValueError, match="env.action must be one of"):
        EnvSection(family="cup3d", action="push")
    with pytest.raises(ValueError, match="env.path_agree must be a cosine"):
        EnvSection(family="cup3d", action="path", path_agree=-3)
    with pytest.raises(ValueError, match="set env.observer.action instead"):
        EnvSection(family="", mixture=({"family": "trap_U"},), action="path")
    with pytest.raises(ValueError, match="env.action = 'path' runs with train.backend 'sb3' only"):
        TrainConfig(env=EnvSection(family="cup3d", action="path"), train=TrainSection(backend="rllib"))
    spec = {"obs_dim": 10, "dim": 3, "u_max": 1.5, "net_arch": (8,), "log_std_init": 0.0, "goal_features": False}
    assert ModelSpec(**spec, action="path").action == "path"
    with pytest.raises(ValueError, match="action must be one of"):
        ModelSpec(**spec, action="paths")
    with pytest.raises(ValueError, match="its observer says it"):
        ModelSpec(**{**spec, "dim": 2, "obs_dim": PATH.obs_dim}, observer=PATH.to_mapping(), action="path")
    env = _world_env("cup3d", n_worlds=1)
    env.reset()
    with pytest.raises(ValueError, match="actions must be finite and within"):
        env.step(np.array([[np.nan, 0.0, 0.0]], np.float32))


def _path_model(tmp_path, agree: float = AGREE):
    """A small untrained world-frame path-action model saved as the trainer saves one, and its archive's path."""
    from stable_baselines3 import PPO

    from training.archive import ModelSpec, policy_kwargs, save_model

    env = _world_env("swarm3d", n_worlds=1)
    spec = ModelSpec(obs_dim=env.observation_space.shape[0], dim=3, u_max=float(env.action_space.high[0]),
                     net_arch=(16,), log_std_init=0.0, goal_features=True, action="path", path_agree=agree)  # fmt: skip
    model = PPO("MlpPolicy", env, policy_kwargs=policy_kwargs(spec), seed=0, device="cpu", n_steps=8, batch_size=8)
    path = tmp_path / "model.zip"
    save_model(model, path, spec)
    return path


def test_a_saved_env_path_model_acts_by_the_rule_on_the_sim_the_env_and_the_quadrotor(tmp_path):
    """Loaded, a world-frame path-action model is a ``SimPolicy`` whose residuals are the rule on its outputs'
    directions; the PettingZoo env face gives the same actions; it flies the quadrotor swarm on the point layout;
    ``#path_agree=`` changes the rule's cosine, ``#path_push=`` and a batch of bare observations are refused."""
    from baselines.policies import SimPolicy
    from swarm_env import SwarmEnv, get_scenario
    from training.policy import PathPolicy, load
    from training.suite import as_sim_policy

    path = _path_model(tmp_path)
    policy = load(path)
    assert isinstance(policy, PathPolicy) and isinstance(policy, SimPolicy) and as_sim_policy(policy) is policy
    env = _world_env("swarm3d", n_worlds=2)
    sim = env.sim
    policy.reset_sim(sim)
    u = policy.act_sim(sim)
    outputs, _ = policy.model.predict(sim.observe().reshape(sim.B * sim.N, -1), deterministic=True)
    np.testing.assert_allclose(u, direction_residual(sim, np.asarray(outputs, float).reshape(sim.B, sim.N, 3)))
    assert np.all(np.abs(u) <= sim.config.u_max + 1e-12)
    with pytest.raises(ValueError, match="outputs directions of travel"):
        policy.act_batch(sim.observe().reshape(sim.B * sim.N, -1))
    assert load(f"{path}#path_agree=1").agree == 1.0 and policy.agree == AGREE
    for spec, message in ((f"{path}#path_push=corner", "#path_push= is for a model on the residual observer"),
                          (f"{path}#sight=1", "#sight= is for a model on the residual observer"),
                          (f"{path}#path_agree=7", "must be a cosine")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            load(spec)
    # The quadrotor swarm (16 drones, u_max 1): its rows are the point layout plus attitude and body rates.
    quad = SwarmEnv(get_scenario("swarm16_3d"))
    obs, _ = quad.reset(seed=3)
    policy.reset(quad, seed=3)
    acts = policy.act(obs)
    np.testing.assert_allclose(
        np.stack([acts[a] for a in quad.possible_agents]), policy.act_sim(quad.sim)[0], rtol=1e-6
    )
    assert all(np.all(np.abs(a) <= quad.config.u_max + 1e-6) for a in acts.values())
    quad.step(acts)


def test_the_residual_models_on_the_envs_observation_refuse_path_options(tmp_path):
    """A residual model on the env's own observation has no rule to change: ``#path_agree=`` is refused, not
    ignored."""
    from pathlib import Path

    from training.policy import load

    model = Path(__file__).resolve().parents[1] / "training" / "models" / "cup3d_sym_sw9"
    with pytest.raises(ValueError, match="need a path-action model; its action is 'residual'"):
        load(f"{model}#path_agree=1")


def test_dagger_on_world_directions_fits_unit_labels_and_rolls_out_by_its_own_cosine():
    """DAgger with ``env.action = "path"``: the mode loss is accepted (directions), ``rollout_path_agree`` swaps the
    env's cosine for the rollouts and restores it after; the student's outputs turn toward the teacher's labels."""
    import torch as th
    from stable_baselines3 import PPO

    from training.imitation import ImitationSection, imitate, policy_mean

    th.manual_seed(0)
    env = _world_env("cup3d", n_worlds=4)
    env.set_path_agree(1.0)
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [32]}, seed=0, device="cpu")
    section = ImitationSection(teacher="shortest", iterations=2, steps_per_iteration=40, epochs=10, batch_size=256,
                               value_rounds=0, loss="mode", mode_kappa=8.0, replan_every=0,
                               rollout_path_agree=AGREE)  # fmt: skip
    seen: list[float] = []
    step = env.step_wait

    def spy():
        seen.append(env.path_agree)
        return step()

    env.step_wait = spy

    def start_cosines() -> np.ndarray:
        """The student's cosine to the teacher's label at the start states of the rollouts' first layouts."""
        env.seed(0)  # as imitate seeds the env
        obs = env.reset()
        teacher = Teacher(env, margin=section.margin, replan_every=0)
        labels = teacher.labels()
        teacher.close()
        with th.no_grad():
            out = policy_mean(model.policy, th.as_tensor(obs)).numpy()
        return np.sum(out * labels, axis=-1) / np.linalg.norm(out, axis=-1)

    before = start_cosines()
    rows = imitate(model, env, section, seed=0)
    assert set(seen) == {AGREE} and env.path_agree == 1.0
    assert rows[-1]["loss"] < rows[0]["loss"]
    after = start_cosines()
    assert after.mean() > 0.7 and np.all(after > before), (before, after)  # every start turned toward its label


def test_dagger_with_a_crop_plans_the_teachers_maps_on_windows_and_labels_as_without(monkeypatch):
    """``imitation.crop`` reaches the teacher: its maps are planned on each world's window, and the labels of the
    rollouts, the fitted weights with them, are those of the whole grid."""
    import torch as th
    from stable_baselines3 import PPO

    from training import geodesic
    from training.imitation import ImitationSection, imitate

    windows: list[int] = []
    window = geodesic.GeodesicMaps._window

    def spy(self, layout, points):
        found = window(self, layout, points)
        windows.append(self.grid.size if found is None else found.grid.size)
        return found

    monkeypatch.setattr(geodesic.GeodesicMaps, "_window", spy)
    weights = []
    for crop in (0.0, 1.5):
        th.manual_seed(0)
        env = _world_env("cup3d", n_worlds=3)
        model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": [16]}, seed=0, device="cpu")
        section = ImitationSection(teacher="shortest", iterations=2, steps_per_iteration=30, epochs=2,
                                   batch_size=128, value_rounds=0, loss="mode", replan_every=0, crop=crop)  # fmt: skip
        windows.clear()
        imitate(model, env, section, seed=0)
        cells = np.asarray(windows)
        whole = geodesic.Grid.over(env.sim.low, env.sim.high, 0.25).size
        assert cells.size >= 3 and (np.all(cells == whole) if crop == 0 else np.all(cells < 0.5 * whole)), cells
        weights.append(th.cat([p.detach().flatten() for p in model.policy.parameters()]))
    assert th.equal(weights[0], weights[1])


@pytest.mark.parametrize("config", ["mix3d_path", "mix3d_path_crowd"])
def test_the_3d_path_config_builds_path_envs_and_saves_the_action_with_the_model(config):
    """``training/configs/mix3d_path.toml`` and the shipped ``mix3d_path_crowd.toml``: every component env acts by
    directions, and the spec the trainer saves carries the action and its cosine, so a loaded model acts by the
    rule it was trained with. The crowd config's worlds hold 1 to 16 drones."""
    from pathlib import Path

    from stable_baselines3 import PPO

    from training.builders import evaluation_sets, make_vec_env
    from training.checkpoints import model_spec
    from training.config import load_config

    cfg = load_config(Path(__file__).resolve().parents[1] / "training" / "configs" / f"{config}.toml")
    assert cfg.env.action == "path" and cfg.imitation.loss == "mode"
    small = dataclasses.replace(cfg.env, mixture=tuple({**c, "n_worlds": 2, "splits": 1} for c in cfg.env.mixture))
    venv = make_vec_env(small)
    assert all(e.path_action and e.path_agree == cfg.env.path_agree for e in venv.envs)
    drones = {e.sim.N for e in venv.envs}
    assert drones == ({1, 6, 8, 16} if config == "mix3d_path_crowd" else {1, 6, 8}), drones
    # The run's evaluation covers every component's layouts: one family on other parameters is a set of its own.
    sets = {label: scenario.n_agents for label, scenario, _ in evaluation_sets(cfg.env)}
    expected = {"cup3d/tapf": 1, "swarm3d/tapf": 8, "clutter3d/tapf": 6}
    if config == "mix3d_path_crowd":
        expected.update({"clutter3d/tapf (n_agents=16, spacing=1.2)": 16, "clutter3d/tapf (n_agents=1)": 1})
    assert sets == expected, sets
    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": [8]}, device="cpu", n_steps=8, batch_size=8)
    spec = model_spec(cfg, model)
    assert spec.action == "path" and spec.path_agree == cfg.env.path_agree and spec.observer is None


def test_the_sight_gate_leaves_the_field_alone_exactly_where_the_goal_is_in_clear_sight():
    """``observer.sight_margin``: the residual is zero where the goal is within ``ray_range`` and the segment to it
    keeps the margin beyond the agent radius (checked on 200 points of every segment), the path rule elsewhere."""
    from swarm_env.geometry import signed_distance
    from training.observation import in_sight

    gated = dataclasses.replace(PATH, ray_range=12.0, sight_margin=0.5)
    env = _env("clutter", n_worlds=24, observer=gated)
    sim, rng = env.sim, np.random.default_rng(3)
    counts = np.zeros(2, int)
    for _ in range(30):
        d, e, _ = goal_frame(sim.pos, sim.goal)
        seen = in_sight(sim, d, e, gated.ray_range, gated.sight_margin)
        counts += seen.sum(), (~seen).sum()
        t = np.linspace(0.0, 1.0, 200)
        points = sim.pos[..., None, :] + t[:, None] * (d[..., None, None] * e[..., None, :])
        sd = signed_distance(points.reshape(env.B, -1, 2), sim.obstacles).min(-1).reshape(points.shape[:-1])
        clear = (sd >= sim.config.agent_radius + gated.sight_margin - 1e-6).all(-1)
        assert np.all(clear[seen]) and np.all(d[seen] <= gated.ray_range)
        a = rng.normal(size=(env.B, env.N, 2))
        u = env.observer.to_world(sim, a)
        assert np.all(u[seen] == 0.0) and np.any(u[~seen] != 0.0)
        env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))
    assert counts.min() > 20, counts


def test_sight_margin_is_checked_and_a_saved_path_model_takes_it_as_an_option_with_the_same_weights():
    """``observer.sight_margin`` refuses a negative or non-numeric margin and any action but ``path``, by name;
    ``#sight=M`` on a path-action model's path sets it and keeps the weights, and is refused on other models."""
    from pathlib import Path

    import torch as th

    from training.policy import load

    for bad, message in ((-0.5, "observer.sight_margin must be"), ("wide", "observer.sight_margin must be")):
        with pytest.raises(ValueError, match=message):
            ObserverConfig(action="path", sight_margin=bad)
    with pytest.raises(ValueError, match="observer.sight_margin = 0.5 needs action = 'path', got 'residual'"):
        ObserverConfig(action="residual", sight_margin=0.5)
    model = Path(__file__).resolve().parents[1] / "training" / "models" / "mix_dagger_path_cancel"
    plain, gated = load(model), load(f"{model}#sight=1.0")
    assert plain.actor.config.sight_margin == 0.0 and "sight 1 m" in gated.name
    assert gated.actor.config == dataclasses.replace(plain.actor.config, sight_margin=1.0)
    a, b = plain.model.state_dict(), gated.model.state_dict()
    assert all(th.equal(a[k], b[k]) for k in a)
    for spec, message in ((f"{model}#sight=far", "#sight= must be a number \\(m\\), got 'far'"),
                          (f"{model}#sight=-1", "observer.sight_margin must be"),
                          (f"{model.parent / 'mix_dagger'}#sight=1", "#sight= needs a path-action model")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            load(spec)


def test_the_sight_release_lets_go_of_the_hpf_agents_the_gate_leaves_resting_short():
    """``observer.sight_release`` (``#release=0.5``): on the worlds of the next test, where the gated seventh version
    rests short of the goal in sight of it, an agent that stands within 0.5 m of its goal is let go by the gate and
    the path rule brings it in: at least 12 of 16 arrive, as without the gate. Bad values are refused by name."""
    from pathlib import Path

    from swarm_env.sim import SwarmSim
    from training.evaluation import run_episodes
    from training.families import make_family
    from training.mixture import default_field_overrides
    from training.policy import load

    cfg, sampler = make_family("trap_U", **default_field_overrides("hpf"))
    seeds = list(range(16))
    seventh = Path(__file__).resolve().parents[1] / "training" / "models" / "mix_dagger_stand"
    arrived = {}
    for spec in (f"{seventh}#sight=1.0", f"{seventh}#sight=1.0#release=0.5"):
        sim = SwarmSim(cfg, len(seeds), sampler=sampler)
        sim.reset(seeds)
        policy = load(spec)
        arrived[spec] = int((run_episodes(sim, policy)["success"] > 0).sum())
    assert arrived[f"{seventh}#sight=1.0"] <= 4 and arrived[f"{seventh}#sight=1.0#release=0.5"] >= 12, arrived
    assert policy.actor.observer.released.any() and policy.actor.config.sight_release == 0.5
    assert "sight release 0.5 m" in policy.name
    for bad, message in (("-1", "observer.sight_release must be"), ("near", "#release= must be a number")):
        with pytest.raises(ValueError, match=message):
            load(f"{seventh}#release={bad}")
    with pytest.raises(ValueError, match="#release= needs a model trained with the residual observer"):
        load(f"{seventh.parent / 'cup_tapf'}#release=0.5")


def test_the_sight_gate_leaves_hpf_agents_resting_short_of_a_goal_the_walls_push_at():
    """Why the sight gate is not shipped: on the training mixture's ``trap_U`` worlds with its hpf gains, the walls
    still push at the goal, so the field's rest point lies ``|F(goal)| goal_core^2 / (2 k_att)`` short of it
    (``swarm_env.fields.hpf``), beyond the 0.1 m tolerance. The shipped residual's path rule brings the agents in
    across it; with ``#sight=1.0`` the field alone acts once the goal is in sight, and the agents rest at that
    offset, in sight of the goal, never arriving."""
    from pathlib import Path

    from swarm_env.sim import SwarmSim
    from training.evaluation import run_episodes
    from training.families import make_family
    from training.mixture import default_field_overrides
    from training.observation import in_sight
    from training.policy import load

    cfg, sampler = make_family("trap_U", **default_field_overrides("hpf"))
    seeds = list(range(16))
    sixth = Path(__file__).resolve().parents[1] / "training" / "models" / "mix_dagger_tangent"
    success = {}
    for spec in (str(sixth), f"{sixth}#sight=1.0"):
        sim = SwarmSim(cfg, len(seeds), sampler=sampler)
        sim.reset(seeds)
        success[spec] = run_episodes(sim, load(spec))["success"] > 0
    p = sim.field.params
    rest = np.linalg.norm(sim.field.force(sim.goal.copy(), sim.goal, geometry=sim._geometry()), axis=-1)
    rest = rest[:, 0] * p.goal_core**2 / (2 * p.k_att)
    d, e, _ = goal_frame(sim.pos, sim.goal)
    short = ~success[f"{sixth}#sight=1.0"]
    assert success[str(sixth)].sum() >= 12 and short.sum() >= 12, success
    assert np.all(in_sight(sim, d, e, 12.0, 1.0)[short, 0])
    np.testing.assert_allclose(d[short, 0], rest[short], atol=0.02)
    assert np.all(rest[short] > cfg.goal_tolerance)
