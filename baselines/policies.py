"""Policies: what chooses every live agent's control input u_i, scripted here or learned in ``training/``.

A policy is anything with ``reset(env, seed)`` and ``act(observations) -> actions`` (:class:`Policy`);
the evaluation harness calls ``reset`` once per episode, then ``act`` with the env's observation dict
and passes the returned dict to ``env.step``. Actions must lie in the env's action space
``Box(-u_max, u_max, (dim,))``.

| spec (``load_policy``) | policy |
| --- | --- |
| ``"zero"`` | :class:`ZeroResidual`: u = 0, the agents follow the potential field alone (the seeds' baselines) |
| ``"escape"`` | :class:`EscapeResidual`: u = 0 until an agent stalls, then a tangential push round the obstacle |
| ``"wallfollow"`` | ``baselines.wall_follow.WallFollower``: APF with a wall-following switch (Kim et al. 2024) |
| a path | a trained policy, loaded by ``training.policy.load(path)`` |

A policy may also act on the batched core directly (:class:`SimPolicy`: ``reset_sim(sim)`` after
``sim.reset``, then ``act_sim(sim) -> (B, N, dim)`` every step, for all agents of all worlds at once); this
is how a policy that computes its own features from the world state (a range scan, a history) plugs into
the evaluation suite (``training.suite``).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from baselines.wall_follow import WallFollower
from swarm_env.fields.escape import handedness, slide_direction, tangent_direction
from swarm_env.spaces import ObservationLayout
from swarm_env.stall import DistanceWindow
from swarm_env.validation import require_int, require_positive

Obs = dict[str, NDArray[np.float32]]


@runtime_checkable
class Policy(Protocol):
    """The interface every policy meets, scripted or trained."""

    def reset(self, env: Any, seed: int | None) -> None:
        """Prepare for a new episode of ``env`` (a ``SwarmEnv``), called after ``env.reset(seed=seed)``."""
        ...

    def act(self, observations: Obs) -> Obs:
        """Actions ``(dim,)`` float32 for the agents in ``observations`` (the live ones)."""
        ...


@runtime_checkable
class SimPolicy(Protocol):
    """The batched face: a policy acting on every agent of a ``SwarmSim``'s B worlds at once."""

    def reset_sim(self, sim: Any) -> None:
        """Prepare for new episodes of every world of ``sim`` (a ``SwarmSim``), called after ``sim.reset``."""
        ...

    def act_sim(self, sim: Any) -> NDArray[np.float64]:
        """Residuals ``(B, N, dim)`` for the current state of ``sim``; rows of arrived agents are ignored."""
        ...


class ZeroResidual:
    """u_i = 0 for every agent: the motion is the potential field alone."""

    name = "zero"

    def __init__(self) -> None:
        self._dim = 2

    def reset(self, env: Any, seed: int | None) -> None:
        self._dim = env.config.dim

    def act(self, observations: Obs) -> Obs:
        return {a: np.zeros(self._dim, np.float32) for a in observations}

    def reset_sim(self, sim: Any) -> None:
        self._dim = sim.dim

    def act_sim(self, sim: Any) -> NDArray[np.float64]:
        return np.zeros((sim.B, sim.N, sim.dim))


class EscapeResidual:
    """Scripted escape from local minima: u = 0 until an agent stalls, then a push of ``gain * u_max``
    along the surface of its nearest blocker (obstacle or agent), towards the goal's side, for
    ``duration`` steps.

    Stall test: the project's one test (``swarm_env.stall``) on the goal distance read from the goal-vector
    slot: over the last ``stall_window`` steps it shrank by less than ``stall_speed * stall_window * dt``
    while the goal is farther than ``goal_tolerance``. Push direction: the tangent of the nearer of the
    nearest obstacle (first obstacle slot) and the nearest agent (first neighbour slot). Its side is chosen
    at the agent's first stall - the side the goal direction leans to along the surface; when the goal lies
    straight behind the blocker (seed 002's case D), the side the field-force slot leans to, else a fixed
    counter-clockwise turn - and kept for the episode: in 2-D as a handedness (the blocker's normal turned
    by +-90 degrees), so the push never flips at a flat face; in 3-D as a direction re-projected on the
    current tangent plane. What the observation does not hold is read from the env at ``reset``: the
    scenario's constants ``dim``, ``dt``, ``speed_cap``, ``u_max``, ``stall_speed``, ``stall_window``,
    ``goal_tolerance``, ``k_neighbors`` and ``k_obstacles`` (for the observation layout) - never its state.
    """

    name = "escape"

    def __init__(self, gain: float = 1.0, duration: int = 30) -> None:
        require_positive("escape gain", gain)
        if not 0 < gain <= 1:
            raise ValueError(f"escape gain must be in (0, 1] (a fraction of u_max), got {gain!r}")
        require_int("escape duration", duration)
        self.gain, self.duration = float(gain), duration
        self._agents: dict[str, int] = {}

    def reset(self, env: Any, seed: int | None) -> None:
        c = env.config
        self.dim, self.dt, self.u_max = c.dim, c.dt, c.u_max
        self.stall_speed, self.tol = c.stall_speed, c.goal_tolerance
        d, layout = c.dim, ObservationLayout.of(c)
        self._goal, self._force = layout.to_goal, layout.force
        self._nbr = slice(layout.neighbours.start, layout.neighbours.start + d)  # the first neighbour slot
        self._nbr_mask = layout.neighbour_mask.start if layout.k else None
        self._obst = slice(layout.obstacles.start, layout.obstacles.start + d)  # the first obstacle slot
        self._obst_mask = layout.obstacle_mask.start if layout.m else None
        self._agents = {a: i for i, a in enumerate(env.possible_agents)}
        n = len(self._agents)
        self.window = DistanceWindow.zeros(c.stall_window, (n,))
        self.dist = np.zeros(n)  # last seen goal distance of every agent
        self.remaining = np.zeros(n, np.int64)  # steps left of an active push
        self.side = np.zeros((n, d))  # 3-D: push direction chosen at the first stall
        self.hand = np.zeros(n)  # 2-D: +1 counter-clockwise round the blocker, -1 clockwise, 0 not chosen

    def act(self, observations: Obs) -> Obs:
        if not observations:
            return {}
        names = list(observations)
        idx = np.array([self._agents[a] for a in names])
        obs = np.stack([observations[a] for a in names]).astype(np.float64)
        to_goal = obs[:, self._goal]
        live = np.zeros(len(self.dist), bool)
        live[idx] = True
        self.dist[idx] = _norm(to_goal)
        self.window.push(self.dist)
        stalled = self.window.stalled(self.dist, live & (self.remaining == 0), self.stall_speed, self.dt, self.tol)
        trigger = stalled[idx]
        normal, seen = self._normal(obs, to_goal)
        if np.any(trigger):
            along, length = _project_unit(to_goal, normal)
            side = np.where((seen & (length > 1e-6))[:, None], along, tangent_direction(to_goal, obs[:, self._force]))
            first = trigger & (self.hand[idx] == 0)
            hand = handedness(normal, side) if self.dim == 2 else np.ones(len(idx))
            self.hand[idx] = np.where(first, hand, self.hand[idx])
            self.side[idx] = np.where(first[:, None], side, self.side[idx])
            self.remaining[idx] = np.where(trigger, self.duration, self.remaining[idx])
            self.window.restart(idx[trigger])  # a fresh window after each push
        if self.dim == 2:
            direction = np.where(seen[:, None], slide_direction(normal, self.hand[idx]), self.side[idx])
        else:
            slid, length = _project_unit(self.side[idx], normal)
            direction = np.where((seen & (length > 1e-6))[:, None], slid, self.side[idx])
        active = self.remaining[idx] > 0
        u = np.where(active[:, None], self.gain * self.u_max * direction, 0.0)
        self.remaining[idx] = np.maximum(self.remaining[idx] - 1, 0)
        u = np.clip(u, -self.u_max, self.u_max).astype(np.float32)
        return {a: u[k] for k, a in enumerate(names)}

    def _normal(
        self, obs: NDArray[np.float64], to_goal: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Unit normal ``(n, dim)`` of the nearest blocker's surface, pointing at the agent - the closer of the
        nearest obstacle's closest point and the nearest other agent - and whether any blocker is sensed
        ``(n,)``; where none is, the goal direction reversed (the push then runs perpendicular to the goal)."""
        d = self.dim
        offsets, seen = [], []
        if self._nbr_mask is not None:
            offsets.append(obs[:, self._nbr])
            seen.append(obs[:, self._nbr_mask] > 0.5)
        if self._obst_mask is not None:
            offsets.append(obs[:, self._obst])
            seen.append(obs[:, self._obst_mask] > 0.5)
        g = to_goal / np.maximum(_norm(to_goal), 1e-12)[:, None]
        if not offsets:
            return -g, np.zeros(len(obs), bool)
        off = np.stack(offsets)  # (k, n, dim) from the agent to the blocker
        dist = np.where(np.stack(seen), _norm(off), np.inf)
        nearest = np.argmin(dist, axis=0)
        blocker = np.take_along_axis(off, nearest[None, :, None].repeat(d, axis=-1), axis=0)[0]
        any_seen = np.isfinite(dist.min(axis=0)) & (_norm(blocker) > 1e-9)
        normal = -blocker / np.maximum(_norm(blocker), 1e-12)[:, None]
        return np.where(any_seen[:, None], normal, -g), any_seen


def _project_unit(
    v: NDArray[np.float64], normal: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``v`` without its component along ``normal``, as a unit vector ``(n, dim)``, and its length ``(n,)``."""
    t = v - np.sum(v * normal, axis=-1, keepdims=True) * normal
    length = _norm(t)
    return np.where(length[:, None] > 1e-12, t / np.maximum(length, 1e-12)[:, None], 0.0), length


def _norm(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.linalg.norm(x, axis=-1)


#: The loader of trained models, in the layer above this one (``training``): the one upward reference of
#: ``baselines``, declared here and resolved at run time (``tests/test_layers.py`` allows only this one).
MODEL_LOADER = "training.policy:load"

SCRIPTED: dict[str, type] = {"zero": ZeroResidual, "escape": EscapeResidual, "wallfollow": WallFollower}


def load_policy(spec: str) -> Policy:
    """A policy from its spec: ``"zero"``, ``"escape"``, ``"wallfollow"`` or the path of a trained model."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"policy must be one of {sorted(SCRIPTED)} or the path of a trained model, got {spec!r}")
    if spec in SCRIPTED:
        return SCRIPTED[spec]()
    if not Path(spec.partition("#")[0]).exists():  # a model path may carry options (``#blank=``, ``#path_agree=``)
        raise ValueError(f"policy {spec!r} is neither one of {sorted(SCRIPTED)} nor an existing model path")
    module_name, _, function = MODEL_LOADER.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        raise ValueError(
            f"policy {spec!r} is a path, but loading a trained policy needs {module_name}, which is not "
            f"available ({err})"
        ) from None
    policy = getattr(module, function)(spec)
    if not isinstance(policy, Policy):
        raise ValueError(f"{MODEL_LOADER}({spec!r}) returned {type(policy).__name__}, which has no reset/act")
    return policy
