"""Shortest-path ("geodesic") distance to a goal around the obstacles, on an occupancy grid.

Used to shape the progress reward (measured: see README, "Training"): straight-line progress pays an
agent to dive into a concave obstacle, the decrease of the distance *around* the obstacles does not. The
policy never sees these maps; its observations stay local.

The grid covers the domain with cubic cells of side ``cell``. A cell is blocked when its centre lies
within ``inflate + cell / 2`` of an obstacle (the agent's radius, plus half a cell so that a wall thinner
than a cell cannot leak through a diagonal move). Dijkstra on the 8-connected (2-D) or 26-connected (3-D)
grid runs from a virtual source joined to the free cells around the goal by their exact distances; a
blocked cell takes its nearest free cell's value plus the distance to it, so the map is finite wherever
an agent can be. Points are looked up by (bi/tri)linear interpolation of the cell-centre values. A world can be
planned on the part of the grid round its obstacles, agents and goals (``GeodesicMaps``'s ``crop``): exact there,
and extended outside by the nearest planned value plus the straight way to it.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from swarm_env.geometry import Obstacles, signed_distance
from swarm_env.validation import require_positive

Array = NDArray[np.float64]

#: Weight given to an edge that touches a blocked cell: large enough that no path uses it.
_BLOCKED_WEIGHT = 1e9
#: Cell-centre distances above this came through a blocked edge: the cell is cut off from the goal.
_UNREACHABLE = 1e8


@dataclass(frozen=True)
class Grid:
    """A regular grid over ``[low, high]``: cell centres at ``low + (index + 1/2) cell``; ``shape`` per axis."""

    low: Array
    cell: float
    shape: tuple[int, ...]

    @staticmethod
    def over(low: Array, high: Array, cell: float) -> Grid:
        """The grid of cells of side ``cell`` (m) covering the box ``[low, high]``."""
        require_positive("grid cell", cell)
        low, high = np.asarray(low, float), np.asarray(high, float)
        shape = tuple(int(n) for n in np.maximum(np.ceil((high - low) / cell - 1e-9), 1).astype(int))
        return Grid(low, float(cell), shape)

    @property
    def dim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def centres(self) -> Array:
        """Cell centres ``(size, dim)`` in C order."""
        axes = [self.low[k] + (np.arange(n) + 0.5) * self.cell for k, n in enumerate(self.shape)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.dim)


class _GridGraph:
    """The grid's neighbour structure as a fixed CSR pattern; only edge weights change per layout."""

    def __init__(self, grid: Grid) -> None:
        self.grid = grid
        shape = np.asarray(grid.shape)
        strides = np.asarray([int(np.prod(shape[k + 1 :])) for k in range(grid.dim)], np.int64)
        steps = np.asarray([s for s in itertools.product((-1, 0, 1), repeat=grid.dim) if any(s)])
        # A step stays on the grid where it does along every axis: an outer product of one mask per axis.
        along = [{-1: np.arange(n) > 0, 0: np.ones(n, bool), 1: np.arange(n) < n - 1} for n in grid.shape]
        inside = np.empty((grid.size, len(steps)), bool)
        for j, step in enumerate(steps):
            ok = along[0][int(step[0])]
            for k in range(1, grid.dim):
                ok = np.logical_and.outer(ok, along[k][int(step[k])])
            inside[:, j] = ok.reshape(-1)
        # The steps in this order have increasing index offsets, so each cell's edges come out sorted by dst:
        # the CSR order without a sort.
        src, which = np.nonzero(inside)
        self.src, self.dst = src, src + (steps @ strides)[which]
        self.length = (grid.cell * np.sqrt(np.count_nonzero(steps, axis=-1)))[which]
        self.indptr = np.searchsorted(self.src, np.arange(grid.size + 1)).astype(np.int64)
        self.centres = grid.centres()
        # The graph Dijkstra reads, with one more row for a virtual source: its buffers are kept (scipy's csgraph
        # takes 32-bit indices; a copy per map of every edge was a third of a 3-D map's time).
        edges = self.src.size
        index = np.int32 if edges + grid.size < np.iinfo(np.int32).max - 2**16 else np.int64
        self._indptr = np.append(self.indptr, edges).astype(index)
        self._indices = np.append(self.dst, np.zeros(64, np.int64)).astype(index)
        self._data = np.zeros(edges + 64)

    def edge_weights(self, blocked: NDArray[np.bool_], cost: Array | None = None) -> Array:
        """Each edge's weight ``(edges,)``: its length (or ``cost``), huge where it touches a ``blocked`` cell."""
        free = ~blocked.reshape(-1)
        return np.where(free[self.src] & free[self.dst], self.length if cost is None else cost, _BLOCKED_WEIGHT)

    def distances(
        self, blocked: NDArray[np.bool_], goal: Array, half: Array | None = None, weight: Array | None = None
    ) -> Array:
        """Geodesic distance ``(size,)`` from ``goal`` ``(dim,)`` to every cell centre (blocked cells: huge); with
        ``half`` ``(dim,)``, from the box ``goal +- half`` (a target area: every free cell inside is a source).
        ``weight``: the edges' weights, ``edge_weights(blocked, cost)`` (default: their lengths); with a ``cost``
        of each edge, the time to travel it from ``dst`` to ``src``, a time-to-goal map (the join to the goal
        stays a length)."""
        grid = self.grid
        free = ~blocked.reshape(-1)
        weight = self.edge_weights(blocked) if weight is None else weight
        join = np.zeros(0, np.int64)
        if half is not None:
            inside = np.all(np.abs(self.centres - goal) <= half, axis=-1) & free
            join = np.flatnonzero(inside)
            near = np.zeros(join.size)
        if join.size == 0:
            # Virtual source V = size, joined to the free cells within 1.5 cells of the goal by exact distances.
            reach = 1.5 * grid.cell * np.sqrt(grid.dim)
            close = np.flatnonzero(np.all(np.abs(self.centres - goal) <= reach, axis=-1))
            near_close = np.linalg.norm(self.centres[close] - goal, axis=-1)
            join = close[(near_close <= reach) & free[close]]
            if join.size == 0:  # goal deep in a blocked region (closer than the inflation): join its own cell
                join = np.array([int(np.argmin(np.linalg.norm(self.centres - goal, axis=-1)))])
            near = np.linalg.norm(self.centres[join] - goal, axis=-1)
        edges, n = self.src.size, grid.size + 1
        if self._data.size < edges + join.size:
            self._indices = np.append(self._indices[:edges], np.zeros(join.size, self._indices.dtype))
            self._data = np.zeros(edges + join.size)
        self._data[:edges] = weight
        self._data[edges : edges + join.size] = np.maximum(near, 1e-9)
        self._indices[edges : edges + join.size] = join
        self._indptr[-1] = edges + join.size
        graph = csr_matrix((self._data[: edges + join.size], self._indices[: edges + join.size], self._indptr), (n, n))
        return dijkstra(graph, directed=True, indices=grid.size)[: grid.size]


def layout_bounds(obstacles: Obstacles) -> tuple[Array, Array]:
    """The corners ``(dim,)``, ``(dim,)`` of the axis-aligned box round one unbatched layout's obstacles (an
    empty layout: +inf, -inf)."""
    box_reach = np.einsum("mij,mj->mi", np.abs(obstacles.box_rot), obstacles.box_half)
    poly = obstacles.poly_vertices.reshape(-1, obstacles.poly_vertices.shape[-1])
    lows = [obstacles.sphere_center - obstacles.sphere_radius[:, None], obstacles.box_center - box_reach]
    highs = [obstacles.sphere_center + obstacles.sphere_radius[:, None], obstacles.box_center + box_reach]
    if obstacles.dim == 2:
        lows, highs = lows + [poly], highs + [poly]
    return np.min(np.concatenate(lows), axis=0, initial=np.inf), np.max(np.concatenate(highs), axis=0, initial=-np.inf)


def blocked_cells(grid: Grid, obstacles: Obstacles, inflate: float, centres: Array | None = None) -> NDArray[np.bool_]:
    """Blocked cells ``grid.shape`` of one unbatched layout: centres within ``inflate + cell/2`` of an obstacle."""
    blocked = np.zeros(grid.size, bool)
    if obstacles.count == 0:
        return blocked.reshape(grid.shape)
    centres = grid.centres() if centres is None else centres
    margin = inflate + 0.5 * grid.cell
    # Only cells inside the layout's box (plus the margin) can be blocked: test just those.
    lo, hi = layout_bounds(obstacles)
    lo, hi = lo - margin, hi + margin
    cand = np.flatnonzero(np.all((centres >= lo) & (centres <= hi), axis=-1))
    if cand.size:
        sd = signed_distance(centres[cand], obstacles)
        blocked[cand] = np.min(sd, axis=-1) < margin
    return blocked.reshape(grid.shape)


def distance_map(
    grid: Grid,
    blocked: NDArray[np.bool_],
    goal: Array,
    graph: _GridGraph | None = None,
    half: Array | None = None,
    weight: Array | None = None,
) -> Array:
    """Geodesic distance ``grid.shape`` from ``goal`` (or the box ``goal +- half``) to every cell centre, finite
    everywhere (see module doc); ``weight``: the edges' weights (``_GridGraph.distances``)."""
    graph = graph or _GridGraph(grid)
    box = None if half is None else np.asarray(half, float)
    dist = graph.distances(blocked, np.asarray(goal, float), box, weight).reshape(grid.shape)
    reach = (~blocked) & (dist < _UNREACHABLE)
    if not reach.any():
        raise ValueError(f"goal {tuple(goal)} is not reachable from any free cell of the grid")
    # Unreachable free pockets and blocked cells: nearest reachable cell's value plus the gap to it.
    gap, nearest = ndimage.distance_transform_edt(~reach, sampling=grid.cell, return_indices=True)
    return np.where(reach, dist, dist[tuple(nearest)] + gap)


def interpolate(maps: Array, grid: Grid, pos: Array) -> Array:
    """Values ``(*K, *L)`` of maps ``(*L, *grid.shape)`` at points ``(*K, *L, dim)`` (``K``: any number of probes
    per map), by multilinear interpolation."""
    shape = np.asarray(grid.shape)
    n_maps = maps.size // max(grid.size, 1)
    lead = pos.shape[:-1]
    u = (pos.reshape(-1, n_maps, grid.dim) - grid.low) / grid.cell - 0.5
    u = np.clip(u, 0.0, shape - 1)
    base = np.minimum(np.floor(u).astype(np.int64), np.maximum(shape - 2, 0))
    frac = u - base
    flat = maps.reshape(n_maps, -1)
    rows = np.arange(n_maps)
    strides = np.asarray([int(np.prod(shape[k + 1 :])) for k in range(grid.dim)])
    out = np.zeros(frac.shape[:-1])
    for corner in itertools.product((0, 1), repeat=grid.dim):
        c = np.asarray(corner)
        idx = np.minimum(base + c, shape - 1)
        side = np.where(c == 1, frac, 1.0 - frac)
        weight = side[..., 0]
        for k in range(1, grid.dim):  # the product in axis order, as np.prod forms it
            weight = weight * side[..., k]
        out = out + weight * flat[rows, idx @ strides]
    return out.reshape(lead)


def world_layout(obstacles: Obstacles, w: int) -> Obstacles:
    """World ``w``'s layout out of a batched ``Obstacles`` (arrays with a leading world axis)."""
    return Obstacles(**{f.name: np.asarray(getattr(obstacles, f.name))[w] for f in dataclasses.fields(obstacles)})


@dataclass(frozen=True)
class Window:
    """One world's part of the whole grid (``GeodesicMaps``'s crop): its grid and graph; a whole-grid cell reads the
    window cell ``take`` and adds ``gap`` m (0 inside)."""

    grid: Grid
    graph: _GridGraph
    take: tuple[NDArray[np.int64], ...]
    gap: Array


class GeodesicMaps:
    """One geodesic map per (world, agent) of a ``SwarmSim``, recomputed for the worlds that reset.

    Args:
        low, high: the domain ``(dim,)``.
        cell: grid cell side, m.
        inflate: obstacle inflation, m (the agent radius).
        n_worlds, n_agents: B and N.
        crop: 0 plans on the whole grid. Above 0, each world is planned on the grid's cells within ``crop`` m of
            the box round its obstacles, goals and the ``starts`` given to ``update`` (a 3-D world fills a
            fraction of its cube), and a cell outside takes the nearest planned cell's value plus the distance
            to it. Exact inside wherever no shortest path leaves the box.
    """

    def __init__(
        self, low: Array, high: Array, cell: float, inflate: float, n_worlds: int, n_agents: int, crop: float = 0.0
    ) -> None:
        require_positive("geodesic inflate", inflate, allow_zero=True)
        require_positive("geodesic crop", crop, allow_zero=True)
        self.grid = Grid.over(low, high, cell)
        self.inflate = float(inflate)
        self.crop = float(crop)
        self._graph = _GridGraph(self.grid)
        self.maps = np.zeros((n_worlds, n_agents, *self.grid.shape))

    def update(
        self,
        worlds: NDArray[np.intp],
        obstacles: Obstacles,
        goals: Array,
        half: Array | None = None,
        discs: Sequence[Array] | None = None,
        disc_radius: float = 0.0,
        agents: Sequence[NDArray[np.bool_]] | None = None,
        disc_inflate: float | None = None,
        starts: Array | None = None,
    ) -> None:
        """Recompute the maps of ``worlds`` from batched ``obstacles`` and goals ``(B, N, dim)``.

        With ``half`` ``(B, dim)``, each world's goals are the centre of a target area of those half extents, and
        its one map measures the distance to the area. ``discs`` (one ``(K, dim)`` array per world of ``worlds``)
        adds round obstacles of radius ``disc_radius`` (parked agents), inflated by ``disc_inflate`` (default:
        as the obstacles); a map whose goal they cut off (an area they cover, a goal within their clearance) is
        planned without them. With point goals, ``agents`` (an ``(N,)`` mask per world of ``worlds``) limits the
        rebuild to those agents' maps. ``starts`` ``(B, N, dim)``: the agents' positions, which a cropped
        world's box covers."""
        for j, w in enumerate(np.asarray(worlds, dtype=np.intp)):
            layout = world_layout(obstacles, int(w))
            points = [goals[w]] + ([] if starts is None else [starts[w]])
            if half is not None:
                points += [goals[w] - half[w], goals[w] + half[w]]
            window = self._window(layout, np.concatenate(points))
            grid, graph = (self.grid, self._graph) if window is None else (window.grid, window.graph)
            blocked = blocked_cells(grid, layout, self.inflate, graph.centres)
            parked = None
            if discs is not None and len(discs[j]):
                gap = np.min(np.linalg.norm(graph.centres[:, None, :] - discs[j][None], axis=-1), axis=-1)
                grow = self.inflate if disc_inflate is None else disc_inflate
                parked = blocked | (gap < disc_radius + grow + 0.5 * grid.cell).reshape(blocked.shape)
            weights: dict[str, Array] = {}  # one layout's edge weights, for all of its goals
            if half is not None:
                area = self._map(int(w), blocked, parked, goals[w, 0], half[w], graph, weights)
                self.maps[w] = self._spread(area, window)[None]
                continue
            # Agents sharing a goal (a crowd on one point, a target area's centre) share one map.
            rebuild = np.ones(goals.shape[1], bool) if agents is None else np.asarray(agents[j], bool)
            if not rebuild.any():
                continue
            unique, inverse = np.unique(goals[w][rebuild], axis=0, return_inverse=True)
            maps = np.stack(
                [self._spread(self._map(int(w), blocked, parked, g, None, graph, weights), window) for g in unique]
            )
            self.maps[w, rebuild] = maps[np.asarray(inverse).reshape(-1)]

    def _window(self, layout: Obstacles, points: Array) -> Window | None:
        """The window of one world round its obstacles and ``points`` ``(K, dim)``; None without a crop or where it
        would be the whole grid."""
        if self.crop == 0:
            return None
        grid = self.grid
        lo, hi = layout_bounds(layout)
        lo = np.minimum(lo, np.min(points, axis=0)) - self.crop
        hi = np.maximum(hi, np.max(points, axis=0)) + self.crop
        first = np.clip(np.floor((lo - grid.low) / grid.cell).astype(np.int64), 0, np.asarray(grid.shape) - 1)
        count = np.maximum(np.minimum(np.ceil((hi - grid.low) / grid.cell).astype(np.int64), grid.shape) - first, 1)
        if np.array_equal(count, grid.shape):
            return None
        part = Grid(grid.low + first * grid.cell, grid.cell, tuple(int(n) for n in count))
        # Each cell of the whole grid reads its nearest window cell, and adds the way to it.
        near = [np.clip(np.arange(n), first[k], first[k] + count[k] - 1) for k, n in enumerate(grid.shape)]
        gaps = np.meshgrid(*[(np.arange(n) - near[k]) * grid.cell for k, n in enumerate(grid.shape)], indexing="ij")
        take = np.ix_(*[a - first[k] for k, a in enumerate(near)])
        return Window(part, _GridGraph(part), take, np.sqrt(sum(g * g for g in gaps)))

    @staticmethod
    def _spread(values: Array, window: Window | None) -> Array:
        """A map ``values`` on a world's window, spread to the whole grid (``Window``)."""
        return values if window is None else values[window.take] + window.gap

    def _map(
        self,
        w: int,
        blocked: NDArray[np.bool_],
        parked: NDArray[np.bool_] | None,
        goal: Array,
        half: Array | None,
        graph: _GridGraph | None = None,
        weights: dict[str, Array] | None = None,
    ) -> Array:
        """World ``w``'s map to ``goal`` round the obstacles and, where the goal stays reachable, the parked discs,
        on ``graph``'s grid (default: the whole grid). ``weights`` keeps the edge weights of the world's layout
        for its other goals."""
        graph = graph or self._graph
        cost = self._edge_cost(w, goal)
        weights = {} if weights is None else weights

        def weight(key: str, cells: NDArray[np.bool_]) -> Array:
            if cost is not None:  # a goal's own edge costs: nothing to share
                return graph.edge_weights(cells, cost)
            if key not in weights:
                weights[key] = graph.edge_weights(cells)
            return weights[key]

        if parked is not None:
            try:
                return distance_map(graph.grid, parked, goal, graph, half, weight("parked", parked))
            except ValueError:  # the parked agents cover the area or enclose the goal: plan through them
                pass
        return distance_map(graph.grid, blocked, goal, graph, half, weight("blocked", blocked))

    def _edge_cost(self, w: int, goal: Array) -> Array | None:
        """The edges' weights of world ``w``'s map to ``goal`` (None: their lengths)."""
        return None

    def distance(self, pos: Array) -> Array:
        """Geodesic distance ``(*K, B, N)`` to its goal of every agent at positions ``(*K, B, N, dim)``."""
        return interpolate(self.maps, self.grid, pos)
