"""The field check (``training.field_check``, ``observer.field_check``, ``#field=``): the world imagined forward by
the field alone tells which agents it brings home, and the residual leaves those to the field."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from swarm_env.sim import SwarmSim
from training.field_check import field_arrivals
from training.observation import ObserverConfig
from training.suite_rows import row_named

MODELS = Path(__file__).resolve().parents[1] / "training" / "models"


def _state(sim: SwarmSim) -> list[np.ndarray]:
    return [sim.pos.copy(), sim.vel.copy(), sim.goal.copy(), sim.t.copy(), sim.arrived.copy(), sim.force.copy(),
            sim.target_offset.copy(), sim.escape.remaining.copy(), sim.escape.hand.copy()]  # fmt: skip


def _noise_free(row: str, n: int, **changes) -> SwarmSim:
    cfg, sampler = row_named(row).build()
    sim = SwarmSim(dataclasses.replace(cfg, sigma=0.0, **changes), n, sampler=sampler)
    sim.reset(list(range(n)))
    return sim


def _run_out(sim: SwarmSim, other: SwarmSim) -> np.ndarray:
    """Step ``sim`` and ``other`` by the field alone to the horizon; the agents of ``sim`` that arrive touching no
    obstacle and no other agent before they do."""
    touched = (sim.in_contact_obstacle | sim.in_contact_agent) & ~sim.arrived
    while not np.all(sim.t >= sim.config.horizon):
        for world in (sim, other):
            world.step(np.zeros((world.B, world.N, world.dim)))
        touched |= (sim.in_contact_obstacle | sim.in_contact_agent) & ~sim.arrived
    return sim.arrived & ~touched


@pytest.mark.parametrize(
    "row",
    ["clutter", "trap_l", "swarm8_u", "scenario:hpf_area", "scenario:edge_parking", "scenario:apf_vs_nf_b",
     "scenario:hpf_rect_corners"],
)  # fmt: skip
def test_the_imagined_field_arrives_exactly_where_the_field_alone_does(row):
    """Without noise, the agents ``field_arrivals`` finds arriving, from the start and from a state 30 steps into an
    episode of random residuals, are those that the field alone brings in before the horizon from there without a
    contact; the simulator it looked from is left as it was, so that it steps on as one never looked from."""
    rng = np.random.default_rng(0)
    sim, twin = _noise_free(row, 6), _noise_free(row, 6)
    u_max = sim.config.u_max
    for _ in range(30):
        u = rng.uniform(-u_max, u_max, (sim.B, sim.N, sim.dim))
        sim.step(u)
        twin.step(u)
    for start, other in ((_noise_free(row, 6), _noise_free(row, 6)), (sim, twin)):
        before = _state(start)
        home = field_arrivals(start)
        for a, b in zip(before, _state(start), strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(home, _run_out(start, other))
        np.testing.assert_array_equal(start.pos, other.pos)  # ``other`` was never looked from


def test_a_way_home_through_an_obstacle_is_no_way_home():
    """``hpf_rect_corners`` (the rectangle enters the field as its four corner points): after 20 noisy steps of
    the field alone, its noise-free continuation brings half the robots in, every one of them through the
    rectangle, touching it. ``field_arrivals`` leaves none of them to the field."""
    from training.field_check import imagined

    cfg, sampler = row_named("scenario:hpf_rect_corners").build()
    sim = SwarmSim(cfg, 8, sampler=sampler)
    sim.reset(list(range(8)))
    for _ in range(20):
        sim.step(np.zeros((sim.B, sim.N, sim.dim)))
    ahead = imagined(sim)
    touched = np.zeros_like(sim.arrived)
    while not np.all(ahead.t >= cfg.horizon):
        ahead.step(np.zeros((sim.B, sim.N, sim.dim)))
        touched |= ahead.in_contact_obstacle & ~ahead.arrived
    assert ahead.arrived.sum() == sim.B * sim.N // 2 and np.all(touched[ahead.arrived])
    assert not field_arrivals(sim).any()


def test_the_imagination_keeps_the_horizon_the_escape_state_and_the_goal_where_it_is():
    """An agent with too few steps left is not brought home; the field's own escape term is imagined from the
    world's escape state (hpf_escape with ``escape = true``: its robots arrive by it, and the state is untouched);
    a moving target is held where it is (the imagination does not know its future) and the world's target stays."""
    free = _noise_free("free", 4)
    assert field_arrivals(free).all()
    free.t[:] = free.config.horizon - 5
    assert not field_arrivals(free).any()
    escape = _noise_free("scenario:hpf_escape", 2, escape=True)
    held = _noise_free("scenario:hpf_escape", 2)
    assert not field_arrivals(held).any() and field_arrivals(escape).all()
    moving = _noise_free("scenario:moving_target", 2)
    for _ in range(10):
        moving.step(np.zeros((moving.B, moving.N, moving.dim)))
    offset, goal = moving.target_offset.copy(), moving.goal.copy()
    field_arrivals(moving)
    np.testing.assert_array_equal(moving.target_offset, offset)
    np.testing.assert_array_equal(moving.goal, goal)


def _rollout(spec: str, row: str, n: int) -> tuple[list[np.ndarray], list[np.ndarray], SwarmSim, list[np.ndarray]]:
    """The residuals and positions of ``n`` episodes of ``row`` under the policy ``spec`` (``zero``: none), its
    simulator at the end, and which agents were still on their way at each step."""
    from training.suite import make_policy

    cfg, sampler = row_named(row).build()
    sim = SwarmSim(cfg, n, sampler=sampler)
    sim.reset(row_named(row).seeds(n, 0))
    policy = make_policy(spec)
    policy.reset_sim(sim)
    us, path, live = [], [], []
    for _ in range(cfg.horizon):
        live.append(~sim.arrived)
        u = np.clip(policy.act_sim(sim), -cfg.u_max, cfg.u_max)
        sim.step(u)
        us.append(u)
        path.append(sim.pos.copy())
        if sim.arrived.all():
            break
    return us, path, sim, live


@pytest.mark.parametrize("row", ["scenario:apf_vs_nf_b", "scenario:edge_parking"])
def test_where_the_field_alone_arrives_the_field_check_leaves_it_alone_and_the_paths_are_the_fields(row):
    """On the two registered scenarios where seeds of the seventh version take paths over 5 % longer than the
    field's (README), the eighth version's residual is zero at every step, so its episodes are the zero
    residual's position for position; the seventh's are not."""
    us, path, _, _ = _rollout(str(MODELS / "mix_dagger_field"), row, 4)
    _, zero_path, _, _ = _rollout("zero", row, 4)
    assert all(not u.any() for u in us)
    assert len(path) == len(zero_path) and all(np.array_equal(a, b) for a, b in zip(path, zero_path, strict=True))
    _, seventh_path, _, _ = _rollout(str(MODELS / "mix_dagger_stand"), row, 4)
    assert len(seventh_path) != len(zero_path) or not np.array_equal(seventh_path[-1], zero_path[-1])


def test_in_a_trap_the_field_check_lets_the_residual_act_until_the_field_takes_the_agent_home():
    """``trap_u`` worlds: the field alone arrives in none, so the first residuals are the seventh version's; the
    eighth frees as many as the seventh (at least 13 of 16) and, once out, hands most agents back to the field."""
    eighth, seventh = str(MODELS / "mix_dagger_field"), str(MODELS / "mix_dagger_stand")
    us8, _, sim8, live8 = _rollout(eighth, "trap_u", 16)
    us7, _, sim7, _ = _rollout(seventh, "trap_u", 16)
    np.testing.assert_array_equal(us8[0], us7[0])
    assert np.all(np.abs(us8[0]).sum(axis=-1) > 0)
    assert sim8.arrived.sum() >= max(13, sim7.arrived.sum() - 1), (sim8.arrived.sum(), sim7.arrived.sum())
    handed = {int(i) for u, on in zip(us8, live8, strict=True) for i in np.flatnonzero(~np.any(u != 0, axis=-1) & on)}
    assert len(handed) >= 0.5 * sim8.arrived.sum(), (handed, sim8.arrived.sum())


def test_field_check_is_checked_and_a_saved_model_takes_it_as_an_option_with_the_same_weights():
    """``observer.field_check`` refuses a negative, fractional or boolean count by name; ``#field=K`` sets it on a
    residual-observer model and keeps the weights, and is refused on a model without the observer."""
    import torch as th

    from training.imitation import ImitationSection
    from training.policy import load

    for bad in (-1, 2.5, True, "often"):
        with pytest.raises(ValueError, match="observer.field_check must be a non-negative integer"):
            ObserverConfig(field_check=bad)
        with pytest.raises(ValueError, match="imitation.rollout_field_check must be a non-negative integer"):
            ImitationSection(teacher="shortest", rollout_field_check=bad)
    seventh = MODELS / "mix_dagger_stand"
    plain, checked = load(seventh), load(f"{seventh}#field=10")
    assert plain.actor.config.field_check == 0 and "field check every 10 steps" in checked.name
    assert checked.actor.config == dataclasses.replace(plain.actor.config, field_check=10)
    a, b = plain.model.state_dict(), checked.model.state_dict()
    assert all(th.equal(a[k], b[k]) for k in a)
    refused = (
        (f"{seventh}#field=often", "#field= must be a whole number of steps, got 'often'"),
        (f"{seventh}#field=2.5", "#field= must be a whole number of steps, got '2.5'"),
        (f"{seventh}#field=-1", "observer.field_check must be"),
        (f"{MODELS / 'cup_tapf'}#field=10", "#field= needs a model trained with the residual observer"),
    )
    for spec, message in refused:
        with pytest.raises(ValueError, match=message):
            load(spec)


def test_the_shipped_eighth_version_is_the_sixths_weights_with_the_stand_escape_and_the_field_check():
    """``training/models/mix_dagger_field`` (rolled out without the field check, saved with 10 steps) holds the sixth
    version's weights bit for bit and the seventh's settings with ``field_check = 10``; ``#field=0`` on its path acts
    as the seventh."""
    import torch as th

    from training.policy import load

    eighth, seventh = load(MODELS / "mix_dagger_field"), load(MODELS / "mix_dagger_stand")
    sixth = load(MODELS / "mix_dagger_tangent")
    assert eighth.actor.config == dataclasses.replace(seventh.actor.config, field_check=10)
    a, b = eighth.model.state_dict(), sixth.model.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)
    us0, _, _, _ = _rollout(f"{MODELS / 'mix_dagger_field'}#field=0", "trap_v", 4)
    us7, _, _, _ = _rollout(str(MODELS / "mix_dagger_stand"), "trap_v", 4)
    assert len(us0) == len(us7) and all(np.array_equal(a, b) for a, b in zip(us0, us7, strict=True))
