"""The stand escape of the residual observer (``observer.stand_escape``, ``#stand=``): where an agent stands, held
by the field or bouncing in place, the residual is the escape push along the nearest obstacle."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from swarm_env.sim import SwarmSim
from training.observation import STAND_PUSH, ObserverConfig, ResidualObserver
from training.suite_rows import row_named

MODELS = Path(__file__).resolve().parents[1] / "training" / "models"
STRAIGHT = ObserverConfig(n_rays=8, ray_range=6.0, action="path", path_agree=1.0)


def _run_straight(observer: ObserverConfig, row: str = "scenario:apf_vs_nf_d") -> tuple[SwarmSim, list[int]]:
    """An agent that always heads straight at its goal (path action along the goal), under ``observer``'s rule;
    the steps at which a push started."""
    cfg, sampler = row_named(row).build()
    sim = SwarmSim(cfg, 1, sampler=sampler)
    sim.reset([0])
    obs = ResidualObserver(observer, sim.B, sim.N)
    obs.reset(sim)
    starts = []
    for t in range(cfg.horizon):
        before = obs.push_left.copy()
        u = obs.to_world(sim, np.tile([1.0, 0.0], (sim.B, sim.N, 1)))
        if np.any((before == 0) & (obs.push_left == STAND_PUSH - 1)):
            starts.append(t)
        sim.step(np.clip(u, -cfg.u_max, cfg.u_max))
        obs.push(sim)
        if sim.arrived.all():
            break
    return sim, starts


def test_an_agent_held_in_front_of_an_obstacle_stands_for_good_and_the_stand_escape_frees_it_in_one_push():
    """Seed 002 case D, noise-free: heading straight at the goal behind a circle, the agent stands against it for
    the whole horizon. With ``stand_escape = 0.2`` one push along the circle (after the longest lag of standing)
    takes it round, and it arrives."""
    held, none = _run_straight(STRAIGHT)
    assert not held.arrived.any() and none == []
    lag = max(STRAIGHT.lags)
    freed, starts = _run_straight(dataclasses.replace(STRAIGHT, stand_escape=0.2))
    assert freed.arrived.all()
    assert len(starts) == 1 and starts[0] >= lag, starts


def test_the_stand_escape_leaves_moving_agents_alone_and_pushes_by_u_max_along_the_surface():
    """On trap worlds under the shipped student's directions, the residual with the escape equals the plain one
    wherever no push runs; a running push is ``u_max`` long and perpendicular to the nearest obstacle's normal."""
    from swarm_env.fields.escape import surface_normal
    from training.families import make_family
    from training.policy import load

    cfg, sampler = make_family("trap_U")
    policy = load(MODELS / "mix_dagger_tangent")
    plain = policy.actor.config
    sim = SwarmSim(cfg, 24, sampler=sampler)
    sim.reset(list(range(24)))
    policy.actor.config = dataclasses.replace(plain, stand_escape=0.3)
    policy.reset_sim(sim)
    pushed = 0
    for _ in range(400):
        feats = policy.actor.features(sim)
        a, _ = policy.model.predict(feats, deterministic=True)
        a = np.asarray(a, float).reshape(sim.B, sim.N, 2)
        bare = policy.actor.observer._policy_residual(sim, a)
        u = policy.actor.observer.to_world(sim, a)
        active = policy.actor.observer.quiet == 0  # the steps since a push ended: 0 where one ran this step
        assert np.array_equal(u[~active], bare[~active])
        if active.any():
            pushed += int(active.sum())
            normal = surface_normal(sim.pos, sim.goal, sim.obstacles)[active]
            np.testing.assert_allclose(np.linalg.norm(u[active], axis=-1), cfg.u_max, rtol=1e-9)
            np.testing.assert_allclose(np.sum(u[active] * normal, axis=-1), 0.0, atol=1e-9)
        sim.step(np.clip(u, -cfg.u_max, cfg.u_max))
    assert pushed > 0  # some of the 24 stand within 400 steps, so the push's shape was checked


def test_stand_escape_is_checked_and_a_saved_model_takes_it_as_an_option_with_the_same_weights():
    """``observer.stand_escape`` refuses a negative or non-numeric reach by name; ``#stand=R`` sets it on a
    residual-observer model and keeps the weights, and is refused on a model without the observer."""
    import torch as th

    from training.policy import load

    for bad in (-0.1, "far"):
        with pytest.raises(ValueError, match="observer.stand_escape must be"):
            ObserverConfig(stand_escape=bad)
    plain, standing = load(MODELS / "mix_dagger_tangent"), load(f"{MODELS / 'mix_dagger_tangent'}#stand=0.2")
    assert plain.actor.config.stand_escape == 0.0 and "stand escape 0.2 m" in standing.name
    assert standing.actor.config == dataclasses.replace(plain.actor.config, stand_escape=0.2)
    a, b = plain.model.state_dict(), standing.model.state_dict()
    assert all(th.equal(a[k], b[k]) for k in a)
    sixth = MODELS / "mix_dagger_tangent"
    refused = (
        (f"{sixth}#stand=far", "#stand= must be a number \\(m\\), got 'far'"),
        (f"{sixth}#stand=-1", "observer.stand_escape must be"),
        (f"{MODELS / 'cup_tapf'}#stand=0.2", "#stand= needs a model trained with the residual observer"),
    )
    for spec, message in refused:
        with pytest.raises(ValueError, match=message):
            load(spec)


def test_the_shipped_seventh_version_is_the_sixths_weights_with_the_stand_escape():
    """``training/models/mix_dagger_stand`` (rolled out without the escape, saved with 0.2 m) holds the sixth
    version's weights bit for bit, and acts as the sixth with ``#stand=0.2``: the same residuals on trap worlds
    where pushes run (and differ from the sixth's); ``#stand=0`` on its path acts as the sixth."""
    import torch as th

    from training.families import make_family
    from training.policy import load

    seventh, sixth = load(MODELS / "mix_dagger_stand"), load(MODELS / "mix_dagger_tangent")
    assert seventh.actor.config == dataclasses.replace(sixth.actor.config, stand_escape=0.2)
    a, b = seventh.model.state_dict(), sixth.model.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)
    cfg, sampler = make_family("trap_U")
    policies = (
        seventh,
        load(f"{MODELS / 'mix_dagger_tangent'}#stand=0.2"),
        load(f"{MODELS / 'mix_dagger_stand'}#stand=0"),
        sixth,
    )
    sims = [SwarmSim(cfg, 8, sampler=sampler) for _ in policies]
    for sim, policy in zip(sims, policies, strict=True):
        sim.reset(list(range(8)))
        policy.reset_sim(sim)
    pushed, differs = 0, False
    for _ in range(200):
        u = [policy.act_sim(sim) for sim, policy in zip(sims, policies, strict=True)]
        np.testing.assert_array_equal(u[0], u[1])
        pushed += int((seventh.actor.observer.push_left > 0).sum())
        np.testing.assert_array_equal(u[2], u[3])
        differs |= not np.array_equal(u[0], u[2])
        for sim, action in zip(sims, u, strict=True):
            sim.step(np.clip(action, -cfg.u_max, cfg.u_max))
    assert pushed > 0 and differs
