"""Escape force for local minima, after the idea of Zheng 2024 (Actuators 13(1):37) that seed 000 cites.

The improved APF of that line of work detects that the robot is trapped - the attraction and the
repulsion cancel and the robot stops (or jitters) short of its goal - and only then adds a force that
leads it out of the trap, sliding round the obstacle instead of sitting in the equilibrium. Here:

- detection: the project's one stall test (``swarm_env.stall``): over the last ``stall_window`` steps the
  distance to the goal shrank by less than ``stall_speed * stall_window * dt`` while the agent is farther
  than ``goal_tolerance`` from its goal - it sits in the equilibrium, jitters in place, or creeps along a
  face without getting closer;
- the push (``escape_force``): ``gain`` m/s along the surface of the nearest obstacle, on the side the
  goal lies (the goal direction projected on the surface's tangent plane); when the goal is straight
  behind the obstacle (seed 002 case D) the lateral lean of the field force picks the side, else a fixed
  counter-clockwise turn. The push lasts ``duration`` steps and keeps its side: in 2-D the side is a
  handedness (the push is the surface normal turned by +-90 degrees), chosen at the agent's first stall
  and kept for the episode, so a push never flips at a flat face where the goal's projection changes sign;
  in 3-D the chosen direction is re-projected on the tangent plane at the current closest point. Without
  obstacle information (``obstacles=None``) the tangent plane is the one perpendicular to the goal.

I could not retrieve the paper's equations here (only its abstract and section titles), so this is the
idea, not a transcription of its formulas.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.geometry import Obstacles, closest_point, outward_normal
from swarm_env.stall import DistanceWindow
from swarm_env.validation import require_int, require_positive

Array = NDArray[np.float64]

_TINY = 1e-9


@dataclass(frozen=True)
class EscapeParams:
    """gain: magnitude of the escape force (m/s); duration: steps it stays on once triggered."""

    gain: float = 1.5
    duration: int = 30

    def __post_init__(self) -> None:
        require_positive("escape gain", self.gain)
        require_int("escape duration", self.duration)


@dataclass
class EscapeState:
    """Goal distances for the stall test and the active escape pushes of ``(B, N)`` agents."""

    window: DistanceWindow
    remaining: NDArray[np.int64]  # (B, N) steps left of an active push
    direction: Array  # (B, N, dim) unit push direction (3-D: re-projected each step)
    hand: Array  # (B, N) 2-D side: +1 counter-clockwise round the obstacle, -1 clockwise, 0 not chosen yet

    @staticmethod
    def zeros(B: int, N: int, dim: int, window: int) -> EscapeState:
        return EscapeState(
            DistanceWindow.zeros(window, (B, N)), np.zeros((B, N), np.int64), np.zeros((B, N, dim)), np.zeros((B, N))
        )

    def reset(self, worlds: NDArray[np.intp]) -> None:
        reset = np.zeros(self.remaining.shape, bool)
        reset[worlds] = True
        self.window.restart(reset)
        self.remaining[worlds] = 0
        self.direction[worlds] = 0.0
        self.hand[worlds] = 0.0

    def record(self, dist: Array) -> None:
        """This step's goal distances ``(B, N)``."""
        self.window.push(dist)


def _unit(v: Array) -> tuple[Array, Array]:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(norm, 1e-300), norm[..., 0]


def tangent_direction(to_goal: Array, force: Array) -> Array:
    """Unit direction ``(..., dim)`` perpendicular to the goal direction, on the side the field already
    leans to (counter-clockwise in the x-y plane when the field is exactly aligned)."""
    g, _ = _unit(to_goal)
    lateral = force - np.sum(force * g, axis=-1, keepdims=True) * g
    ccw = np.zeros_like(g)
    ccw[..., 0], ccw[..., 1] = -g[..., 1], g[..., 0]
    # Perfect alignment (|lateral| ~ 0) is exactly the trap of seed 002 case D: pick the fixed side.
    weak = np.linalg.norm(lateral, axis=-1, keepdims=True) < 1e-6
    direction, norm = _unit(np.where(weak, ccw, lateral))
    # A 3-D goal direction along z has no x-y rotation: fall back to +x.
    fallback = np.zeros_like(g)
    fallback[..., 0] = 1.0
    return np.where(norm[..., None] > _TINY, direction, fallback)


def surface_normal(
    pos: Array, goal: Array, obstacles: Obstacles | None, geometry: tuple[Array, Array] | None = None
) -> Array:
    """Unit normal ``(B, N, dim)`` of the plane the push slides in: the nearest obstacle's outward normal,
    or the goal direction when there are no obstacles."""
    g, _ = _unit(goal - pos)
    if obstacles is None or obstacles.count == 0:
        return g
    closest, sd = closest_point(pos, obstacles) if geometry is None else geometry
    nearest = np.argmin(sd, axis=-1)[..., None]
    normals = outward_normal(pos, closest, sd)
    normal = np.take_along_axis(normals, nearest[..., None], axis=-2)[..., 0, :]
    ok = np.linalg.norm(normal, axis=-1, keepdims=True) > 0.5
    return np.where(ok, normal, g)


def escape_side(pos: Array, goal: Array, force: Array, normal: Array) -> Array:
    """The unit push ``(..., dim)`` along the surface of ``normal``: the goal direction projected on it, else
    (the goal straight behind the blocker) the field's lateral lean, else counter-clockwise."""
    along_goal, strength = _project(goal - pos, normal)
    aligned = strength < 1e-3 * np.maximum(np.linalg.norm(goal - pos, axis=-1), _TINY)
    return np.where(aligned[..., None], tangent_direction(goal - pos, force), along_goal)


def handedness(normal: Array, side: Array) -> Array:
    """2-D: +1 where ``side`` ``(..., 2)`` turns counter-clockwise round the blocker of ``normal``, else -1."""
    turn = normal[..., 0] * side[..., 1] - normal[..., 1] * side[..., 0]
    return np.where(turn < 0, -1.0, 1.0)


def slide_direction(normal: Array, hand: Array) -> Array:
    """2-D: the surface normal ``(..., 2)`` turned by ``hand`` (``+-1``, ``(...)``) times 90 degrees, so a kept
    handedness never flips at a flat face where the goal's projection changes sign."""
    return np.stack([-normal[..., 1], normal[..., 0]], axis=-1) * hand[..., None]


def _project(v: Array, normal: Array) -> tuple[Array, Array]:
    """``v`` without its component along ``normal``, as a unit vector, and its length before normalising."""
    return _unit(v - np.sum(v * normal, axis=-1, keepdims=True) * normal)


def escape_force(
    state: EscapeState,
    pos: Array,
    goal: Array,
    force: Array,
    moving: NDArray[np.bool_],
    params: EscapeParams,
    cfg: Any,
    obstacles: Obstacles | None = None,
    geometry: tuple[Array, Array] | None = None,
) -> Array:
    """Escape force ``(B, N, dim)``: triggers on a stall, then pushes along the nearest obstacle's surface
    for ``duration`` steps (``obstacles`` ``(B, ...)``, or None for a push perpendicular to the goal;
    ``geometry`` is ``closest_point(pos, obstacles)`` when the caller has it)."""
    dist = np.linalg.norm(goal - pos, axis=-1)
    trigger = state.window.stalled(dist, moving & (state.remaining == 0), cfg.stall_speed, cfg.dt, cfg.goal_tolerance)
    active = ((state.remaining > 0) | trigger) & moving
    if not np.any(active):
        state.remaining = np.maximum(state.remaining - 1, 0)
        return np.zeros(pos.shape)
    normal = surface_normal(pos, goal, obstacles, geometry)
    planar = pos.shape[-1] == 2
    if np.any(trigger):
        side = escape_side(pos, goal, force, normal)
        state.direction = np.where(trigger[..., None], side, state.direction)
        state.remaining = np.where(trigger, params.duration, state.remaining)
        if planar:
            state.hand = np.where(trigger & (state.hand == 0), handedness(normal, side), state.hand)
    if planar:
        direction = slide_direction(normal, state.hand)
    else:
        slid, length = _project(state.direction, normal)
        direction = np.where((length > 1e-6)[..., None], slid, state.direction)
    state.direction = np.where(active[..., None], direction, state.direction)
    state.remaining = np.maximum(state.remaining - 1, 0)
    return np.where(active[..., None], params.gain * direction, 0.0)
