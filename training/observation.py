"""The residual policy's own sensors, in the goal-aligned frame: a range scan, a progress history, neighbours.

A memoryless policy that sees the four closest obstacle points cannot tell a cup from a wall, nor know
that it is stuck. ``ResidualObserver`` gives each agent, from the world as an onboard sensor would measure
it (obstacles within ``ray_range``, agents within the sensing radius, its own odometry):

| block | size | content |
| --- | --- | --- |
| goal | 2 | ``log(1 + d)`` (d: distance to the goal, m), ``min(u_max / speed_cap, 1)`` |
| field | 3 | field force along / across the goal direction over ``speed_cap`` (clipped to +-1), ``log(1 + |F|)`` |
| velocity | 2 | (``velocity``, on by default) velocity along / across the goal direction over ``speed_cap`` |
| rays | ``n_rays`` | free range along rays at angles ``2 pi k / n_rays`` from the goal direction, over ``ray_range`` |
| | | (with ``parked``, agents parked as obstacles (``arrived_repel``) stop the rays too) |
| history | ``2 len(lags) + 1`` | displacement over the last ``lag`` steps in the current goal frame, over |
| | | ``speed_cap lag dt``; the fraction of the longest lag already lived |
| neighbours | ``3 k_neighbors`` | offsets of the k nearest agents in the goal frame over the sensing radius, mask |
| heading | 2 | (optional) the world's x axis in the goal frame: where the corners of the action box lie |

Every block is expressed in the frame whose first axis points at the goal, so the policy is invariant to
the world's rotation, and its action is read in the same frame (``to_world``): ``u = a e + b e_perp``.
The action box ``|u_x|, |u_y| <= u_max`` is fixed in the world, though: its corners, the largest pushes
(``sqrt 2 u_max``), lie at directions the goal frame cannot see. The ``heading`` block shows them, at the
price of invariance to turning the world (it is off by default).

``action`` says what the policy's two outputs are. ``residual`` (the default): the residual ``u`` itself, in the
goal frame. ``path``: a direction to travel, in the goal frame, which ``to_world`` normalises and turns into the
residual by the shortest-path teacher's rule (``training.path_residual``): make up the speed along it that
the field does not give, cancel the field across it (``path_agree``: the field's cosine to it above which
the sideways part is left alone; the teacher's 0.85, and 1 cancels it always; ``path_push``: the box's push where
that would not advance: parallel to the direction as the teacher's, or the box's corner; ``sight_margin``: zero
where the goal is in clear sight, the field alone; ``opening``: ``tangent`` takes an episode's first direction
from the range scan, by TangentBug's rule, where the goal is hidden: ``tangent_opening``; ``stand_escape``: where
an agent stands, held or bouncing in place, the escape push along the nearest obstacle; ``sight_release``: the sight
gate let go of an agent it holds standing short of its goal; ``field_check``: every few steps, the agents that the
field alone, imagined forward, brings home act by the field alone: ``training.field_check``). A student regressing ``u``
on labels that split between two ways round an obstacle averages them into "cancel the field", and stands;
one that learns the direction moves along whatever direction it picks.
2-D only (the frame's second axis is the goal direction turned by 90 degrees).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.fields.escape import escape_side, handedness, slide_direction, surface_normal
from swarm_env.geometry import free_distance
from swarm_env.neighbors import k_nearest
from swarm_env.sim import SwarmSim
from swarm_env.validation import require_choice, require_cosine, require_int, require_positive
from training.field_check import field_arrivals
from training.path_residual import ACTIONS, AGREE, PUSHES, direction_residual

Array = NDArray[np.float64]

#: Sphere-tracing iterations of the range scan: enough to converge within 2 cm on the families' walls.
_TRACE_STEPS = 12
#: Sphere-tracing iterations of ``in_sight``: a segment that grazes a wall needs more and is then taken as hidden.
_SIGHT_STEPS = 16
#: The parked agents a range scan looks at: the nearest eight.
_PARKED_SEEN = 8
#: Columns of the velocity block, where it is on: after the goal (2) and field (3) blocks.
VELOCITY_COLUMNS = slice(5, 7)
#: What picks an episode's first direction (``observer.opening``): the policy, or TangentBug's rule on the range
#: scan (``tangent_opening``).
OPENINGS = ("policy", "tangent")
#: A free range that grows by more than this (m) from one ray to the next passes an obstacle's end (TangentBug's
#: discontinuity): the ray behind it runs past the edge. Set before any measurement, at several agent widths.
TANGENT_JUMP = 1.5
#: Steps an escape push lasts where an agent stood (``observer.stand_escape``): the escape force's own duration.
STAND_PUSH = 30


@dataclass(frozen=True)
class ObserverConfig:
    """Which sensor blocks the residual policy sees (each can be switched off for an ablation)."""

    n_rays: int = 16
    ray_range: float = 4.0
    lags: tuple[int, ...] = (5, 10, 20, 40)
    k_neighbors: int = 4
    rays: bool = True
    history: bool = True
    neighbors: bool = True
    heading: bool = False
    #: The rays also stop at agents parked as stationary obstacles (``arrived_repel``), as a range sensor would:
    #: a straggler then sees the parked agents round its goal.
    parked: bool = False
    #: The agent's own velocity. A single integrator's velocity is the field plus the last push (and noise): it
    #: tells the policy its previous action, not its state.
    velocity: bool = True
    #: The policy's outputs: ``residual`` (u in the goal frame) or ``path`` (a direction of travel, module doc).
    action: str = "residual"
    #: With ``action = "path"``: the field's cosine to the chosen direction above which the rule leaves the
    #: field's sideways part alone (``training.path_residual``; the teacher's 0.85). 1: always cancelled, so the
    #: agent moves along the direction it chose wherever the box allows.
    path_agree: float = AGREE
    #: With ``action = "path"``: the push where the rule's drift would not advance along the direction
    #: (``training.path_residual.PUSHES``): ``parallel`` (the teacher's); ``corner``, the box's corner that
    #: advances farthest against the field; ``freeing``, the corner only where it frees an agent the parallel
    #: push holds.
    path_push: str = "parallel"
    #: With ``action = "path"``: where the goal lies within ``ray_range`` and the straight segment to it keeps this
    #: clearance (m, beyond the agent radius) from every obstacle, the residual is zero and the field acts alone
    #: (``in_sight``). 0: off, the policy acts everywhere.
    sight_margin: float = 0.0
    #: With ``action = "path"``: what picks each episode's first direction, the one step whose observation shows no
    #: motion and no history. ``policy``: the policy; ``tangent``: where the goal is hidden, the range scan's
    #: nearer end of the obstacle in the way, by TangentBug's distance (``tangent_opening``); the policy elsewhere.
    opening: str = "policy"
    #: Where an agent stands (it moved less than this many m over the longest lag: ``ResidualObserver.stalled``),
    #: the residual is ``u_max`` along the nearest obstacle's surface for ``STAND_PUSH`` steps, whatever the policy
    #: outputs, on the goal's side chosen at the agent's first stand and kept for the episode (the escape push of
    #: ``swarm_env.fields.escape``); it fires again only after another longest lag without a push. 0: off.
    stand_escape: float = 0.0
    #: With ``sight_margin`` and ``stand_escape`` (it acts only with both on, so that DAgger's rollouts can drop
    #: either): where an agent the sight gate leaves to the field stands within this many m of its goal, the gate
    #: lets go of it for the rest of the episode instead of a push (the hpf field rests short of a goal the walls
    #: push at, and the path rule brings the agent across). 0: never.
    sight_release: float = 0.0
    #: Every this many steps of an episode (from its first), the world is imagined forward to the horizon with every
    #: residual zero and no noise (``training.field_check.field_arrivals``); until the next check, the agents that
    #: arrive in it get a zero residual, the field alone (so no stand escape either). 0: off.
    field_check: int = 0

    def __post_init__(self) -> None:
        require_choice("observer.action", self.action, ACTIONS)
        require_cosine("observer.path_agree", self.path_agree)
        require_choice("observer.path_push", self.path_push, PUSHES)
        object.__setattr__(self, "path_agree", float(self.path_agree))
        require_positive("observer.sight_margin", self.sight_margin, allow_zero=True)
        object.__setattr__(self, "sight_margin", float(self.sight_margin))
        if self.sight_margin and self.action != "path":
            raise ValueError(
                f"observer.sight_margin = {self.sight_margin:g} needs action = 'path', got {self.action!r}"
            )
        require_positive("observer.stand_escape", self.stand_escape, allow_zero=True)
        object.__setattr__(self, "stand_escape", float(self.stand_escape))
        require_positive("observer.sight_release", self.sight_release, allow_zero=True)
        object.__setattr__(self, "sight_release", float(self.sight_release))
        require_int("observer.field_check", self.field_check, minimum=0)
        require_choice("observer.opening", self.opening, OPENINGS)
        if self.opening != "policy" and self.action != "path":
            raise ValueError(f"observer.opening = {self.opening!r} needs action = 'path', got {self.action!r}")
        require_int("observer.n_rays", self.n_rays)
        require_positive("observer.ray_range", self.ray_range)
        lags = tuple(self.lags)
        if not lags:
            raise ValueError(f"observer.lags must not be empty, got {self.lags!r}")
        for i, lag in enumerate(lags):
            require_int(f"observer.lags[{i}]", lag)
        object.__setattr__(self, "lags", lags)
        require_int("observer.k_neighbors", self.k_neighbors, minimum=0)
        for name in ("rays", "history", "neighbors", "heading", "parked", "velocity"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"observer.{name} must be true or false, got {getattr(self, name)!r}")

    @property
    def obs_dim(self) -> int:
        n = self._base
        n += self.n_rays if self.rays else 0
        n += 2 * len(self.lags) + 1 if self.history else 0
        n += 3 * self.k_neighbors if self.neighbors else 0
        n += 2 if self.heading else 0
        return n

    @property
    def _base(self) -> int:
        """Width of the blocks always on: goal, field, and velocity where it is on."""
        return VELOCITY_COLUMNS.stop if self.velocity else VELOCITY_COLUMNS.start

    def blocks(self) -> dict[str, slice]:
        """Column ranges of the optional blocks (``rays``, ``history``, ``neighbors``, ``heading``) that are on."""
        out, at = {}, self._base
        for name, width in (("rays", self.n_rays), ("history", 2 * len(self.lags) + 1),
                            ("neighbors", 3 * self.k_neighbors), ("heading", 2)):  # fmt: skip
            if getattr(self, name) and width:
                out[name] = slice(at, at + width)
                at += width
        return out

    def blank_names(self) -> list[str]:
        """What an input ablation can hide (``#blank=``): the blocks that are on, and ``parked`` where the rays
        stop at parked agents."""
        return [*self.blocks(), *(["parked"] if self.parked else [])]

    def to_mapping(self) -> dict[str, Any]:
        d = asdict(self)
        d["lags"] = list(self.lags)
        return d


def goal_frame(pos: Array, goal: Array) -> tuple[Array, Array, Array]:
    """Distance ``(B, N)``, unit goal direction ``e`` and ``e_perp`` ``(B, N, 2)`` (e = x axis at the goal)."""
    to_goal = goal - pos
    d = np.sqrt(np.sum(to_goal * to_goal, axis=-1))
    e = np.where(d[..., None] > 1e-9, to_goal / np.maximum(d, 1e-9)[..., None], np.array([1.0, 0.0]))
    e_perp = np.stack([-e[..., 1], e[..., 0]], axis=-1)
    return d, e, e_perp


def _in_frame(v: Array, e: Array, e_perp: Array) -> Array:
    """Components of ``v`` ``(B, N, ..., 2)`` along ``e`` and ``e_perp`` ``(B, N, 2)``."""
    shape = (*e.shape[:2],) + (1,) * (v.ndim - 3) + (2,)
    e, e_perp = e.reshape(shape), e_perp.reshape(shape)
    return np.stack([np.sum(v * e, axis=-1), np.sum(v * e_perp, axis=-1)], axis=-1)


def range_scan(sim: SwarmSim, e: Array, n_rays: int, ray_range: float, parked: bool = False) -> Array:
    """Free range ``(B, N, n_rays)`` (m, capped at ``ray_range``) along rays at ``2 pi k / n_rays`` from ``e``,
    by sphere tracing the obstacles' signed distance (0 for an agent touching or inside an obstacle); with
    ``parked``, also to the first agent parked as an obstacle (``arrived_repel``) the agent would touch."""
    B, N = sim.B, sim.N
    angles = 2 * math.pi * np.arange(n_rays) / n_rays
    c, s = np.cos(angles), np.sin(angles)
    # Ray directions (B, N, R, 2): e rotated by each angle.
    dirs = np.stack([c * e[..., :1] - s * e[..., 1:], s * e[..., :1] + c * e[..., 1:]], axis=-1)
    t = np.full((B, N, n_rays), ray_range)
    if sim.obstacles.count:
        origin = np.broadcast_to(sim.pos[:, :, None, :], dirs.shape).reshape(B, N * n_rays, 2)
        t = free_distance(
            origin, dirs.reshape(B, N * n_rays, 2), ray_range, sim.obstacles, sim.config.agent_radius, _TRACE_STEPS
        ).reshape(B, N, n_rays)
    if parked and N > 1 and sim.config.arrived_repel and sim.arrived.any():
        t = np.minimum(t, parked_range(sim.pos, dirs, sim.arrived, 2 * sim.config.agent_radius, ray_range))
    return t


def tangent_opening(
    ranges: Array, d: Array, ray_range: float, jump: float = TANGENT_JUMP
) -> tuple[Array, NDArray[np.bool_]]:
    """TangentBug's first direction from a range scan ``(B, N, R)`` (m, rays at ``2 pi k / R`` from the goal
    direction, ``d`` ``(B, N)`` m away): the unit direction in the goal frame ``(B, N, 2)`` of the first ray past
    the obstacle's end, on the side whose end O minimises ``|O| + |goal - O|``; and where it applies ``(B, N)``: the
    goal ray stops short of the goal and the two sides' costs differ (a tie is left to the policy)."""
    R = ranges.shape[-1]
    angles = 2 * math.pi * np.arange(R) / R
    unit = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    k = np.arange(1, R // 2 + 1)
    costs, rays = [], []
    for side in (k % R, (-k) % R):  # counter-clockwise (left), clockwise (right); both end at the back ray
        before = np.concatenate([[0], side[:-1]])
        r, r_before = ranges[..., side], ranges[..., before]
        past = (r >= ray_range * (1 - 1e-6)) | (r - r_before > jump)
        first = np.argmax(past, axis=-1)  # the first ray past the end; none: argmax gives 0
        end_ray = before[first]
        reach = np.take_along_axis(ranges, end_ray[..., None], axis=-1)[..., 0]
        end = reach[..., None] * unit[end_ray]
        cost = reach + np.hypot(d - end[..., 0], end[..., 1])
        costs.append(np.where(past.any(axis=-1), cost, np.inf))
        rays.append(side[first])
    left = costs[0] < costs[1]
    direction = unit[np.where(left, rays[0], rays[1])]
    hidden = ranges[..., 0] < np.minimum(d, ray_range) * (1 - 1e-6)
    # One side without an end beyond the scan leaves the other; a tie (or no end at all) is the policy's.
    both = np.isfinite(costs[0]) & np.isfinite(costs[1])
    gap = np.abs(np.where(both, costs[0], 0.0) - np.where(both, costs[1], 0.0))
    found = np.where(both, gap > 1e-9, np.isfinite(costs[0]) | np.isfinite(costs[1]))
    return direction, hidden & found


def in_sight(sim: SwarmSim, d: Array, e: Array, ray_range: float, margin: float) -> NDArray[np.bool_]:
    """Agents ``(B, N)`` whose goal, ``d`` (m) away along the unit ``e`` ``(B, N, 2)``, lies within ``ray_range`` with
    the straight segment to it ``margin`` (m) clear of every obstacle beyond the agent radius: a wide range ray."""
    seen = d <= ray_range
    if sim.obstacles.count and seen.any():
        clearance = sim.config.agent_radius + margin
        seen &= free_distance(sim.pos, e, d, sim.obstacles, clearance, _SIGHT_STEPS) >= d
    return seen


def parked_range(pos: Array, dirs: Array, parked: NDArray[np.bool_], reach: float, ray_range: float) -> Array:
    """Distance ``(B, N, R)`` (m, ``ray_range`` if none) along each agent's rays ``dirs`` ``(B, N, R, 2)`` to the
    first of the ``_PARKED_SEEN`` nearest parked agents (``parked`` ``(B, N)``) whose centre comes within
    ``reach`` (m, two agent radii: contact); 0 along the rays towards one it already touches."""
    B, N = parked.shape
    off = pos[:, None, :, :] - pos[:, :, None, :]  # (B, N, N, 2): from agent i to agent j
    d2 = np.sum(off * off, axis=-1)
    seen = parked[:, None, :] & ~np.eye(N, dtype=bool) & (d2 < (ray_range + reach) ** 2)
    d2 = np.where(seen, d2, np.inf)
    if N > _PARKED_SEEN:  # the nearest few stop the rays first; the rest cost the (B, N, R, N) products
        near = np.argpartition(d2, _PARKED_SEEN - 1, axis=-1)[..., :_PARKED_SEEN]
        off = np.take_along_axis(off, near[..., None], axis=2)
        d2 = np.take_along_axis(d2, near, axis=-1)
    along = np.einsum("bnrd,bnkd->bnrk", dirs, off)
    miss = d2[:, :, None, :] - along * along  # squared distance of the centre from the ray's line
    hit = np.isfinite(d2)[:, :, None, :] & (along > 0) & (miss < reach * reach)
    first = along - np.sqrt(np.maximum(reach * reach - miss, 0.0))
    first = np.where(hit, np.maximum(first, 0.0), ray_range)
    return np.minimum(first.min(axis=-1), ray_range)


class ResidualObserver:
    """The observation of every agent of a ``SwarmSim`` (module doc); keeps each agent's position history.

    Call ``reset(sim, worlds)`` after those worlds reset, ``push(sim)`` after every step, ``features(sim)``
    for the current observation ``(B, N, obs_dim)`` float32 and ``to_world(sim, a)`` for the actions.
    """

    def __init__(self, config: ObserverConfig, n_worlds: int, n_agents: int) -> None:
        self.config = config
        self.size = max(config.lags) + 1
        self.hist = np.zeros((n_worlds, n_agents, self.size, 2))
        self.age = np.zeros(n_worlds, np.int64)
        self.head = 0
        # The stand escape (``stand_escape``): steps left of each agent's push, its kept side (+-1, 0 unchosen) and
        # the steps since its last push ended.
        self.push_left = np.zeros((n_worlds, n_agents), np.int64)
        self.hand = np.zeros((n_worlds, n_agents))
        self.quiet = np.zeros((n_worlds, n_agents), np.int64)
        # The sight gate (``sight_margin``): the agents it leaves to the field this step, and those it let go of
        # for the episode (``sight_release``).
        self.gated = np.zeros((n_worlds, n_agents), bool)
        self.released = np.zeros((n_worlds, n_agents), bool)
        # The field check (``field_check``): the agents its last look found the field alone brings home.
        self.field_home = np.zeros((n_worlds, n_agents), bool)

    def reset(self, sim: SwarmSim, worlds: NDArray[np.intp] | None = None) -> None:
        """Start the history of ``worlds`` (all by default) at their current positions."""
        if sim.dim != 2:
            raise ValueError(f"the residual observer is 2-D only, got a {sim.dim}-D scenario {sim.config.name!r}")
        idx = np.arange(sim.B) if worlds is None else np.asarray(worlds, np.intp)
        self.hist[idx] = sim.pos[idx][:, :, None, :]
        self.age[idx] = 0
        self.push_left[idx], self.hand[idx], self.quiet[idx] = 0, 0.0, 0
        self.gated[idx], self.released[idx], self.field_home[idx] = False, False, False

    def push(self, sim: SwarmSim) -> None:
        """Record the positions after a step."""
        self.head = (self.head + 1) % self.size
        self.hist[:, :, self.head] = sim.pos
        self.age += 1

    def stalled(self, sim: SwarmSim, distance: float) -> NDArray[np.bool_]:
        """Agents ``(B, N)`` that moved less than ``distance`` m over the longest lag, their world's history that
        long (an agent held in place by the field, a wall or its own push)."""
        lag = self.size - 1
        past = self.hist[:, :, (self.head - lag) % self.size]
        moved = np.sqrt(np.sum((sim.pos - past) ** 2, axis=-1))
        return (moved < distance) & (self.age >= lag)[:, None]

    def features(self, sim: SwarmSim) -> NDArray[np.float32]:
        """Every agent's observation ``(B, N, obs_dim)`` float32."""
        cfg, c = self.config, sim.config
        cap = c.speed_cap
        d, e, e_perp = goal_frame(sim.pos, sim.goal)
        B, N = sim.B, sim.N
        force = _in_frame(sim.force, e, e_perp)
        parts = [
            np.log1p(d)[..., None],
            # Saturates at 1: past the cap, a larger box adds no authority the cap lets through, and a scenario
            # with a slow cap (single_robot: 5) would otherwise show the policy an input it never met.
            np.full((B, N, 1), min(c.u_max / cap, 1.0)),
            np.clip(force / cap, -1.0, 1.0),
            np.log1p(np.sqrt(np.sum(sim.force * sim.force, axis=-1)))[..., None],
        ]
        if cfg.velocity:
            parts.append(_in_frame(sim.vel, e, e_perp) / cap)
        if cfg.rays:
            parts.append(range_scan(sim, e, cfg.n_rays, cfg.ray_range, cfg.parked) / cfg.ray_range)
        if cfg.history:
            for lag in cfg.lags:
                past = self.hist[:, :, (self.head - lag) % self.size]
                lived = np.clip(self.age, 1, lag)[:, None, None]
                parts.append(_in_frame(sim.pos - past, e, e_perp) / (cap * c.dt * lived))
            parts.append(np.broadcast_to(np.minimum(self.age / max(cfg.lags), 1.0)[:, None, None], (B, N, 1)))
        if cfg.neighbors and cfg.k_neighbors:
            k = cfg.k_neighbors
            _, off, mask = k_nearest(sim.pos, k, c.sensing_radius)
            rel = _in_frame(off, e, e_perp) / c.sensing_radius  # (B, N, k, 2)
            parts += [rel.reshape(B, N, 2 * k), mask.astype(float)]
        if cfg.heading:
            parts.append(np.stack([e[..., 0], -e[..., 1]], axis=-1))  # x axis: along e, along e_perp
        return np.concatenate(parts, axis=-1).astype(np.float32)

    def blank(self, feats: NDArray[np.float32], names: tuple[str, ...]) -> NDArray[np.float32]:
        """``feats`` with the blocks ``names`` set to what an empty world shows (free rays, no motion in the
        history, no neighbours, the goal along the x axis): the input ablation of a trained policy."""
        blocks = self.config.blocks()
        unknown = sorted(set(names) - set(blocks))
        if unknown:
            raise ValueError(f"blank: unknown or absent block(s) {unknown}; this observer has {sorted(blocks)}")
        out = feats.copy()
        for name in names:
            out[..., blocks[name]] = 1.0 if name == "rays" else 0.0
            if name == "heading":
                out[..., blocks[name].start] = 1.0
        return out

    @staticmethod
    def to_goal_frame(sim: SwarmSim, u: Array) -> Array:
        """World residuals ``(B, N, 2)`` as actions in the goal frame (the inverse turn of ``to_world``)."""
        _, e, e_perp = goal_frame(sim.pos, sim.goal)
        return _in_frame(u, e, e_perp)

    def to_world(self, sim: SwarmSim, a: Array) -> Array:
        """Actions ``(B, N, 2)`` read in the goal frame, as world residuals within ``+-u_max`` per axis: the
        residual turned to the world, or with ``action = "path"`` the path rule on the normalised direction
        (a zero direction is the goal's; with ``opening = "tangent"``, in worlds at their start, ``tangent_opening``'s
        where it applies; with ``stand_escape``, the escape push where an agent stands; with ``field_check``, zero
        where the field alone brings the agent home). Call it once a step: it counts the stand escape's pushes and
        the field check's steps."""
        u = self._policy_residual(sim, a)
        if self.config.field_check:
            self._check_field(sim)
        if self.config.stand_escape:
            u = self._stand_escape(sim, u)
        return np.where(self.field_home[..., None], 0.0, u) if self.config.field_check else u

    def _check_field(self, sim: SwarmSim) -> None:
        """Look again, in the worlds whose episode is at a multiple of ``field_check`` steps, which agents the field
        alone brings home (``field_arrivals``: one imagination of every world)."""
        if np.any(due := self.age % self.config.field_check == 0):
            self.field_home = np.where(due[:, None], field_arrivals(sim), self.field_home)

    def _policy_residual(self, sim: SwarmSim, a: Array) -> Array:
        """``to_world`` without the stand escape."""
        d, e, e_perp = goal_frame(sim.pos, sim.goal)
        cfg = self.config
        if cfg.opening == "tangent" and np.any(start := self.age == 0):
            # The scan again, of every world, at the steps where one starts: once an episode in the suite.
            ranges = range_scan(sim, e, cfg.n_rays, cfg.ray_range, cfg.parked)
            direction, use = tangent_opening(ranges, d, cfg.ray_range)
            a = np.where((use & start[:, None])[..., None], direction, a)
        u = a[..., :1] * e + a[..., 1:] * e_perp
        if self.config.action == "path":
            u = direction_residual(sim, u, self.config.path_agree, self.config.path_push, zero=e)
            if self.config.sight_margin:
                seen = in_sight(sim, d, e, self.config.ray_range, self.config.sight_margin)
                self.gated = seen & ~self.released
                u = np.where(self.gated[..., None], 0.0, u)
            return u
        return np.clip(u, -sim.config.u_max, sim.config.u_max)

    def _stand_escape(self, sim: SwarmSim, u: Array) -> Array:
        """The residuals ``u`` ``(B, N, 2)`` with the escape push (``u_max`` m/s along the nearest obstacle's
        surface) where an agent stands or has a push left (``ObserverConfig.stand_escape``)."""
        moving = ~sim.arrived
        free = (self.push_left == 0) & (self.quiet >= self.size - 1)  # no push in the last longest lag
        trigger = self.stalled(sim, self.config.stand_escape) & moving & free
        if self.config.field_check:
            trigger &= ~self.field_home
        if self.config.sight_release and self.config.sight_margin and np.any(release := trigger & self.gated):
            near = np.sqrt(np.sum((sim.goal - sim.pos) ** 2, axis=-1)) < self.config.sight_release
            release &= near
            self.released |= release
            trigger &= ~release
            self.quiet = np.where(release, 0, self.quiet)  # a longest lag on its own before it may be pushed
        if not (trigger.any() or self.push_left.any()):  # no push to run: skip the obstacle query
            self.quiet += 1
            return u
        normal = surface_normal(sim.pos, sim.goal, sim.obstacles)
        if trigger.any():
            side = escape_side(sim.pos, sim.goal, sim.force, normal)
            self.hand = np.where(trigger & (self.hand == 0), handedness(normal, side), self.hand)
            self.push_left = np.where(trigger, STAND_PUSH, self.push_left)
        active = (self.push_left > 0) & moving
        self.push_left = np.maximum(self.push_left - 1, 0)
        self.quiet = np.where(active, 0, self.quiet + 1)
        return np.where(active[..., None], sim.config.u_max * slide_direction(normal, self.hand), u)
