"""``observer.opening = "tangent"``: an episode's first direction by TangentBug's rule on the range scan, where the
goal is hidden; the policy everywhere else and at every later step."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from training import families, opening
from training.observation import ObserverConfig, goal_frame, range_scan, tangent_opening
from training.suite import make_policy
from training.vec_env import SwarmVecEnv

MODELS = Path(__file__).resolve().parents[1] / "training" / "models"
SIXTH = MODELS / "mix_dagger_tangent"


def _wall_scan(near: float, far: float, depth: float = 3.0, n_rays: int = 32, ray_range: float = 12.0) -> np.ndarray:
    """The free range ``(1, 1, n_rays)`` (m) in the goal frame from the origin to a wall across the goal direction
    at ``x = depth``, from ``y = far`` to ``y = near`` (either order)."""
    angles = 2 * math.pi * np.arange(n_rays) / n_rays
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(c > 1e-12, depth / c, np.inf)
    y = t * s
    lo, hi = min(near, far), max(near, far)
    hit = np.isfinite(t) & (y >= lo) & (y <= hi)
    return np.where(hit, np.minimum(t, ray_range), ray_range)[None, None, :]


def test_it_heads_past_the_end_whose_way_to_the_goal_is_shorter_and_leaves_ties_and_a_goal_in_sight_alone():
    """A wall 3 m ahead across the way to a goal 6 m away, one end 1 m to one side and the other 5 m to the other:
    the direction is the first ray past the near end (22.5 degrees with 32 rays), to whichever side it lies. A wall
    whose ends lie alike, or a goal in front of the wall, is left to the policy."""
    d = np.array([[6.0]])
    for near, sign in ((1.0, 1.0), (-1.0, -1.0)):
        direction, use = tangent_opening(_wall_scan(near, -5.0 * sign), d, 12.0)
        assert use.tolist() == [[True]]
        np.testing.assert_allclose(direction[0, 0], [math.cos(math.pi / 8), sign * math.sin(math.pi / 8)], atol=1e-12)
    _, use = tangent_opening(_wall_scan(2.0, -2.0), d, 12.0)
    assert use.tolist() == [[False]]  # a tie: either way round is as long
    _, use = tangent_opening(_wall_scan(1.0, -5.0), np.array([[2.0]]), 12.0)
    assert use.tolist() == [[False]]  # the goal lies before the wall
    # Walls that close every ray of one side leave the other; walls all round, the policy.
    closed = np.full((1, 1, 32), 4.0)
    _, use = tangent_opening(closed, d, 12.0)
    assert use.tolist() == [[False]]


def test_only_an_episodes_first_action_is_replaced_and_only_where_the_goal_is_hidden():
    """On L traps, ``to_world`` with the opening gives TangentBug's direction through the path rule in the worlds at
    their start where the goal is hidden, and the policy's own action at every other agent and every later step."""
    observer = ObserverConfig(n_rays=32, ray_range=12.0, action="path", path_agree=1.0)
    cfg, sampler = families.make_family("trap_L")
    env = SwarmVecEnv(cfg, 16, sampler=sampler, observer=dataclasses.replace(observer, opening="tangent"))
    env.seed(3)
    env.reset()
    sim, own = env.sim, env.observer
    plain = SwarmVecEnv(cfg, 16, sampler=sampler, observer=observer)
    plain.seed(3)
    plain.reset()
    rng = np.random.default_rng(0)
    a = rng.normal(size=(sim.B, sim.N, 2))
    d, e, _ = goal_frame(sim.pos, sim.goal)
    direction, use = tangent_opening(range_scan(sim, e, 32, 12.0), d, 12.0)
    assert 4 <= use.sum() < use.size  # some L hides its goal at the start, some not
    np.testing.assert_allclose(
        own.to_world(sim, a), plain.observer.to_world(sim, np.where(use[..., None], direction, a))
    )
    env.step(rng.uniform(-1, 1, (env.num_envs, 2)).astype(np.float32))
    plain.step(np.zeros((plain.num_envs, 2), np.float32))
    assert np.all(own.age == 1)
    np.testing.assert_allclose(own.to_world(sim, a), plain.observer.to_world(sim, a))


def test_bad_openings_are_refused_by_name():
    with pytest.raises(ValueError, match="observer.opening must be one of"):
        ObserverConfig(action="path", opening="bug2")
    with pytest.raises(ValueError, match="observer.opening = 'tangent' needs action = 'path', got 'residual'"):
        ObserverConfig(opening="tangent")
    fifth, residual, world = (MODELS / name for name in ("mix_dagger_path_cancel", "mix_dagger", "mix3d_path_crowd"))
    for spec, message in ((f"{fifth}#opening=bug2", "observer.opening must be one of"),
                          (f"{residual}#opening=tangent", "needs a path-action model"),
                          (f"{world}#opening=tangent", "for a model on the residual observer")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            make_policy(spec)


@pytest.mark.parametrize("skip", [13, 26])
def test_the_opening_wins_the_l_traps_that_the_fifth_versions_first_step_loses(skip):
    """Two ``trap_l`` seeds that the fifth version loses and one step of the teacher's wins (``test_opening.py``):
    the sixth version, the same weights opened by TangentBug's rule, arrives without the teacher; on seed 26 its first
    drift turns to the teacher's side, the fifth's to the other."""
    fifth, sixth = make_policy(str(MODELS / "mix_dagger_path_cancel")), make_policy(str(SIXTH))
    assert sixth.actor.config == dataclasses.replace(fifth.actor.config, opening="tangent")
    res = opening.opening("trap_l", sixth, [0], episodes=1, skip=skip)
    assert res["teacher_steps"][0]["k"] == 1, res
    if skip == 26:
        assert res["first_side"] == {**res["first_side"], "k": 1, "n": 1}
    assert opening.opening("trap_l", fifth, [0], episodes=1, skip=skip)["teacher_steps"][0]["k"] == 0


def test_the_shipped_sixth_version_is_the_fifths_weights_opened_by_tangentbug():
    """``training/models/mix_dagger_tangent`` (rolled out with the policy's opening, saved with TangentBug's) holds
    the fifth version's weights bit for bit; ``#opening=policy`` acts it as the fifth."""
    import torch as th

    from training.policy import load

    sixth, fifth = load(SIXTH), load(MODELS / "mix_dagger_path_cancel")
    assert sixth.actor.config == dataclasses.replace(fifth.actor.config, opening="tangent")
    a, b = sixth.model.state_dict(), fifth.model.state_dict()
    assert a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)
    assert load(f"{SIXTH}#opening=policy").actor.config == fifth.actor.config
