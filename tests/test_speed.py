"""A coarse guard on speed at scale: 4096 agents in one world must stay on the O(N log N) path.

The bound is 25x the step time measured on the 2-core machine (about 10 ms, benchmarks/README.md), so a
loaded machine does not trip it, while falling back to all-pairs distances (a 4096 x 4096 matrix, over a
second a step) or to a Python loop over agents does. The benchmark itself lives in benchmarks/.
"""

from __future__ import annotations

import importlib.util
import time
from pathlib import Path

import numpy as np

from swarm_env.sim import SwarmSim

_BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_speed.py"


def _bench_scenario(n: int):
    spec = importlib.util.spec_from_file_location("bench_speed", _BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.bench_scenario(n)


def test_4096_agents_one_world_step_and_observe_stay_fast():
    cfg = _bench_scenario(4096)
    sim = SwarmSim(cfg, 1)
    sim.reset([0])
    u = np.random.default_rng(0).uniform(-1, 1, (5, 1, 4096, 2))
    sim.step(u[0])
    sim.observe()
    times = []
    for t in range(1, 5):
        t0 = time.perf_counter()
        sim.step(u[t])
        obs = sim.observe()
        times.append(time.perf_counter() - t0)
    assert obs.shape == (1, 4096, sim.obs_dim) and np.all(np.isfinite(obs))
    assert np.median(times) < 0.25, f"a step of 4096 agents took {np.median(times) * 1e3:.0f} ms (median of 4)"


def test_target_verdict_uses_the_median_of_interleaved_rounds():
    spec = importlib.util.spec_from_file_location("bench_speed", _BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    # Rounds 4.0, 6.0, 9.0: the median 6.0 meets 5x even though one round (a burst of load) does not.
    line = bench._ratio_line("x", 5, "agent-steps/s", 3.0, [4.0, 9.0, 6.0])
    assert line.startswith("- x: 6.0x") and line.endswith(": met") and "4.0x, 9.0x, 6.0x" in line
    assert bench._ratio_line("x", 5, "agent-steps/s", 4.9, []).endswith("NOT met")
    # t = c N^1.5 exactly: the fitted exponent is 1.5
    assert abs(bench.growth_exponent([(n, 2.0 * n**1.5) for n in (256, 1024, 4096)]) - 1.5) < 1e-12
