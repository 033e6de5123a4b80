"""Whether a policy's failures on a suite row can still be recovered: the shortest-path teacher started where they end.

``python -m training.rescue --row trap_l --policy LABEL=PATH --out DIR`` runs the policy on the row's held-out
seeds (``training.suite_rows``), keeps the episodes it fails and where its agent stands at the horizon, and
hands each of those worlds, from that position at rest, to the teacher (``training.shortest_path``, which
knows the map) for another horizon. ``rescue.md`` and ``rescue.json`` give the policy's failures, how many of
them stand still at the end (moved less than ``STILL`` m over the last ``STILL_STEPS`` steps), where they end
(the distance to the goal; whether the field's force there exceeds ``u_max`` along an axis), how many the
teacher frees from there and, for scale, the teacher's own success from the starts of the same seeds (Wilson
95 % intervals). A failure the teacher cannot free either ends in a state no residual the teacher knows
leaves, as the pocket of an L against an attraction above ``u_max``; one it frees was the policy's mistake.
Rows of one agent only.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.sim import SwarmSim
from training.evaluation import run_episodes
from training.row_probe import probe_parser, run_probe
from training.shortest_path import ShortestPathFollower
from training.suite import EPISODES, as_sim_policy
from training.suite_report import count_cell, count_rate
from training.suite_rows import row_named

#: An agent that moved less than ``STILL`` m over its last ``STILL_STEPS`` steps stands still.
STILL = 0.1
STILL_STEPS = 50


def _run(sim: SwarmSim, policy: Any) -> tuple[np.ndarray, np.ndarray]:
    """Step ``sim`` by ``policy`` (``training.evaluation.run_episodes``); positions ``(T + 1, B, N, dim)`` and
    whether every agent of a world arrived ``(B,)``."""
    path = [sim.pos.copy()]
    ep = run_episodes(sim, policy, on_step=lambda s: path.append(s.pos.copy()))
    return np.asarray(path), ep["success"] > 0


def rescue(row_name: str, policy: Any, episodes: int = EPISODES, skip: int = 0) -> dict[str, Any]:
    """The policy's failures on ``row_name``'s seeds and the teacher's runs from where they end (module doc)."""
    row = row_named(row_name)
    cfg, sampler = row.build()
    if cfg.n_agents != 1:
        raise ValueError(f"row {row_name!r} has {cfg.n_agents} agents; the rescue probes rows of one agent")
    seeds = row.seeds(episodes, skip)
    sim = SwarmSim(cfg, len(seeds), sampler=sampler)
    sim.reset(seeds)
    path, success = _run(sim, as_sim_policy(policy))
    failed = np.flatnonzero(~success)
    tail = path[-min(STILL_STEPS, len(path) - 1) - 1 :]
    moved = np.linalg.norm(tail[-1] - tail[0], axis=-1)[:, 0]
    still = moved[failed] < STILL
    # Where they end: how far from the goal, and whether the field there beats the box along an axis.
    dist = np.linalg.norm(sim.goal - sim.pos, axis=-1)[failed, 0]
    above = np.max(np.abs(sim.force), axis=-1)[failed, 0] > cfg.u_max
    freed = np.zeros(len(failed), bool)
    if failed.size:
        again = SwarmSim(cfg, len(failed), sampler=sampler)
        again.reset([seeds[i] for i in failed])
        again.set_positions(path[-1][failed])
        _, freed = _run(again, ShortestPathFollower())
    own = SwarmSim(cfg, len(seeds), sampler=sampler)
    own.reset(seeds)
    _, teacher = _run(own, ShortestPathFollower())
    return {
        "row": row_name,
        "episodes": len(seeds),
        "seeds": [seeds[0], seeds[-1]],
        "policy_success": count_rate(int(success.sum()), len(seeds)),
        "failures": int(failed.size),
        "still": count_rate(int(still.sum()), int(failed.size)),
        "freed": count_rate(int(freed.sum()), int(failed.size)),
        "freed_of_still": count_rate(int((freed & still).sum()), int(still.sum())),
        "field_above_u_max": count_rate(int(above.sum()), int(failed.size)),
        "goal_distance_m": [round(float(np.min(dist)), 3), round(float(np.max(dist)), 3)] if failed.size else None,
        "teacher_success": count_rate(int(teacher.sum()), len(seeds)),
        "failed_seeds": [int(seeds[i]) for i in failed],
        "failed_freed": [bool(f) for f in freed],
    }


def render_markdown(res: dict[str, Any], meta: dict[str, Any]) -> str:
    def cell(r: dict[str, Any]) -> str:
        return count_cell(r, "-")

    dist = "-" if res["goal_distance_m"] is None else "{:.2f}-{:.2f}".format(*res["goal_distance_m"])
    lines = [
        f"# Rescue: `{res['policy']}` on `{res['row']}`",
        "",
        f"Command: `{meta['command']}`; created {meta['created']}; {meta['total_seconds']} s.",
        "",
        "| what | count: % [Wilson 95 % interval] |",
        "| --- | --- |",
        f"| the policy's success, seeds {res['seeds'][0]}-{res['seeds'][1]} | {cell(res['policy_success'])} |",
        f"| its failures standing still (< {STILL} m in the last {STILL_STEPS} steps) | {cell(res['still'])} |",
        f"| its failures the teacher frees from where they end | {cell(res['freed'])} |",
        f"| ... of those standing still | {cell(res['freed_of_still'])} |",
        f"| its failures where the field exceeds u_max along an axis at the end | {cell(res['field_above_u_max'])} |",
        f"| the failures' distance to the goal at the end, m (min-max) | {dist} |",
        f"| the teacher from the starts of the same seeds | {cell(res['teacher_success'])} |",
        "",
    ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    return probe_parser("python -m training.rescue", __doc__.split("\n\n")[0],
                        "a suite row of one agent (python -m training.suite --list)", "rescue")  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    """The rescue's entry point; returns the exit status (2 for bad input)."""
    args = build_parser().parse_args(argv)
    res = run_probe("training.rescue", "rescue", args, argv,
                    lambda policy: rescue(args.row, policy, args.episodes, args.skip), render_markdown)  # fmt: skip
    if res is None:
        return 2
    report = Path(args.out) / "rescue.md"
    print(f"{res['failures']} failures, {res['freed']['k']} freed by the teacher; report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
