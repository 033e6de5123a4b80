"""Obstacles as arrays, and their closest points, signed distances and outward normals.

Every obstacle array carries optional leading world dimensions ``W`` (``()`` for one shared layout,
``(B,)`` for B worlds with their own layouts). Query points are ``(*W, P, dim)``; results are per point
and per obstacle, ``(*W, P, M, ...)``, with obstacles ordered spheres, then boxes, then polygons.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env import jit

Array = NDArray[np.float64]

_TINY = 1e-12


@dataclass(frozen=True)
class Obstacles:
    """Static obstacles of one or many worlds.

    Attributes:
        sphere_center: ``(*W, Ms, dim)`` centres of circles (2-D) or spheres (3-D).
        sphere_radius: ``(*W, Ms)`` radii.
        box_center: ``(*W, Mb, dim)`` box centres.
        box_half: ``(*W, Mb, dim)`` half side lengths along the box's own axes.
        box_rot: ``(*W, Mb, dim, dim)`` rotation matrices whose columns are the box axes in world frame.
        poly_vertices: ``(*W, Mp, V, 2)`` convex polygons, vertices counter-clockwise (2-D only); pad a
            shorter polygon by repeating its last vertex.
    """

    sphere_center: Array
    sphere_radius: Array
    box_center: Array
    box_half: Array
    box_rot: Array
    poly_vertices: Array

    @property
    def dim(self) -> int:
        return int(self.sphere_center.shape[-1])

    @property
    def count(self) -> int:
        """Number of obstacles M per world."""
        return int(self.sphere_radius.shape[-1] + self.box_half.shape[-2] + self.poly_vertices.shape[-3])

    @staticmethod
    def empty(dim: int, world_shape: tuple[int, ...] = ()) -> Obstacles:
        """No obstacles in ``dim`` dimensions."""
        w = world_shape
        return Obstacles(
            np.zeros((*w, 0, dim)),
            np.zeros((*w, 0)),
            np.zeros((*w, 0, dim)),
            np.zeros((*w, 0, dim)),
            np.zeros((*w, 0, dim, dim)),
            np.zeros((*w, 0, 3, 2)),
        )

    def broadcast_to_worlds(self, n_worlds: int) -> Obstacles:
        """The same layout viewed as ``(n_worlds, ...)`` arrays (no copy)."""
        if self.sphere_radius.ndim != 1:
            raise ValueError(f"broadcast_to_worlds needs an unbatched layout, got {self.sphere_radius.shape}")
        return Obstacles(*(np.broadcast_to(a, (n_worlds, *a.shape)) for a in self._arrays()))

    def _arrays(self) -> tuple[Array, ...]:
        return (
            self.sphere_center,
            self.sphere_radius,
            self.box_center,
            self.box_half,
            self.box_rot,
            self.poly_vertices,
        )

    @staticmethod
    def stack(layouts: list[Obstacles]) -> Obstacles:
        """Stack unbatched layouts of equal obstacle counts into ``(B, ...)`` arrays."""
        return Obstacles(*(np.stack(arrs) for arrs in zip(*(lay._arrays() for lay in layouts), strict=True)))


def rotation_matrix(angle: float, dim: int) -> Array:
    """Rotation by ``angle`` radians in the x-y plane (about z in 3-D), ``(dim, dim)``."""
    c, s = np.cos(angle), np.sin(angle)
    rot = np.eye(dim)
    rot[:2, :2] = [[c, -s], [s, c]]
    return rot


# The kernels below work axis by axis on (*W, M, P) arrays (obstacles by points), since numpy is slow on
# tiny trailing axes; they return (*W, P, M, ...) views. The arithmetic is the plain vector formula's,
# operation for operation, so results are identical to it bit for bit.


def _norm(comps: list[Array]) -> Array:
    s = comps[0] * comps[0]
    for c in comps[1:]:
        s = s + c * c
    return np.sqrt(s)


def _sphere_closest(q: Array, center: Array, radius: Array) -> tuple[Array, Array]:
    r = radius[..., :, None]
    diff = [q[..., None, :, k] - center[..., :, None, k] for k in range(q.shape[-1])]
    dist = _norm(diff)
    far = dist > _TINY
    inv = np.maximum(dist, _TINY)
    # A point exactly at a centre: any direction is a closest direction; take +x.
    unit = [np.where(far, c / inv, 1.0 if k == 0 else 0.0) for k, c in enumerate(diff)]
    closest = np.stack([center[..., :, None, k] + u * r for k, u in enumerate(unit)], axis=-1)
    return closest.swapaxes(-2, -3), (dist - r).swapaxes(-1, -2)


def _box_closest(q: Array, center: Array, half: Array, rot: Array) -> tuple[Array, Array]:
    dim = q.shape[-1]
    diff = [q[..., None, :, k] - center[..., :, None, k] for k in range(dim)]
    # local coordinates: R^T (q - c)
    local = []
    for i in range(dim):
        acc = rot[..., :, None, 0, i] * diff[0]
        for j in range(1, dim):
            acc = acc + rot[..., :, None, j, i] * diff[j]
        local.append(acc)
    h = [half[..., :, None, i] for i in range(dim)]
    # np.clip's own formula min(max(x, -h), h), without its slower wrapper (half extents are positive)
    clamped = [np.minimum(np.maximum(x, -hi), hi) for x, hi in zip(local, h, strict=True)]
    outside_gap = _norm([x - c for x, c in zip(local, clamped, strict=True)])
    inside = outside_gap <= 0.0
    # Inside: the nearest face is the axis with the least depth h - |local| (the first one on a tie).
    depth = [hi - np.abs(x) for x, hi in zip(local, h, strict=True)]
    axis = np.zeros(depth[0].shape, np.intp)
    face = depth[0]
    for i in range(1, dim):
        better = depth[i] < face
        axis = np.where(better, i, axis)
        face = np.where(better, depth[i], face)
    local_cp = [
        np.where(inside, np.where(axis == i, np.where(x >= 0.0, hi, -hi), x), c)
        for i, (x, hi, c) in enumerate(zip(local, h, clamped, strict=True))
    ]
    out = []
    for i in range(dim):
        acc = rot[..., :, None, i, 0] * local_cp[0]
        for j in range(1, dim):
            acc = acc + rot[..., :, None, i, j] * local_cp[j]
        out.append(center[..., :, None, i] + acc)
    closest = np.stack(out, axis=-1)
    sd = np.where(inside, -face, outside_gap)
    return closest.swapaxes(-2, -3), sd.swapaxes(-1, -2)


def _polygon_closest(q: Array, verts: Array) -> tuple[Array, Array]:
    a = verts[..., None, :, :, :]  # (*W, 1, Mp, V, 2)
    b = np.roll(verts, -1, axis=-2)[..., None, :, :, :]
    p = q[..., :, None, None, :]  # (*W, P, 1, 1, 2)
    ab = b - a
    len2 = np.sum(ab * ab, axis=-1)
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(len2, _TINY), 0.0, 1.0)
    cand = a + t[..., None] * ab  # (*W, P, Mp, V, 2)
    d2 = np.sum((p - cand) ** 2, axis=-1)
    k = np.argmin(d2, axis=-1)
    closest = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    dist = np.sqrt(np.take_along_axis(d2, k[..., None], axis=-1)[..., 0])
    cross = ab[..., 0] * (p - a)[..., 1] - ab[..., 1] * (p - a)[..., 0]
    inside = np.all(cross >= 0.0, axis=-1)
    return closest, np.where(inside, -dist, dist)


def _shared_layout(q: Array, obstacles: Obstacles) -> Obstacles | None:
    """The one layout behind ``obstacles`` when it is broadcast over the worlds of ``q`` (zero strides), else None."""
    arrays = obstacles._arrays()
    nw = arrays[1].ndim - 1
    if nw == 0 or q.shape[:-2] != arrays[1].shape[:-1]:
        return None
    if not all(all(st == 0 for st in a.strides[:nw]) for a in arrays):
        return None
    return Obstacles(*(a[(0,) * nw] for a in arrays))


def closest_point(q: Array, obstacles: Obstacles) -> tuple[Array, Array]:
    """Closest boundary point ``(*W, P, M, dim)`` and signed distance ``(*W, P, M)`` (negative inside)."""
    return jit.dispatch(_closest_point_compiled, _closest_point, np.asarray(q), obstacles)


def _closest_point(q: Array, obstacles: Obstacles) -> tuple[Array, Array]:
    shared = _shared_layout(q, obstacles)
    if shared is not None:  # one layout for all worlds: all points in one call, long inner loops
        closest, sd = _closest_point(q.reshape(-1, q.shape[-1]), shared)
        return closest.reshape(*q.shape[:-1], *closest.shape[-2:]), sd.reshape(*q.shape[:-1], sd.shape[-1])
    parts = [
        _sphere_closest(q, obstacles.sphere_center, obstacles.sphere_radius),
        _box_closest(q, obstacles.box_center, obstacles.box_half, obstacles.box_rot),
    ]
    if obstacles.poly_vertices.shape[-3] > 0:
        if q.shape[-1] != 2:
            raise ValueError(f"polygon obstacles are 2-D only, got points of dim {q.shape[-1]}")
        parts.append(_polygon_closest(q, obstacles.poly_vertices))
    closest = np.concatenate([c for c, _ in parts], axis=-2)
    sd = np.concatenate([s for _, s in parts], axis=-1)
    return closest, sd


def signed_distance(q: Array, obstacles: Obstacles) -> Array:
    """Signed distance ``(*W, P, M)`` from each point to each obstacle; negative inside."""
    return closest_point(q, obstacles)[1]


def free_distance(
    origin: Array, direction: Array, limit: Array | float, obstacles: Obstacles, clearance: float, steps: int
) -> Array:
    """Free distance ``(*W, P)`` (m, at most ``limit``) from ``origin`` along the unit ``direction`` (both
    ``(*W, P, dim)``) before coming within ``clearance`` of an obstacle: ``steps`` of sphere tracing on the
    signed distance, each a safe step; 0 where the origin is already that close."""
    origin, direction = np.asarray(origin, float), np.asarray(direction, float)
    limit = np.broadcast_to(np.asarray(limit, float), origin.shape[:-1])
    if obstacles.count == 0:
        return limit.copy()
    return jit.dispatch(_free_distance_compiled, _free_distance, origin, direction, limit, obstacles,
                        float(clearance), int(steps))  # fmt: skip


def _free_distance(
    origin: Array, direction: Array, limit: Array, obstacles: Obstacles, clearance: float, steps: int
) -> Array:
    t = np.zeros(origin.shape[:-1])
    for _ in range(steps):
        gap = closest_point(origin + t[..., None] * direction, obstacles)[1].min(axis=-1) - clearance
        moved = np.minimum(t + np.maximum(gap, 0.0), limit)
        if np.array_equal(moved, t):  # every trace has stopped: at a wall or at its limit
            break
        t = moved
    return t


def outward_normal(q: Array, closest: Array, sd: Array) -> Array:
    """Unit outward normal ``(*W, P, M, dim)`` at the closest points, the gradient of the signed distance."""
    diff = [q[..., :, None, k] - closest[..., k] for k in range(q.shape[-1])]
    norm = _norm(diff)
    sign = np.where(sd < 0.0, -1.0, 1.0)
    ok = norm > _TINY
    inv = np.maximum(norm, _TINY)
    return np.stack([np.where(ok, sign * c / inv, 0.0) for c in diff], axis=-1)


# -- the compiled kernel -------------------------------------------------------------------------------
# The numpy kernels above are its reference: the same operations in the same order per point and obstacle,
# so both paths agree bit for bit (tests/test_compiled.py).


def _kernel_layout(q: Array, obstacles: Obstacles) -> tuple[tuple[int, ...], list[Array], Array] | None:
    """The kernels' view of points ``q`` ``(*W, P, dim)`` and their layout: the leading world shape (``(1,)`` for
    one layout shared by every point), the obstacle arrays with that one world axis, and the points
    ``(lead, P, dim)``; None where the kernels do not apply (world dimensions that neither match nor broadcast
    from one layout, polygons outside 2-D, a dimension they are not built for)."""
    dim = q.shape[-1]
    if q.ndim < 2 or obstacles.dim != dim or dim not in _CLOSEST_KERNELS:
        return None
    if obstacles.poly_vertices.shape[-3] and dim != 2:
        return None
    arrays = obstacles._arrays()
    shared = _shared_layout(q, obstacles)
    if shared is not None:
        arrays = shared._arrays()
    world = q.shape[:-2]
    nw = arrays[1].ndim - 1
    if nw == 0:  # one layout for every point
        lead, per = (1,), [np.ascontiguousarray(a, dtype=np.float64)[None] for a in arrays]
        pts = q.reshape(1, -1, dim)
    elif world == arrays[1].shape[:-1]:
        flat = int(np.prod(world))
        per = [np.ascontiguousarray(a, dtype=np.float64).reshape(flat, *a.shape[nw:]) for a in arrays]
        lead, pts = (flat,), q.reshape(flat, -1, dim)
    else:
        return None
    return lead, per, np.ascontiguousarray(pts, dtype=np.float64)


def _closest_point_compiled(q: Array, obstacles: Obstacles) -> tuple[Array, Array] | None:
    """:func:`closest_point` by the compiled kernel, or None where it does not apply (``_kernel_layout``)."""
    layout = _kernel_layout(q, obstacles)
    if layout is None:
        return None
    lead, per, pts = layout
    m, dim = obstacles.count, q.shape[-1]
    closest = np.empty((*lead, pts.shape[1], m, dim))
    sd = np.empty((*lead, pts.shape[1], m))
    _closest_kernel(pts, *per, closest, sd)
    return closest.reshape(*q.shape[:-1], m, dim), sd.reshape(*q.shape[:-1], m)


def _free_distance_compiled(
    origin: Array, direction: Array, limit: Array, obstacles: Obstacles, clearance: float, steps: int
) -> Array | None:
    """:func:`free_distance` by the compiled kernel (each trace stops on its own: a stopped trace stays where
    it is, so the result is the reference's), or None where it does not apply."""
    layout = _kernel_layout(origin, obstacles)
    if layout is None:
        return None
    lead, per, pts = layout
    dirs = np.ascontiguousarray(direction, dtype=np.float64).reshape(pts.shape)
    lim = np.ascontiguousarray(limit, dtype=np.float64).reshape(pts.shape[:-1])
    t = np.empty(pts.shape[:-1])
    _trace_kernel(pts, dirs, lim, *per, clearance, steps, t)
    return t.reshape(origin.shape[:-1])


def _point_kernel_for(d: int):
    """The signed distance of one point to every obstacle and the closest points on them, for dimension ``d``:
    the body both compiled kernels share."""

    @jit.kernel
    def point(pt, wo, sc, sr, bc, bh, brot, pv, closest, sd, scratch):  # pragma: no cover - compiled
        # pt (d,) one point; obstacle arrays (Wo, ...) read at world wo; closest (M, d), sd (M,) its rows;
        # scratch (4, d).
        diff, local, clamped, local_cp = scratch[0], scratch[1], scratch[2], scratch[3]
        ms, mb, mp, nv = sr.shape[1], bh.shape[1], pv.shape[1], pv.shape[2]
        for m in range(ms):
            s = 0.0
            for k in range(d):
                diff[k] = pt[k] - sc[wo, m, k]
                s = s + diff[k] * diff[k]  # 0.0 + x is x: the reference's c0*c0 + c1*c1 ...
            dist = np.sqrt(s)
            far = dist > _TINY
            inv = max(dist, _TINY)
            r = sr[wo, m]
            for k in range(d):
                unit = diff[k] / inv if far else (1.0 if k == 0 else 0.0)
                closest[m, k] = sc[wo, m, k] + unit * r
            sd[m] = dist - r
        for mm in range(mb):
            m = ms + mm
            for k in range(d):
                diff[k] = pt[k] - bc[wo, mm, k]
            for i in range(d):
                acc = brot[wo, mm, 0, i] * diff[0]
                for j in range(1, d):
                    acc = acc + brot[wo, mm, j, i] * diff[j]
                local[i] = acc
            s = 0.0
            for i in range(d):
                h = bh[wo, mm, i]
                clamped[i] = min(max(local[i], -h), h)
                g = local[i] - clamped[i]
                s = s + g * g
            gap = np.sqrt(s)
            inside = gap <= 0.0
            axis = 0
            face = bh[wo, mm, 0] - abs(local[0])
            for i in range(1, d):
                depth = bh[wo, mm, i] - abs(local[i])
                if depth < face:
                    axis, face = i, depth
            for i in range(d):
                h = bh[wo, mm, i]
                if not inside:
                    local_cp[i] = clamped[i]
                elif i == axis:
                    local_cp[i] = h if local[i] >= 0.0 else -h
                else:
                    local_cp[i] = local[i]
            for i in range(d):
                acc = brot[wo, mm, i, 0] * local_cp[0]
                for j in range(1, d):
                    acc = acc + brot[wo, mm, i, j] * local_cp[j]
                closest[m, i] = bc[wo, mm, i] + acc
            sd[m] = -face if inside else gap
        for mm in range(mp):
            m = ms + mb + mm
            x, y = pt[0], pt[1]
            best, bx, by = np.inf, 0.0, 0.0
            inside = True
            for v in range(nv):
                ax, ay = pv[wo, mm, v, 0], pv[wo, mm, v, 1]
                nxt = v + 1 if v + 1 < nv else 0
                abx, aby = pv[wo, mm, nxt, 0] - ax, pv[wo, mm, nxt, 1] - ay
                len2 = abx * abx + aby * aby
                pax, pay = x - ax, y - ay
                t = min(max((pax * abx + pay * aby) / max(len2, _TINY), 0.0), 1.0)
                cx, cy = ax + t * abx, ay + t * aby
                ex, ey = x - cx, y - cy
                d2 = ex * ex + ey * ey
                if d2 < best:
                    best, bx, by = d2, cx, cy
                if abx * pay - aby * pax < 0.0:
                    inside = False
            closest[m, 0] = bx
            closest[m, 1] = by
            dist = np.sqrt(best)
            sd[m] = -dist if inside else dist

    return point


_POINT_KERNELS = jit.per_dim(_point_kernel_for)


def _closest_kernel_for(d: int):
    """The closest-point kernel for points of dimension ``d`` (see :func:`swarm_env.jit.per_dim`)."""
    point = _POINT_KERNELS[d]

    @jit.kernel
    def kernel(q, sc, sr, bc, bh, brot, pv, closest, sd):  # pragma: no cover - compiled
        # q (W, P, d); obstacle arrays (Wo, ...) with Wo = W, or 1 for one layout shared by all W.
        W, P = q.shape[0], q.shape[1]
        scratch = np.empty((4, d))
        for w in range(W):
            wo = w if sr.shape[0] > 1 else 0
            for p in range(P):
                point(q[w, p], wo, sc, sr, bc, bh, brot, pv, closest[w, p], sd[w, p], scratch)

    return kernel


def _trace_kernel_for(d: int):
    """The sphere-tracing kernel of :func:`free_distance` for dimension ``d``."""
    point = _POINT_KERNELS[d]

    @jit.kernel
    def kernel(origin, direction, limit, sc, sr, bc, bh, brot, pv, clearance, steps, t_out):  # pragma: no cover
        # origin, direction (W, P, d); limit, t_out (W, P); obstacles as in the closest-point kernel.
        W, P = origin.shape[0], origin.shape[1]
        m = sr.shape[1] + bh.shape[1] + pv.shape[1]
        x, closest, sd, scratch = np.empty(d), np.empty((m, d)), np.empty(m), np.empty((4, d))
        for w in range(W):
            wo = w if sr.shape[0] > 1 else 0
            for p in range(P):
                t = 0.0
                for _ in range(steps):
                    for k in range(d):
                        x[k] = origin[w, p, k] + t * direction[w, p, k]
                    point(x, wo, sc, sr, bc, bh, brot, pv, closest, sd, scratch)
                    nearest = sd[0]
                    for j in range(1, m):
                        nearest = min(nearest, sd[j])
                    moved = min(t + max(nearest - clearance, 0.0), limit[w, p])
                    if moved == t:  # stopped, at a wall or at its limit: it would stay there
                        break
                    t = moved
                t_out[w, p] = t

    return kernel


_CLOSEST_KERNELS = jit.per_dim(_closest_kernel_for)


def _closest_kernel(q: Array, *arrays: Array) -> None:
    """Closest points and signed distances into the last two of ``arrays``, by the kernel for q's dimension."""
    _CLOSEST_KERNELS[q.shape[-1]](q, *arrays)


_TRACE_KERNELS = jit.per_dim(_trace_kernel_for)


def _trace_kernel(origin: Array, *args: Any) -> None:
    """Sphere tracing into the last of ``args``, by the kernel for the origins' dimension."""
    _TRACE_KERNELS[origin.shape[-1]](origin, *args)
