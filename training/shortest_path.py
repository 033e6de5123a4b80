"""An upper bound for residual policies: follow the shortest path round the obstacles, with full knowledge.

At every step each agent takes the descent direction ``s`` of its geodesic distance map
(``training.geodesic``: Dijkstra on an occupancy grid of the world's obstacles inflated by the agent's
radius plus ``margin``, by central differences of the interpolated map; the straight line within ``direct``
m of the goal or where the segment to it keeps that clearance) and wants the speed
``v = min(speed_cap, 0.8 d / dt)`` along it. As a residual on the field's own force F (the inter-agent
repulsion is left to act): ``u = clip(max(v - F.s, 0) s - F_perp, -u_max, u_max)``, which makes up the
speed along ``s`` the field does not give and cancels the field across ``s`` (unless the field already
heads within about 30 degrees of ``s``: ``agree``), never braking a field that already pushes along the
path; where that clipped drift would not advance along ``s``, the residual is the box's largest push along
``s`` instead. It reads the world's state (obstacles, goals), which no local policy can, so it stands for
what a residual of the same ``u_max`` can reach (a reference, not a proof of optimality); it is no local
controller.

A target area of mode ``center`` is a goal as a whole (the map measures the distance to the area, which an
agent reaches on entering it). An area of mode ``edge`` gives each agent a point of its boundary that slides
as it moves and jumps along the perimeter when a parked agent takes it (``swarm_env.perimeter``): there each
agent has a map to its own point, rebuilt when that point has moved ``regoal`` m since the map was built.
Agents parked with ``arrived_repel`` (in an area, on its edge, or at their own point goals) are obstacles of
the map: an area's maps are rebuilt on every arrival, the point-goal maps of the agents still moving at most
every ``replan_every`` steps, and a straight segment that passes a parked agent is not in sight. A moving
target raises ``ValueError``, and the suite reports the policy as refused there.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.geometry import free_distance
from swarm_env.validation import require_cosine, require_int, require_positive
from training.geodesic import GeodesicMaps
from training.path_residual import AGREE, path_residual

Obs = dict[str, NDArray[np.float32]]
Array = NDArray[np.float64]

#: Cap on the memory of the distance maps (B N grid cells, float64): the grid coarsens past it.
MAP_BYTES = 400e6
_TIE_BREAK = np.array([0.6, 0.8, 0.0])
#: Sphere-tracing iterations of the line-of-sight test; a segment that grazes a wall needs more and is then
#: taken as hidden (the map's direction is used), which errs on the safe side.
_SIGHT_STEPS = 16
#: Clearance (m) beyond contact kept from an agent parked at its point goal: the obstacles' margin would close
#: the 1 m gaps of a grid of goals, and the inter-agent repulsion is left to act.
_PARKED_MARGIN = 0.2


class ShortestPathFollower:
    """The geodesic-gradient follower of the module doc, batched over every agent of every world.

    Args:
        cell: grid cell side, m (at least ``cell_3d`` in 3-D; coarsened to keep the maps under ``MAP_BYTES``).
        cell_3d: the smallest cell in 3-D, where a 0.2 m grid of a 10 m cube is 125 000 cells per map (0.25 m: 64 000).
        margin: clearance added to the agent radius when blocking cells, m.
        direct: distance to the goal within which the straight line is taken, m.
        agree: the cosine between the field and the path above which the field's sideways part is kept
            (1: always cancelled, the earlier rule).
        replan_every: with point goals, the fewest steps between two rebuilds of a world's maps round its
            newly parked agents (0: never, the first version's rule: parked agents are left to the field).
        regoal: on an area's edge, how far (m) an agent's boundary point moves before its world's maps are rebuilt.
        crop: 0 plans each world's maps on the whole domain; above 0, on the box round its obstacles, goals and
            agents grown by this many m (``training.geodesic.GeodesicMaps``): fewer cells in a 3-D cube.
    """

    name = "shortest"

    def __init__(
        self,
        cell: float = 0.2,
        margin: float = 0.4,
        direct: float = 0.6,
        cell_3d: float = 0.25,
        agree: float = AGREE,
        replan_every: int = 10,
        crop: float = 0.0,
        regoal: float = 0.3,
    ) -> None:
        require_positive("shortest-path cell", cell)
        require_cosine("shortest-path agree", agree)
        self.agree = float(agree)
        require_int("shortest-path replan_every", replan_every, minimum=0)
        self.replan_every = int(replan_every)
        require_positive("shortest-path cell_3d", cell_3d)
        require_positive("shortest-path margin", margin, allow_zero=True)
        require_positive("shortest-path direct", direct)
        require_positive("shortest-path crop", crop, allow_zero=True)
        require_positive("shortest-path regoal", regoal)
        self.crop, self.regoal = float(crop), float(regoal)
        self.cell, self.margin, self.direct, self.cell_3d = float(cell), float(margin), float(direct), float(cell_3d)
        self._sim: Any = None

    def reset_sim(self, sim: Any) -> None:
        """Build the distance maps of every (world, agent) of ``sim`` after its reset."""
        cfg = sim.config
        if cfg.target_path.kind != "static":
            raise ValueError(
                f"the shortest-path follower needs static goals; scenario {cfg.name!r} has a "
                f"{cfg.target_path.kind!r} target path"
            )
        low, high = np.asarray(cfg.domain_low, float), np.asarray(cfg.domain_high, float)
        cell = self.cell if sim.dim == 2 else max(self.cell, self.cell_3d)
        volume = float(np.prod(high - low))
        # Coarsen until the maps fit: B N (volume / cell^dim) float64 values.
        while sim.B * sim.N * volume / cell**sim.dim * 8 > MAP_BYTES:
            cell *= 1.25
        self.maps = self._make_maps(sim, low, high, cell)
        self.h = 0.5 * cell
        self._sim = sim
        self._parked = np.zeros((sim.B, sim.N), bool)
        self._since = np.zeros(sim.B, np.int64)  # steps since each world's last rebuild round parked agents
        self._planned = sim.goal.copy()  # the goals the maps were built to (an area's edge moves them)
        self.update_maps(sim, np.arange(sim.B))

    def _make_maps(self, sim: Any, low: Array, high: Array, cell: float) -> GeodesicMaps:
        """The distance maps of every (world, agent) of ``sim`` on a grid of ``cell`` m over ``[low, high]``."""
        return GeodesicMaps(low, high, cell, sim.config.agent_radius + self.margin, sim.B, sim.N, self.crop)

    def update_maps(self, sim: Any, worlds: NDArray[np.intp]) -> None:
        """Recompute the maps of ``worlds`` of ``sim`` (after they reset): to each agent's goal, or to the
        target area as a whole, which an agent reaches on entering it."""
        cfg = sim.config
        worlds = np.asarray(worlds, np.intp)
        # Agents parked (in the area, or at their goals) stand as obstacles to the others (arrived_repel): plan
        # round them. A reset world has none parked.
        self._parked[worlds] = sim.arrived[worlds] & cfg.arrived_repel
        # A reset world's first rebuild is not held back.
        self._since[worlds] = np.where(sim.arrived[worlds].any(axis=1), 0, self.replan_every)
        discs = [sim.pos[w][self._parked[w]] for w in worlds]
        self._planned[worlds] = sim.goal[worlds]
        if not _area_as_goal(cfg):
            moving = [~sim.arrived[w] for w in worlds]
            grow = cfg.agent_radius + _PARKED_MARGIN
            self.maps.update(worlds, sim.obstacles, sim.goal, None, discs, cfg.agent_radius, moving, grow, sim.pos)
            return
        self.maps.update(worlds, sim.obstacles, sim.goal, sim.area_half, discs, cfg.agent_radius, starts=sim.pos)

    def act_sim(self, sim: Any) -> Array:
        """Residuals ``(B, N, dim)`` for every agent of ``sim``: the path rule (``training.path_residual``) on
        ``direction(sim)``."""
        return path_residual(sim, self.direction(sim), self.agree, parked_push=bool(self.replan_every))

    def direction(self, sim: Any) -> Array:
        """Unit directions ``(B, N, dim)`` of the shortest paths from every agent of ``sim`` (once per step: it
        rebuilds the maps round agents parked since the last call)."""
        cfg, pos, goal = sim.config, sim.pos, sim.goal
        fresh = np.zeros(sim.B, bool)
        if cfg.arrived_repel and sim.N > 1 and (cfg.target_area is not None or self.replan_every):
            fresh = np.any(sim.arrived & ~self._parked, axis=1)
            if cfg.target_area is None:  # a map per moving agent: rebuilt at most every replan_every steps
                fresh &= self._since >= self.replan_every
        if cfg.target_area is not None and cfg.target_area.mode == "edge":
            moved = np.linalg.norm(goal - self._planned, axis=-1) > self.regoal
            fresh |= np.any(moved & ~sim.arrived, axis=1)
        if fresh.any():
            self.update_maps(sim, np.flatnonzero(fresh))
        self._since += 1
        to_goal = goal - pos
        dist = np.linalg.norm(to_goal, axis=-1)
        # Sampled a little off the agent: on a ridge of the map (a layout symmetric about the start-goal line)
        # the centred differences cancel; off it, one side wins. In 2-D the offset is fixed in the goal frame
        # (ahead and to the left), so the side is one a goal-frame policy can learn; in 3-D fixed in the world.
        if sim.dim == 2:
            e = to_goal / np.maximum(dist, 1e-9)[..., None]
            offset = _TIE_BREAK[0] * e + _TIE_BREAK[1] * np.stack([-e[..., 1], e[..., 0]], axis=-1)
        else:
            offset = _TIE_BREAK
        descent = self._descent(sim, pos + 0.3 * self.h * offset)
        straight = (dist < self.direct) | (np.linalg.norm(descent, axis=-1) < 1e-9) | self._in_sight(sim, dist)
        s = np.where(straight[..., None], to_goal, descent)
        s = s / np.maximum(np.linalg.norm(s, axis=-1, keepdims=True), 1e-12)
        return s

    def _descent(self, sim: Any, at: Array) -> Array:
        """The maps' descent ``(B, N, dim)`` (minus their gradient, by central differences) at points ``at``."""
        steps = self.h * np.eye(sim.dim)[:, None, None, :]  # (dim, 1, 1, dim): one probe pair per axis
        ahead, behind = np.split(self.maps.distance(np.concatenate([at + steps, at - steps])), 2)
        return -np.stack([(ahead[k] - behind[k]) / (2 * self.h) for k in range(sim.dim)], axis=-1)

    def _in_sight(self, sim: Any, dist: Array) -> NDArray[np.bool_]:
        """Agents ``(B, N)`` whose straight segment to the goal keeps the map's clearance from every obstacle (by
        sphere tracing): there the straight line is the shortest path, and the grid map's descent, quantised
        to its eight (26) neighbour directions, would bend it by up to 22 degrees."""
        seen = np.ones(dist.shape, bool)
        if sim.obstacles.count:
            ray = (sim.goal - sim.pos) / np.maximum(dist, 1e-9)[..., None]
            clearance = sim.config.agent_radius + self.margin
            seen = free_distance(sim.pos, ray, dist, sim.obstacles, clearance, _SIGHT_STEPS) >= dist
        if _area_as_goal(sim.config):  # parked agents are no obstacles of the sim: trust the map there
            seen &= ~self._parked.any(axis=1)[:, None]
        elif self._parked.any():
            clearance = 2 * sim.config.agent_radius + _PARKED_MARGIN
            seen &= ~_passes_parked(sim.pos, sim.goal, dist, self._parked, clearance)
        return seen

    # The env face (``baselines.policies.Policy``): an oracle, so it reads the env's simulator.
    def reset(self, env: Any, seed: int | None) -> None:
        """Build the maps of ``env``'s one world (a ``SwarmEnv``)."""
        self._names = {a: i for i, a in enumerate(env.possible_agents)}
        self.reset_sim(env.sim)

    def act(self, observations: Obs) -> Obs:
        """Actions ``(dim,)`` float32 for the agents in ``observations``, from the env's simulator state."""
        if not observations:
            return {}
        u = self.act_sim(self._sim)[0].astype(np.float32)
        return {a: u[self._names[a]] for a in observations}


def _area_as_goal(cfg: Any) -> bool:
    """Whether ``cfg``'s goal is a target area as a whole (mode ``center``), planned by one map a world."""
    return cfg.target_area is not None and cfg.target_area.mode == "center"


def _passes_parked(
    pos: Array, goal: Array, dist: Array, parked: NDArray[np.bool_], clearance: float
) -> NDArray[np.bool_]:
    """Agents ``(B, N)`` at ``pos`` whose segment to the goal passes within ``clearance`` (m) of an agent of their
    world flagged in ``parked`` ``(B, N)``, not counting one parked within it of the goal."""
    ray = (goal - pos) / np.maximum(dist, 1e-9)[..., None]
    off = pos[:, None, :, :] - pos[:, :, None, :]  # (B, N, N, dim): agent i to agent j
    along = np.clip(np.sum(off * ray[:, :, None, :], axis=-1), 0.0, dist[..., None])
    gap = np.linalg.norm(off - along[..., None] * ray[:, :, None, :], axis=-1)
    at_goal = np.linalg.norm(pos[:, None, :, :] - goal[:, :, None, :], axis=-1) < clearance
    return np.any(parked[:, None, :] & (gap < clearance) & ~at_goal, axis=-1)
