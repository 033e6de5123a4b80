"""Batched evaluation of a residual policy against the zero residual on held-out layout seeds.

Every episode is one world of one ``SwarmSim``; all episodes of an evaluation run together, and the
policy acts on all agents of all worlds at once. Layout seeds below ``TRAIN_SEED_LOW`` (2**32) are never
drawn in training (``training.vec_env``), so the seeds used here are held out by construction.

Per episode: ``success`` (every agent arrived before the horizon), ``arrived`` (fraction of agents),
``collisions`` (new agent-obstacle contacts plus new agent-agent contacts, counted per agent),
``path_length`` (mean over agents of the distance travelled, m), ``time`` (steps until the last
arrival, the horizon when not all arrived).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.metrics import mean_ci, wilson_interval
from swarm_env.config import ScenarioConfig
from swarm_env.sim import LayoutSampler, SwarmSim
from training.vec_env import TRAIN_SEED_LOW

#: A batched residual: observations ``(M, obs_dim)`` float32 -> residuals ``(M, dim)``.
BatchAct = Callable[[NDArray[np.float32]], NDArray[np.float64]]


def rollout(
    config: ScenarioConfig, seeds: Sequence[int], act: BatchAct | None, sampler: LayoutSampler | None = None
) -> dict[str, NDArray[np.float64]]:
    """Run one episode per seed (``act=None``: zero residual; a ``baselines.policies.SimPolicy`` acts on
    the simulator itself); per-episode metric arrays ``(E,)``."""
    seeds = [int(s) for s in seeds]
    if any(not 0 <= s < TRAIN_SEED_LOW for s in seeds):
        raise ValueError(f"evaluation seeds must lie in [0, {TRAIN_SEED_LOW}) to be held out from training")
    sim = SwarmSim(config, len(seeds), sampler=sampler)
    sim.reset(seeds)
    return run_episodes(sim, act)


def run_episodes(
    sim: SwarmSim, act: BatchAct | None, on_step: Callable[[SwarmSim], None] | None = None
) -> dict[str, NDArray[np.float64]]:
    """Step every world of ``sim`` from its current state to the horizon (or until all arrive) by ``act``
    (as ``rollout``'s), calling ``on_step(sim)`` after each step; per-episode metric arrays ``(B,)``."""
    config, E = sim.config, sim.B
    on_sim = hasattr(act, "act_sim")
    if on_sim:
        act.reset_sim(sim)
    collisions = np.zeros(E)
    path = np.zeros((E, sim.N))
    last_arrival = np.full(E, config.horizon)
    done = np.zeros(E, bool)
    for step in range(config.horizon):
        if act is None:
            u = np.zeros((E, sim.N, sim.dim))
        elif on_sim:
            u = np.asarray(act.act_sim(sim), float)
            if u.shape != (E, sim.N, sim.dim) or not np.all(np.isfinite(u)):
                raise ValueError(
                    f"policy returned actions of shape {u.shape} (expected {(E, sim.N, sim.dim)}) or non-finite values"
                )
            u = np.clip(u, -config.u_max, config.u_max)
        else:
            obs = sim.observe().reshape(E * sim.N, -1)
            u = np.clip(np.asarray(act(obs), float).reshape(E, sim.N, sim.dim), -config.u_max, config.u_max)
        before = sim.pos.copy()
        res = sim.step(u)
        live = ~done
        collisions += np.where(live, res.collisions_obstacle.sum(axis=1) + res.collisions_agent.sum(axis=1), 0)
        path += np.where(live[:, None], np.linalg.norm(sim.pos - before, axis=-1), 0.0)
        finished = live & np.all(sim.arrived, axis=1)
        last_arrival[finished] = step + 1
        done |= finished
        if on_step is not None:
            on_step(sim)
        if done.all():
            break
    return {
        "success": np.all(sim.arrived, axis=1).astype(float),
        "arrived": sim.arrived.mean(axis=1),
        "collisions": collisions,
        "path_length": path.mean(axis=1),
        "time": last_arrival.astype(float),
    }


def summarize(metrics: dict[str, NDArray[np.float64]]) -> dict[str, Any]:
    """Aggregate per-episode metrics: success rate with its Wilson interval, means with 95% intervals;
    path length and time over successful episodes only."""
    n = len(metrics["success"])
    k = float(metrics["success"].sum())
    ok = metrics["success"] > 0
    out: dict[str, Any] = {
        "episodes": n,
        "success_rate": k / n if n else math.nan,
        "success_ci": wilson_interval(int(k), n)[1:],
        "arrived_rate": float(metrics["arrived"].mean()) if n else math.nan,
        "collisions_total": float(metrics["collisions"].sum()),
        "collisions_per_episode": mean_ci(metrics["collisions"]),
        "path_length_success": mean_ci(metrics["path_length"][ok]),
        "time_success": mean_ci(metrics["time"][ok]),
    }
    return out


def compare(
    config: ScenarioConfig, seeds: Sequence[int], act: BatchAct, sampler: LayoutSampler | None = None
) -> dict[str, Any]:
    """The learned residual and the zero residual of the same field on the same seeds, side by side.

    Also reports paired path lengths: on seeds where both succeed, the learned path over the zero one.
    """
    learned = rollout(config, seeds, act, sampler)
    zero = rollout(config, seeds, None, sampler)
    both = (learned["success"] > 0) & (zero["success"] > 0)
    ratio = learned["path_length"][both] / np.maximum(zero["path_length"][both], 1e-12)
    return {
        "seeds": [int(seeds[0]), int(seeds[-1])] if len(seeds) else [],
        "learned": summarize(learned),
        "zero": summarize(zero),
        "success_gain_points": 100.0 * (learned["success"].mean() - zero["success"].mean()) if len(seeds) else 0.0,
        "paired_path_ratio": mean_ci(ratio) if ratio.size else (math.nan, math.nan, math.nan),
        "paired_episodes": int(both.sum()),
    }
