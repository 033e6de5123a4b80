"""Escape force for local minima, after the idea of Zheng 2024 (Actuators 13(1):37) that seed 000 cites.

The improved APF of that line of work detects that the robot is trapped - the attraction and the
repulsion cancel and the robot stops (or jitters) short of its goal - and only then adds a force that
leads it out of the trap, sliding round the obstacle instead of sitting in the equilibrium. Here:

- detection (``stalled``): the centroid of the agent's positions over the second half of a window of
  ``stall_window`` steps is within ``stall_speed * (window/2) * dt`` of the centroid over the first half
  (the mean speed is under ``stall_speed``; comparing centroids, not end points, also catches an agent
  that oscillates in place, as traditional APF does in front of an obstacle), while it is farther than
  ``goal_tolerance`` from its goal;
- the push (``escape_force``): ``gain`` m/s along the surface of the nearest obstacle, on the side the
  goal lies (the goal direction projected on the surface's tangent plane); when the goal is straight
  behind the obstacle (seed 002 case D) the lateral lean of the field force picks the side, else a fixed
  counter-clockwise turn. The side is kept while the push lasts (``duration`` steps): each step the
  direction is re-projected on the tangent plane at the agent's current closest point, so the agent
  follows the surface round the obstacle. Without obstacle information (``obstacles=None``) the tangent
  plane is the one perpendicular to the goal direction.

I could not retrieve the paper's equations here (only its abstract and section titles), so this is the
idea, not a transcription of its formulas.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.geometry import Obstacles, closest_point, outward_normal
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
    """Position history ``(W, B, N, dim)`` for stall detection and the active escape pushes."""

    history: Array
    filled: NDArray[np.int64]  # (B,) how many history slots hold real positions
    head: int
    remaining: NDArray[np.int64]  # (B, N) steps left of an active escape
    direction: Array  # (B, N, dim) unit escape direction (its side is kept while the push lasts)

    @staticmethod
    def zeros(B: int, N: int, dim: int, window: int) -> EscapeState:
        return EscapeState(
            np.zeros((window, B, N, dim)), np.zeros(B, np.int64), 0, np.zeros((B, N), np.int64), np.zeros((B, N, dim))
        )

    def reset(self, worlds: NDArray[np.intp], pos: Array) -> None:
        self.history[:, worlds] = pos[worlds]
        self.filled[worlds] = 0
        self.remaining[worlds] = 0
        self.direction[worlds] = 0.0

    def record(self, pos: Array) -> None:
        self.history[self.head] = pos
        self.head = (self.head + 1) % len(self.history)
        self.filled = np.minimum(self.filled + 1, len(self.history))

    def oldest(self) -> Array:
        """Positions ``window`` steps ago ``(B, N, dim)``."""
        return self.history[self.head]

    def ordered(self) -> Array:
        """The history oldest first ``(W, B, N, dim)``."""
        return np.roll(self.history, -self.head, axis=0)


def _unit(v: Array) -> tuple[Array, Array]:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(norm, 1e-300), norm[..., 0]


def stalled(state: EscapeState, pos: Array, goal: Array, moving: NDArray[np.bool_], cfg: Any) -> NDArray[np.bool_]:
    """Agents ``(B, N)`` whose mean speed over the window, measured between the centroids of its two
    halves, is under ``cfg.stall_speed`` while they are farther than ``cfg.goal_tolerance`` from the goal."""
    window = len(state.history)
    far = np.linalg.norm(goal - pos, axis=-1) > cfg.goal_tolerance
    full = (state.filled >= window)[:, None]
    if window < 2:
        drift = np.linalg.norm(pos - state.oldest(), axis=-1)
        return moving & far & full & (drift < cfg.stall_speed * cfg.dt)
    hist = state.ordered()
    half = window // 2
    drift = np.linalg.norm(hist[half:].mean(axis=0) - hist[:half].mean(axis=0), axis=-1)
    # The two centroids are `half` steps apart in time for a steady motion (window even; nearly so if odd).
    return moving & far & full & (drift < cfg.stall_speed * half * cfg.dt)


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


def _surface_normal(
    pos: Array, goal: Array, obstacles: Obstacles | None, geometry: tuple[Array, Array] | None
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
    trigger = stalled(state, pos, goal, moving, cfg) & (state.remaining == 0)
    active = ((state.remaining > 0) | trigger) & moving
    if not np.any(active):
        state.remaining = np.maximum(state.remaining - 1, 0)
        return np.zeros(pos.shape)
    normal = _surface_normal(pos, goal, obstacles, geometry)
    if np.any(trigger):
        # The side: the goal direction along the surface, else the field's lateral lean, else ccw.
        along_goal, strength = _project(goal - pos, normal)
        goal_dist = np.linalg.norm(goal - pos, axis=-1)
        aligned = strength < 1e-3 * np.maximum(goal_dist, _TINY)
        side = np.where(aligned[..., None], tangent_direction(goal - pos, force), along_goal)
        state.direction = np.where(trigger[..., None], side, state.direction)
        state.remaining = np.where(trigger, params.duration, state.remaining)
    # Keep the side, slide in the current tangent plane.
    slid, length = _project(state.direction, normal)
    direction = np.where((length > 1e-6)[..., None], slid, state.direction)
    state.direction = np.where(active[..., None], direction, state.direction)
    state.remaining = np.maximum(state.remaining - 1, 0)
    return np.where(active[..., None], params.gain * direction, 0.0)
