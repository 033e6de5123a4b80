"""Positions along the perimeter of a 2-D box (a target area's edges): arc length, the point at an arc length,
and seed 000 case B's goal that slides along the edge to the nearest point free of parked robots."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def snap_to_boundary(local: Array, hx: Array, hy: Array) -> Array:
    """Points ``(B, N, 2)`` relative to a box centre moved onto its boundary: points inside go to the nearest
    edge (points on or outside it are the closest points already)."""
    x, y = local[..., 0], local[..., 1]
    inside = (np.abs(x) < hx) & (np.abs(y) < hy)
    to_x = hx - np.abs(x) <= hy - np.abs(y)
    snapped_x = np.where(inside & to_x, np.where(x < 0, -hx, hx), x)
    snapped_y = np.where(inside & ~to_x, np.where(y < 0, -hy, hy), y)
    return np.stack([snapped_x, snapped_y], axis=-1)


def perimeter_coordinate(local: Array, hx: Array, hy: Array) -> Array:
    """Arc length ``(B, N)`` of boundary points ``local`` (relative to the box centre, ``(B, N, 2)``) counter-
    clockwise from the bottom-left corner of a box of half extents ``hx``, ``hy`` ``(B, 1)``."""
    x, y = local[..., 0], local[..., 1]
    eps = 1e-9
    return np.where(
        y <= -hy + eps,
        x + hx,
        np.where(
            x >= hx - eps, 2 * hx + y + hy, np.where(y >= hy - eps, 2 * hx + 2 * hy + hx - x, 4 * hx + 2 * hy + hy - y)
        ),
    )


def perimeter_point(s: Array, hx: Array, hy: Array) -> Array:
    """The boundary point ``(B, N, 2)`` (relative to the centre) at arc length ``s`` ``(B, N)``."""
    bottom = np.stack([s - hx, -hy + 0 * s], axis=-1)
    right = np.stack([hx + 0 * s, s - 2 * hx - hy], axis=-1)
    top = np.stack([3 * hx + 2 * hy - s, hy + 0 * s], axis=-1)
    left = np.stack([-hx + 0 * s, 4 * hx + 3 * hy - s], axis=-1)
    edge = np.where(s < 2 * hx, 0, np.where(s < 2 * hx + 2 * hy, 1, np.where(s < 4 * hx + 2 * hy, 2, 3)))[..., None]
    return np.where(edge == 0, bottom, np.where(edge == 1, right, np.where(edge == 2, top, left)))


def arc(a: Array, b: Array, perimeter: Array) -> Array:
    """Distance along a closed perimeter between arc lengths ``a`` and ``b`` (broadcast)."""
    d = np.mod(a - b, perimeter)
    return np.minimum(d, perimeter - d)


def free_edge_points(closest: Array, center: Array, half: Array, parked: NDArray[np.bool_], gap: float) -> Array:
    """Each live agent's closest boundary point ``closest`` ``(B, N, 2)`` of the box ``center``, ``half``
    ``(B, 1, 2)``, moved along the perimeter to the nearest point at least ``gap`` (arc length) from every
    ``parked`` agent ``(B, N)``, so a robot whose point is taken slides along the edge instead of waiting behind."""
    B, N = parked.shape
    hx, hy = half[..., 0], half[..., 1]  # (B, 1)
    perimeter = 4 * (hx + hy)
    s = perimeter_coordinate(snap_to_boundary(closest - center, hx, hy), hx, hy)  # (B, N)
    # Candidates: the agent's own point and the points one gap either side of every parked agent. Whether a
    # point is free (at least ``gap`` from every parked agent; agents still moving do not count) does not
    # depend on who asks, so the shared candidates are checked once per world: O(N^2), not O(N^3).
    shared = np.mod(np.concatenate([s - gap, s + gap], axis=-1), perimeter)  # (B, 2N)
    own = np.mod(s, perimeter)  # (B, N)
    blocked = ~parked[:, None, :]

    def is_free(points: Array) -> NDArray[np.bool_]:
        """(B, P) arc lengths -> (B, P): no parked agent within ``gap``."""
        apart = arc(points[..., None], s[:, None, :], perimeter[..., None])
        return np.all((apart >= gap - 1e-9) | blocked, axis=-1)

    shared_free = is_free(shared) & np.concatenate([parked, parked], axis=-1)
    cand = np.concatenate([own[..., None], np.broadcast_to(shared[:, None, :], (B, N, 2 * N))], axis=-1)
    free = np.concatenate([is_free(own)[..., None], np.broadcast_to(shared_free[:, None, :], (B, N, 2 * N))], axis=-1)
    cost = np.where(free, arc(cand, s[..., None], perimeter[..., None]), np.inf)
    best = np.take_along_axis(cand, np.argmin(cost, axis=-1)[..., None], axis=-1)[..., 0]
    best = np.where(np.isfinite(cost.min(axis=-1)), best, s)
    moved = center + perimeter_point(best, hx, hy)
    return np.where((~parked)[..., None], moved, closest)
