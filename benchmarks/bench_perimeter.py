"""Micro-benchmark: edge-mode goals (``swarm_env.perimeter.free_edge_points``) against the per-agent search.

One world, a 20 m x 20 m target area, N agents on its boundary, half of them parked. The library checks
each world's shared candidate points once (O(N^2)); the peer, measured in the same run, checks every
agent's candidates against every parked agent (O(N^3), the form the library had before). Prints the median
time per call over ``--repeat`` calls and the ratio, and checks that both give the same points.

    python benchmarks/bench_perimeter.py [--agents 50 200] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from swarm_env.perimeter import arc, free_edge_points, perimeter_coordinate, perimeter_point, snap_to_boundary


def per_agent_search(closest, center, half, parked, gap):
    """Every agent's candidates (its own point, one gap either side of each parked agent) against every
    parked agent: ``(B, N, 2N + 1, N)`` distances."""
    B, N = parked.shape
    hx, hy = half[..., 0], half[..., 1]
    per = 4 * (hx + hy)
    s = perimeter_coordinate(snap_to_boundary(closest - center, hx, hy), hx, hy)
    around = np.concatenate([s - gap, s + gap], axis=-1)[:, None, :]
    cand = np.mod(np.concatenate([s[..., None], np.broadcast_to(around, (B, N, 2 * N))], axis=-1), per[..., None])
    apart = arc(cand[..., None], s[:, None, None, :], per[..., None, None])
    free = np.all((apart >= gap - 1e-9) | ~parked[:, None, None, :], axis=-1)
    free[..., 1:] &= np.concatenate([parked, parked], axis=-1)[:, None, :]
    cost = np.where(free, arc(cand, s[..., None], per[..., None]), np.inf)
    best = np.take_along_axis(cand, np.argmin(cost, axis=-1)[..., None], axis=-1)[..., 0]
    best = np.where(np.isfinite(cost.min(axis=-1)), best, s)
    return np.where((~parked)[..., None], center + perimeter_point(best, hx, hy), closest)


def median_time(fn, args: tuple, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", type=int, nargs="+", default=[50, 200])
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    rng = np.random.default_rng(0)
    center, half = np.full((1, 1, 2), 15.0), np.full((1, 1, 2), 10.0)
    print("| agents | library, s | per-agent search, s | ratio |")
    print("| --- | --- | --- | --- |")
    for n in args.agents:
        closest = center + rng.uniform(-10.0, 10.0, (1, n, 2))
        parked = rng.random((1, n)) < 0.5
        world = (closest, center, half, parked, 0.5)
        np.testing.assert_allclose(free_edge_points(*world), per_agent_search(*world))
        t_lib = median_time(free_edge_points, world, args.repeat)
        t_peer = median_time(per_agent_search, world, args.repeat)
        print(f"| {n} | {t_lib:.4f} | {t_peer:.4f} | {t_peer / t_lib:.0f}x |")


if __name__ == "__main__":
    main()
