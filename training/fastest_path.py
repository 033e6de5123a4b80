"""A teacher that knows the field: follow the fastest path to the goal that the field and the action box allow.

The shortest-path follower (``training.shortest_path``) plans round the obstacles alone. Its path can ask for
motion that no residual of ``u_max`` per axis makes: where the attraction is stronger than the box, an
agent cannot move away from the goal, so the short way round the free end of a wall with the goal close
behind it is a dead end, and the teacher's labels there hold the agent against the field. This follower
plans on the time to the goal instead. On the same occupancy grid, an edge from cell a to its neighbour b
takes ``L / v``, where ``v`` is the largest speed along ``d = (b - a) / L`` that a drift ``F + u`` with
``|u_k| <= u_max`` and ``|F + u| <= speed_cap`` reaches at both ends (F: the field's force there, obstacles
and attraction, without the other agents), and no path uses an edge slower than ``MIN_SPEED``. Dijkstra from
the goal gives the time-to-goal map T. At every step the agent takes, of ``DIRECTIONS`` unit directions d, the
one that minimises ``r / v(d) + T(x + r d)`` (one cell ahead, a semi-Lagrangian step of the
Hamilton-Jacobi-Bellman equation of minimum time), or the straight line where the goal is in sight (as the
shortest-path follower). The path rule (``training.path_residual``) turns the direction into a residual.
Where T is infinite (the goal cannot be reached from there under the box), the map's values are the nearest
reachable cell's time plus the gap to it in m at 1 m/s, so the agent heads for the nearest reachable cell.
2-D only; the rest as ``ShortestPathFollower``. Measured weaker than the shortest-path follower, as a baseline
and as a teacher (README, "A teacher that knows the field and the box").
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.fields import make_field
from training.geodesic import _BLOCKED_WEIGHT, GeodesicMaps, world_layout
from training.shortest_path import ShortestPathFollower

Array = NDArray[np.float64]

#: Directions the agent chooses among, evenly spaced (a multiple of 8, so the grid's own moves are in).
DIRECTIONS = 32
#: An edge the drift crosses slower than this (m/s) is not taken.
MIN_SPEED = 0.05


def box_speed(force: Array, d: Array, u_max: float, speed_cap: float) -> Array:
    """The largest speed ``(...)`` (m/s) along unit directions ``d`` ``(..., dim)`` of a drift ``F + u`` with
    ``|u_k| <= u_max`` and ``|F + u| <= speed_cap`` on forces ``F`` ``(..., dim)``; 0 where none moves along d."""
    low = np.zeros(np.broadcast_shapes(force.shape, d.shape)[:-1])
    high = np.full_like(low, float(speed_cap))
    for k in range(d.shape[-1]):
        dk, fk = d[..., k], force[..., k]
        flat = np.abs(dk) < 1e-12
        # v d_k within [F_k - u_max, F_k + u_max]: an interval of v, or every v / none where d_k = 0.
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = (fk - u_max) / dk, (fk + u_max) / dk
        lo_k = np.where(flat, np.where(np.abs(fk) <= u_max, -np.inf, np.inf), np.minimum(a, b))
        hi_k = np.where(flat, np.where(np.abs(fk) <= u_max, np.inf, -np.inf), np.maximum(a, b))
        low, high = np.maximum(low, lo_k), np.minimum(high, hi_k)
    return np.where(high >= low, np.maximum(high, 0.0), 0.0)


class TimeMaps(GeodesicMaps):
    """Time-to-goal maps ``(B, N, *grid)`` (s) of a ``SwarmSim``'s worlds under its field and action box."""

    def __init__(self, sim: Any, low: Array, high: Array, cell: float, inflate: float) -> None:
        super().__init__(low, high, cell, inflate, sim.B, sim.N)
        self._sim = sim
        graph = self._graph
        delta = graph.centres[graph.src] - graph.centres[graph.dst]
        self._travel = delta / graph.length[:, None]  # an agent on an edge moves from dst to src
        self._fields: dict[int, tuple[Any, Any]] = {}

    def _field(self, w: int) -> Any:
        """World ``w``'s field bound to its current layout (rebuilt when the layout is redrawn)."""
        sim = self._sim
        held = self._fields.get(w)
        # The sim replaces its Obstacles at every redraw; holding the one a field was built from keeps its id.
        if held is None or held[0] is not sim.obstacles:
            cfg = sim.config
            held = (sim.obstacles, make_field(cfg.field, cfg.field_params, world_layout(sim.obstacles, w), cfg.domain))
            self._fields[w] = held
        return held[1]

    def _edge_cost(self, w: int, goal: Array) -> Array:
        """Seconds to cross every edge of the grid towards ``goal`` in world ``w`` (module doc)."""
        cfg, graph = self._sim.config, self._graph
        centres = graph.centres
        force = self._field(w).force(centres, np.broadcast_to(goal, centres.shape))
        # Centres inside an obstacle may see an infinite repulsion; their cells are blocked, so any finite value does.
        force = np.nan_to_num(force, nan=0.0, posinf=1e6, neginf=-1e6)
        speed = np.minimum(
            box_speed(force[graph.src], self._travel, cfg.u_max, cfg.speed_cap),
            box_speed(force[graph.dst], self._travel, cfg.u_max, cfg.speed_cap),
        )
        return np.where(speed >= MIN_SPEED, graph.length / np.maximum(speed, MIN_SPEED), _BLOCKED_WEIGHT)


class FastestPathFollower(ShortestPathFollower):
    """The minimum-time follower of the module doc, batched over every agent of every 2-D world."""

    name = "fastest"

    def _make_maps(self, sim: Any, low: Array, high: Array, cell: float) -> GeodesicMaps:
        if sim.dim != 2:
            raise ValueError(f"the fastest-path follower is 2-D only; scenario {sim.config.name!r} is {sim.dim}-D")
        if self.crop:
            raise ValueError(f"the fastest-path follower plans on the whole grid: crop must be 0, got {self.crop!r}")
        angles = 2 * np.pi * np.arange(DIRECTIONS) / DIRECTIONS
        self._directions = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        return TimeMaps(sim, low, high, cell, sim.config.agent_radius + self.margin)

    def _descent(self, sim: Any, at: Array) -> Array:
        """The direction ``(B, N, 2)`` of the smallest time one cell ahead plus the time to get there, at ``at``."""
        cfg = sim.config
        own = sim.force
        if sim.N > 1 and cfg.agent_repulsion > 0:  # the field alone, as the maps were planned
            own = sim.field.force(sim.pos, sim.goal, geometry=sim._geometry())
        d = self._directions[:, None, None, :]  # (K, 1, 1, 2)
        reach = 2 * self.h
        ahead = self.maps.distance(at[None] + reach * d)  # (K, B, N)
        speed = box_speed(own[None], d, cfg.u_max, cfg.speed_cap)
        total = ahead + reach / np.maximum(speed, MIN_SPEED)
        return self._directions[np.argmin(total, axis=0)]


#: The path followers by name: the suite's map-reading baselines and DAgger's teachers (``imitation.teacher``).
FOLLOWERS: dict[str, type[ShortestPathFollower]] = {"shortest": ShortestPathFollower, "fastest": FastestPathFollower}
