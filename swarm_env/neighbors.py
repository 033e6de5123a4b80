"""Agent-agent proximity: pairs within a radius and the k nearest neighbours, for ``(B, N, dim)`` swarms.

Small swarms use a dense all-pairs distance matrix (fastest under a few dozen agents per world); large ones
use one KD-tree (``scipy.spatial.cKDTree``) over all worlds at once, each world shifted along x so that
no pair across worlds is within range, which keeps a step near O(N log N). The tree only proposes
candidates (within a slightly enlarged radius); the exact test ``dist <= radius`` is the dense path's own
formula on the original positions, and pairs come out in the dense path's order, so both paths give the
same pairs, distances and k nearest neighbours (tested), and forces summed over them agree bit for bit.

A :class:`Neighbors` is built once per set of positions and answers several queries (contacts, repulsion,
observations) from one distance matrix or one tree.

With the compiled kernels on (:mod:`swarm_env.jit`), the dense path loops over pairs without building the
matrix, and large swarms use cell lists instead of the tree: per world a grid of cells a little larger than
the radius, agents counting-sorted by cell, each agent's candidates from the 3^dim cells around its own, O(N)
per world. Both give the dense numpy path's result bit for bit, ties in index order included
(``tests/test_compiled_neighbors.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm_env import jit

#: The KD-tree path is used above this many agents per world, once the batch holds more than
#: ``KDTREE_MIN_POINTS`` agents in all (crossovers measured on a 2-core Xeon, benchmarks/).
KDTREE_THRESHOLD = 48
KDTREE_MIN_POINTS = 128

#: Above this many agents per world the numpy dense path selects the k nearest by a partition, not a full sort.
_PARTITION_MIN_N = 16

#: Relative enlargement of the tree's search radius; candidates are then filtered exactly.
_SLACK = 1e-9


def squared_norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sum of squares over the last axis ``(...)``, component by component (numpy is slow to reduce a tiny axis)."""
    s = v[..., 0] * v[..., 0]
    for k in range(1, v.shape[-1]):
        s = s + v[..., k] * v[..., k]
    return s


def norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean norm over the last axis ``(...)`` (equal to ``np.linalg.norm(v, axis=-1)`` bit for bit)."""
    return np.sqrt(squared_norm(v))


def take_rows(a: NDArray, idx: NDArray[np.intp]) -> NDArray:
    """``np.take_along_axis`` on the axis after idx's leading ones: ``a`` ``(*L, n, *T)`` and ``idx`` ``(*L, k)``
    give ``(*L, k, *T)``; one ``np.take`` over flattened rows, several times faster for small trailing axes."""
    lead, k = idx.shape[:-1], idx.shape[-1]
    rows, n, tail = math.prod(lead), a.shape[len(lead)], a.shape[len(lead) + 1 :]
    flat_idx = idx.reshape(rows, k) + (np.arange(rows) * n)[:, None]
    return np.take(a.reshape(rows * n, *tail), flat_idx.reshape(-1), axis=0).reshape(*lead, k, *tail)


# -- compiled dense path: the numpy code in Neighbors is the reference these kernels reproduce bit for bit ----
@jit.scalar  # inlined into the kernels: the pairs kernel runs 2-3 times faster than with a call per distance
def _distance(pos, b, i, j):  # pragma: no cover - compiled
    # The dense matrix's arithmetic: c_k = x_i[k] - x_j[k], s = c_0 c_0, then s = s + c_k c_k, sqrt(s).
    c = pos[b, i, 0] - pos[b, j, 0]
    s = c * c
    for a in range(1, pos.shape[2]):
        c = pos[b, i, a] - pos[b, j, a]
        s = s + c * c
    return np.sqrt(s)


@jit.scalar
def _pair_arrays(count, dim):  # pragma: no cover - compiled
    # A Pairs' arrays for ``count`` pairs: b, i, j, diff (count, dim), dist.
    idx = np.intp
    return np.empty(count, idx), np.empty(count, idx), np.empty(count, idx), np.empty((count, dim)), np.empty(count)


@jit.scalar
def _put_pair(out, p, pos, b, i, j, d):  # pragma: no cover - compiled
    ob, oi, oj, diff, dist = out
    ob[p], oi[p], oj[p], dist[p] = b, i, j, d
    for a in range(pos.shape[2]):
        diff[p, a] = pos[b, i, a] - pos[b, j, a]


@jit.kernel
def _pairs_kernel(pos, radius):  # pragma: no cover - compiled
    """Ordered pairs ``i != j`` with ``dist <= radius`` of ``pos`` ``(B, N, dim)``, in ``(b, i, j)`` order:
    ``b, i, j`` ``(P,)``, ``diff = x_i - x_j`` ``(P, dim)``, ``dist`` ``(P,)``; counted first, then filled."""
    B, N, dim = pos.shape
    count = 0
    for b in range(B):
        for i in range(N):
            for j in range(N):
                if j != i and _distance(pos, b, i, j) <= radius:
                    count += 1
    out = _pair_arrays(count, dim)
    p = 0
    for b in range(B):
        for i in range(N):
            for j in range(N):
                if j == i:
                    continue
                d = _distance(pos, b, i, j)
                if d <= radius:
                    _put_pair(out, p, pos, b, i, j, d)
                    p += 1
    return out


@jit.scalar
def _put_neighbour(idx, offsets, mask, pos, b, i, p, j):  # pragma: no cover - compiled
    # Agent j as agent i's p-th neighbour: its index, the offset x_j - x_i and the mask.
    idx[b, i, p] = j
    mask[b, i, p] = True
    for a in range(pos.shape[2]):
        offsets[b, i, p, a] = pos[b, j, a] - pos[b, i, a]


@jit.scalar  # inlined, as _distance
def _before(x, y):  # pragma: no cover - compiled
    # numpy's sort order: x strictly before y, NaN after every number.
    return x < y or (y != y and x == x)


@jit.kernel
def _k_nearest_kernel(pos, k, kk, radius):  # pragma: no cover - compiled
    """Each agent's ``kk`` nearest agents (the first ``kk`` of a stable sort of its distance row with ``inf`` on
    the diagonal, by insertion), masked by ``dist <= radius`` into ``idx`` ``(B, N, k)``, offsets ``x_j - x_i``
    ``(B, N, k, dim)`` and ``mask`` ``(B, N, k)``."""
    B, N, dim = pos.shape
    idx = np.zeros((B, N, k), np.intp)
    offsets = np.zeros((B, N, k, dim))
    mask = np.zeros((B, N, k), np.bool_)
    best_d = np.empty(kk)
    best_j = np.empty(kk, np.intp)
    for b in range(B):
        for i in range(N):
            m = 0
            for j in range(N):
                d = np.inf if j == i else _distance(pos, b, i, j)
                # Insert after every entry that d does not strictly precede: ties keep the lower index first.
                if m == kk and not _before(d, best_d[kk - 1]):
                    continue
                p = m if m < kk else kk - 1  # shift the farther ones up by one, dropping the last when full
                while p > 0 and _before(d, best_d[p - 1]):
                    best_d[p] = best_d[p - 1]
                    best_j[p] = best_j[p - 1]
                    p -= 1
                best_d[p] = d
                best_j[p] = j
                m = min(m + 1, kk)
            for p in range(kk):
                if best_d[p] <= radius:
                    _put_neighbour(idx, offsets, mask, pos, b, i, p, best_j[p])
    return idx, offsets, mask


# -- compiled large-swarm path: cell lists; the KD-tree code in Neighbors is its numpy counterpart -----------
#: Cells per world at most this many times the agents (larger cells beyond it: more candidates, same result).
_CELLS_PER_AGENT = 4


@jit.kernel
def _build_cells(pos, size, max_cells):  # pragma: no cover - compiled
    """Per world: a grid of cubic cells of side ``hs[b] >= size`` (or the smallest the cap allows, ``size`` 0) over
    the swarm's bounding box (lower corner
    ``lo`` ``(B, dim)``, ``dims`` cells per axis), its agents sorted by cell (``order`` ``(B, N)``) and each
    cell's first entry in ``order`` (``start`` ``(B, max_cells + 1)``): a counting sort, O(N) per world."""
    B, N, dim = pos.shape
    hs = np.empty(B)
    lo = np.empty((B, dim))
    dims = np.ones((B, dim), np.int64)
    start = np.zeros((B, max_cells + 1), np.int64)
    order = np.empty((B, N), np.int64)
    cell = np.empty(N, np.int64)
    high = np.empty(dim)
    for b in range(B):
        widest = 0.0
        for a in range(dim):
            lo[b, a], high[a] = pos[b, 0, a], pos[b, 0, a]
            for i in range(1, N):
                lo[b, a], high[a] = min(lo[b, a], pos[b, i, a]), max(high[a], pos[b, i, a])
            widest = max(widest, high[a] - lo[b, a])
        # size 0: no radius to match, so cells as small as the cap allows
        h = size if size > 0.0 else max(widest / max_cells ** (1.0 / dim), 1e-9)
        while True:
            total = 1.0  # a float: a tiny cell over a wide swarm would overflow an integer count
            for a in range(dim):
                span = (high[a] - lo[b, a]) / h + 1.0
                dims[b, a] = int(min(span, max_cells))
                total *= span
            if total <= max_cells:
                break
            h *= 1.25
        hs[b] = h
        for i in range(N):
            c = 0
            for a in range(dim):
                c = c * dims[b, a] + min(int((pos[b, i, a] - lo[b, a]) / h), dims[b, a] - 1)
            cell[i] = c
            start[b, c + 1] += 1
        for c in range(max_cells):
            start[b, c + 1] += start[b, c]
        fill = start[b, :max_cells].copy()
        for i in range(N):
            order[b, fill[cell[i]]] = i
            fill[cell[i]] += 1
    return hs, lo, dims, start, order


@jit.scalar
def _ring_ranges(own, dims, ring, full, prefix, out):  # pragma: no cover - compiled
    """The cells at Chebyshev distance ``ring`` from cell ``own`` (all within it if ``full``), clipped to the
    grid ``dims``, as runs of consecutive cell ids ``out[r] = (first, last)``: along the last axis a row's cells
    are consecutive, so one run is one contiguous stretch of the counting-sorted agents. Returns the count."""
    dim = own.shape[0]
    last = dim - 1
    n = 0
    for a in range(last):
        prefix[a] = -ring
    while True:
        base, inside, on_shell = 0, True, full or ring == 0
        for a in range(last):
            ca = own[a] + prefix[a]
            inside = inside and 0 <= ca < dims[a]
            on_shell = on_shell or prefix[a] == ring or prefix[a] == -ring
            base = (base + ca) * dims[a + 1]
        if inside:
            lo_c, hi_c = own[last] - ring, own[last] + ring
            if on_shell:  # the whole row
                lo_c, hi_c = max(lo_c, 0), min(hi_c, dims[last] - 1)
                if lo_c <= hi_c:
                    out[n, 0], out[n, 1] = base + lo_c, base + hi_c
                    n += 1
            else:  # inside the ring on every other axis: only the row's two ends
                if lo_c >= 0:
                    out[n, 0], out[n, 1] = base + lo_c, base + lo_c
                    n += 1
                if hi_c < dims[last]:
                    out[n, 0], out[n, 1] = base + hi_c, base + hi_c
                    n += 1
        a = last - 1
        while a >= 0 and prefix[a] == ring:
            prefix[a] = -ring
            a -= 1
        if a < 0:
            return n
        prefix[a] += 1


@jit.scalar
def _own_cell(pos, b, i, h, lo, dims, own):  # pragma: no cover - compiled
    for a in range(pos.shape[2]):
        own[a] = min(int((pos[b, i, a] - lo[b, a]) / h), dims[b, a] - 1)


@jit.scalar
def _candidates(pos, b, i, radius, hs, lo, dims, start, order, scratch, out_j, out_d):  # pragma: no cover - compiled
    # Agents j != i of world b within radius of agent i, unordered, into out_j/out_d; returns their count.
    # Cells are larger than the radius, so the 3^dim cells around agent i's own hold all of them.
    own, prefix, runs = scratch
    dim = pos.shape[2]
    _own_cell(pos, b, i, hs[b], lo, dims, own)
    # Squared distances above this are surely beyond the radius: the exact test is for the others only.
    far = radius * radius * (1.0 + 1e-9)
    n = 0
    for r in range(_ring_ranges(own, dims[b], 1, True, prefix, runs)):
        for e in range(start[b, runs[r, 0]], start[b, runs[r, 1] + 1]):
            j = order[b, e]
            x = pos[b, i, 0] - pos[b, j, 0]
            s = x * x
            for a in range(1, dim):
                x = pos[b, i, a] - pos[b, j, a]
                s = s + x * x
            # Branch-free: every candidate is written, the count moves on only for the near ones.
            out_j[n] = j
            out_d[n] = np.sqrt(s)  # _distance's arithmetic
            n += (j != i) & (s <= far)
    kept = 0
    for q in range(n):
        if out_d[q] <= radius:
            out_j[kept] = out_j[q]
            out_d[kept] = out_d[q]
            kept += 1
    return kept


@jit.kernel
def _cells_pairs_kernel(pos, radius, hs, lo, dims, start, order):  # pragma: no cover - compiled
    """:func:`_pairs_kernel`'s pairs, in its (b, i, j) order, from the cell lists of :func:`_build_cells`."""
    B, N, dim = pos.shape
    cand_j = np.empty(N, np.int64)
    cand_d = np.empty(N)
    scratch = (np.empty(dim, np.int64), np.empty(dim, np.int64), np.empty((2 * 3 ** (dim - 1), 2), np.int64))
    count = 0
    for b in range(B):
        for i in range(N):
            count += _candidates(pos, b, i, radius, hs, lo, dims, start, order, scratch, cand_j, cand_d)
    out = _pair_arrays(count, dim)
    p = 0
    for b in range(B):
        for i in range(N):
            n = _candidates(pos, b, i, radius, hs, lo, dims, start, order, scratch, cand_j, cand_d)
            for q in range(1, n):  # insertion sort by j: the dense path's order
                j, d, at = cand_j[q], cand_d[q], q
                while at > 0 and cand_j[at - 1] > j:
                    cand_j[at], cand_d[at] = cand_j[at - 1], cand_d[at - 1]
                    at -= 1
                cand_j[at], cand_d[at] = j, d
            for q in range(n):
                _put_pair(out, p, pos, b, i, cand_j[q], cand_d[q])
                p += 1
    return out


@jit.kernel
def _cells_k_nearest_kernel(pos, k, kk, radius, hs, lo, dims, start, order):  # pragma: no cover - compiled
    """:func:`_k_nearest_kernel`'s result from cell lists of any cell size: the agents within ``radius`` ordered
    by distance, then index (the dense path's stable order), of which the first ``kk``. Rings of cells around
    the agent's own are searched outwards until a ring is further than the radius or the kk-th nearest so far."""
    B, N, dim = pos.shape
    idx = np.zeros((B, N, k), np.intp)
    offsets = np.zeros((B, N, k, dim))
    mask = np.zeros((B, N, k), np.bool_)
    own = np.empty(dim, np.int64)
    prefix = np.empty(dim, np.int64)
    best_d = np.empty(kk)
    best_j = np.empty(kk, np.int64)
    for b in range(B):
        h = hs[b]
        rings = 0
        for a in range(dim):
            rings = max(rings, dims[b, a])
        runs = np.empty((2 * (2 * rings + 1) ** (dim - 1), 2), np.int64)
        for i in range(N):
            _own_cell(pos, b, i, h, lo, dims, own)
            m = 0
            for ring in range(rings):
                # Ring cells are at least (ring - 1) cells away from any point of the agent's own cell; the
                # margin covers an agent that rounding put in the cell beside its own.
                gap = (ring - 1) * h * (1.0 - 1e-9)
                if ring > 1 and (gap > radius or (m == kk and gap > best_d[kk - 1])):
                    break
                for r in range(_ring_ranges(own, dims[b], ring, False, prefix, runs)):
                    for e in range(start[b, runs[r, 0]], start[b, runs[r, 1] + 1]):
                        j = order[b, e]
                        if j == i:
                            continue
                        d = _distance(pos, b, i, j)
                        if not d <= radius or (m == kk and not _nearer(d, j, best_d[kk - 1], best_j[kk - 1])):
                            continue
                        p = m if m < kk else kk - 1  # insert at p: shift the farther ones up by one
                        while p > 0 and _nearer(d, j, best_d[p - 1], best_j[p - 1]):
                            best_d[p], best_j[p] = best_d[p - 1], best_j[p - 1]
                            p -= 1
                        best_d[p], best_j[p] = d, j
                        m = min(m + 1, kk)
            for p in range(m):
                _put_neighbour(idx, offsets, mask, pos, b, i, p, best_j[p])
    return idx, offsets, mask


@jit.scalar
def _nearer(d, j, d_other, j_other):  # pragma: no cover - compiled
    # The dense path's order: by distance, then by index.
    return d < d_other or (d == d_other and j < j_other)


@dataclass(frozen=True)
class Pairs:
    """Ordered pairs (i sees j) within a radius: world ``b``, agents ``i`` and ``j``, ``diff = x_i - x_j``
    ``(P, dim)`` and ``dist`` ``(P,)``, sorted by ``(b, i, j)``."""

    b: NDArray[np.intp]
    i: NDArray[np.intp]
    j: NDArray[np.intp]
    diff: NDArray[np.float64]
    dist: NDArray[np.float64]

    def within(self, radius: float) -> Pairs:
        """The pairs with ``dist <= radius`` (a subset of these, same order)."""
        keep = self.dist <= radius
        return Pairs(self.b[keep], self.i[keep], self.j[keep], self.diff[keep], self.dist[keep])


class Neighbors:
    """Proximity queries on positions ``pos`` ``(B, N, dim)``; build once per step, query many times.

    Args:
        pos: positions (not copied: do not modify them while this object is in use).
        use_tree: force the tree (True) or the dense path (False); None picks by ``KDTREE_THRESHOLD``.
        max_radius: the largest radius that will be asked for, so the tree is built once.
    """

    def __init__(self, pos: NDArray[np.float64], use_tree: bool | None = None, max_radius: float = 0.0) -> None:
        self.pos = pos
        self.B, self.N, self.dim = pos.shape
        if use_tree is None:
            use_tree = self.N > KDTREE_THRESHOLD and self.B * self.N > KDTREE_MIN_POINTS
        self.use_tree = bool(use_tree)
        self._dense: tuple[list[NDArray[np.float64]], NDArray[np.float64]] | None = None
        self._tree = None
        self._tree_radius = float(max_radius)
        self._cell_lists: dict[float, tuple[NDArray, ...]] = {}

    # -- dense path ------------------------------------------------------------------------------------
    def _dense_matrix(self) -> tuple[list[NDArray[np.float64]], NDArray[np.float64]]:
        """Per-axis differences ``x_i - x_j`` ``[(B, N, N)] * dim`` and distances ``(B, N, N)`` (inf on the
        diagonal)."""
        if self._dense is None:
            comps = [self.pos[:, :, None, k] - self.pos[:, None, :, k] for k in range(self.dim)]
            s = comps[0] * comps[0]
            for c in comps[1:]:
                s = s + c * c
            dist = np.sqrt(s)
            n = np.arange(self.N)
            dist[:, n, n] = np.inf
            self._dense = comps, dist
        return self._dense

    # -- tree path -------------------------------------------------------------------------------------
    def _shifted_tree(self, radius: float):
        """One tree over all worlds' points ``(B * N, dim)``, world b shifted by b times a stride along x
        larger than the span of the swarm plus twice ``radius``."""
        if self._tree is None or radius > self._tree_radius:
            from scipy.spatial import cKDTree

            radius = max(radius, self._tree_radius)

            flat = self.pos.reshape(-1, self.dim)
            if self.B > 1:
                lo, hi = flat[:, 0].min(), flat[:, 0].max()
                stride = (hi - lo) + 2.0 * radius + 1.0
                flat = flat.copy()
                flat[:, 0] += np.repeat(np.arange(self.B) * stride, self.N)
            self._flat = flat
            self._scale = max(1.0, float(np.abs(flat).max()))
            self._tree = cKDTree(flat, balanced_tree=False, compact_nodes=False)
            self._tree_radius = radius
        return self._tree

    def _search_radius(self, radius: float) -> float:
        # Large enough to cover the rounding of the tree's own distances on shifted coordinates.
        return radius + _SLACK * max(self._scale, radius)

    # -- compiled large-swarm path ---------------------------------------------------------------------
    def _cells(self, size: float) -> tuple[NDArray, ...] | None:
        """Cell lists of the positions with cells of side at least ``size`` (0: as small as the cap allows),
        built once per size, or None where the compiled path does not apply: jit off, the dense path chosen,
        or positions that are not finite."""
        if not (self.use_tree and jit.enabled()):
            return None
        if size not in self._cell_lists:
            pos = np.ascontiguousarray(self.pos, dtype=np.float64)
            if not np.isfinite(pos).all():
                return None
            self._cell_lists[size] = (pos, *_build_cells(pos, size, max(64, _CELLS_PER_AGENT * self.N)))
        return self._cell_lists[size]

    # -- queries ---------------------------------------------------------------------------------------
    def pairs_within(self, radius: float) -> Pairs:
        """All ordered pairs of distinct agents of the same world with ``dist <= radius``."""
        B, N, dim = self.B, self.N, self.dim
        if N == 1:
            empty = np.zeros(0, np.intp)
            return Pairs(empty, empty, empty, np.zeros((0, dim)), np.zeros(0))
        if not self.use_tree and jit.enabled():
            return Pairs(*_pairs_kernel(np.ascontiguousarray(self.pos, dtype=np.float64), float(radius)))
        # Cells a little larger than the radius: rounding cannot put two agents within it two cells apart.
        cells = self._cells(radius * (1.0 + 1e-6) + 1e-12)
        if cells is not None:
            return Pairs(*_cells_pairs_kernel(cells[0], float(radius), *cells[1:]))
        if not self.use_tree:
            comps, dist = self._dense_matrix()
            close = dist <= radius
            if radius == math.inf:  # the inf diagonal would pass: an agent is not its own neighbour
                n = np.arange(N)
                close[:, n, n] = False
            b, i, j = np.nonzero(close)
            diff = np.stack([c[b, i, j] for c in comps], axis=-1)
            return Pairs(b, i, j, diff, dist[b, i, j])
        tree = self._shifted_tree(radius)
        cand = tree.query_pairs(self._search_radius(radius), output_type="ndarray")
        gi = np.concatenate([cand[:, 0], cand[:, 1]]).astype(np.intp)
        gj = np.concatenate([cand[:, 1], cand[:, 0]]).astype(np.intp)
        order = np.argsort(gi * (B * N) + gj)  # keys are distinct: the dense path's (b, i, j) order
        gi, gj = gi[order], gj[order]
        flat = self.pos.reshape(-1, dim)
        diff = flat[gi] - flat[gj]
        dist = norm(diff)
        keep = dist <= radius
        gi, gj, diff, dist = gi[keep], gj[keep], diff[keep], dist[keep]
        return Pairs(gi // N, gi % N, gj % N, diff, dist)

    def k_nearest(self, k: int, radius: float) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_]]:
        """Indices ``(B, N, k)``, offsets ``x_j - x_i`` ``(B, N, k, dim)`` and a validity mask ``(B, N, k)`` of
        each agent's k nearest other agents within ``radius``, nearest first; missing ones have mask False,
        index 0 and a zero offset. Exactly equal distances come lower index first on the dense path; the tree's
        order among them is unspecified."""
        B, N, dim = self.B, self.N, self.dim
        if k == 0 or N == 1:
            return (np.zeros((B, N, k), np.intp), np.zeros((B, N, k, dim)), np.zeros((B, N, k), bool))
        kk = min(k, N - 1)
        if not self.use_tree and jit.enabled():
            return _k_nearest_kernel(np.ascontiguousarray(self.pos, dtype=np.float64), k, kk, float(radius))
        # Cells of a quarter of the radius: the ring search then looks at little more than the k nearest.
        cells = self._cells(radius / 4.0 if math.isfinite(radius) else 0.0)
        if cells is not None:
            return _cells_k_nearest_kernel(cells[0], k, kk, float(radius), *cells[1:])
        flat = self.pos.reshape(B * N, dim)
        axes = [np.ascontiguousarray(flat[:, a]) for a in range(dim)]  # (B * N,) each
        if not self.use_tree:
            _, dist = self._dense_matrix()
            # The first kk of a stable sort of the row (the inf diagonal sorts last): equal distances keep the
            # lower index first, a definite order that the compiled kernel reproduces.
            idx = None
            if kk < N - 1 and N > _PARTITION_MIN_N:
                # Faster on long rows: the agents within the kk-th smallest distance, in index order, when that
                # is exactly kk of them in every row (no tie at the boundary leaves a choice), sorted stably.
                close = dist <= np.partition(dist, kk - 1, axis=-1)[..., kk - 1 : kk]
                if np.count_nonzero(close) == B * N * kk:
                    idx = np.nonzero(close)[-1].reshape(B, N, kk)
                    idx = take_rows(idx, np.argsort(take_rows(dist, idx), axis=-1, kind="stable"))
            if idx is None:
                idx = np.argsort(dist, axis=-1, kind="stable")[..., :kk]
            d = take_rows(dist, idx)
            neighbour = idx + (np.arange(B) * N)[:, None, None]  # flat index of each neighbour
        else:
            tree = self._shifted_tree(radius)
            _, cand = tree.query(self._flat, k=kk + 1, distance_upper_bound=self._search_radius(radius))
            me = np.arange(B * N)[:, None]
            # Drop the agent itself wherever it is among the candidates (it comes first unless a duplicate
            # ties with it at 0); missing candidates (index B * N) sort last and stay masked.
            if np.all(cand[:, :1] == me):
                cand = cand[:, 1:]
            else:
                cand = take_rows(cand, np.argsort(cand == me, axis=-1, kind="stable")[:, :kk])
            valid = cand < B * N
            cand = np.where(valid, cand, me)
            d = np.where(valid, norm(np.stack([np.take(x, cand) - x[:, None] for x in axes], axis=-1)), np.inf)
            # The tree sorted by its own distances; ours can differ in the last bit, so re-sort if needed.
            if not np.all(d[:, 1:] >= d[:, :-1]):
                order = np.argsort(d, axis=-1, kind="stable")
                cand, d = take_rows(cand, order), take_rows(d, order)
            neighbour = cand.reshape(B, N, kk)
            idx = neighbour % N
            d = d.reshape(B, N, kk)
        seen = d <= radius
        idx_out = np.zeros((B, N, k), np.intp)
        offsets = np.zeros((B, N, k, dim))
        mask = np.zeros((B, N, k), bool)
        idx_out[..., :kk] = np.where(seen, idx, 0)
        for a, x in enumerate(axes):  # x_j - x_i axis by axis: numpy is slow on a tiny trailing axis
            offsets[..., :kk, a] = np.where(seen, np.take(x, neighbour) - x.reshape(B, N, 1), 0.0)
        mask[..., :kk] = seen
        return idx_out, offsets, mask


def pairs_within(pos: NDArray[np.float64], radius: float, use_tree: bool | None = None) -> Pairs:
    """All ordered pairs of distinct agents closer than ``radius`` in each world of ``pos`` ``(B, N, dim)``."""
    return Neighbors(pos, use_tree).pairs_within(radius)


def k_nearest(
    pos: NDArray[np.float64], k: int, radius: float, use_tree: bool | None = None
) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.bool_]]:
    """Each agent's k nearest other agents within ``radius`` (see :meth:`Neighbors.k_nearest`)."""
    return Neighbors(pos, use_tree).k_nearest(k, radius)
