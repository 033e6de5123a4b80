"""How much of a policy's loss its opening decides: the shortest-path teacher acts the first K steps, then the policy.

``python -m training.opening --row trap_l --policy LABEL=PATH --teacher-steps 0,1,5,10 --out DIR`` runs the
policy on the row's held-out seeds (``training.suite_rows``) once per K, the teacher (``training.shortest_path``)
acting in each world's first K steps and the policy in the rest; the policy sees every step, so its history holds
the teacher's opening. ``opening.md`` and ``opening.json`` give the success per K (Wilson 95 % intervals) beside
the teacher's own. A rise from K = 0 to K = 1 is the policy's first step: the one whose observation has no
motion and no history yet (the copycat problem of imitation from observation histories, README). Beside it,
where the teacher's first drift (the field's force plus its residual) turns more than ``TURNED`` degrees off the
goal's direction, how often the policy's first drift turns to the same side.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.sim import SwarmSim
from training.row_probe import probe_parser, run_probe
from training.shortest_path import ShortestPathFollower
from training.suite import EPISODES, as_sim_policy
from training.suite_report import count_cell, count_rate
from training.suite_rows import row_named

#: A first drift turned more than this many degrees off the goal's direction has a side (left or right).
TURNED = 20.0


def _start(row: Any, seeds: list[int], policy: Any) -> tuple[SwarmSim, ShortestPathFollower]:
    """The row's worlds of ``seeds`` at their starts, with the teacher and ``policy`` (``None``: none) reset on them."""
    cfg, sampler = row.build()
    sim = SwarmSim(cfg, len(seeds), sampler=sampler)
    sim.reset(seeds)
    teacher = ShortestPathFollower()
    teacher.reset_sim(sim)
    if policy is not None:
        policy.reset_sim(sim)
    return sim, teacher


def _success(row: Any, seeds: list[int], policy: Any, teacher_steps: int) -> np.ndarray:
    """Whether every agent of each world ``(E,)`` arrives within the horizon, the teacher acting its first
    ``teacher_steps`` steps and ``policy`` (``None``: the teacher throughout) the rest."""
    sim, teacher = _start(row, seeds, policy)
    cfg = sim.config
    done = np.zeros(sim.B, bool)
    for step in range(cfg.horizon):
        # The policy acts every step, so that its observer's history records the teacher's opening too.
        own = None if policy is None else policy.act_sim(sim)
        u = teacher.act_sim(sim) if own is None or step < teacher_steps else own
        sim.step(np.clip(np.asarray(u, float), -cfg.u_max, cfg.u_max))
        done |= np.all(sim.arrived, axis=1)
        if done.all():
            break
    return done


def _turn(sim: SwarmSim, u: np.ndarray) -> np.ndarray:
    """The angle (degrees, positive to the left) of each world's first agent's drift ``F + u`` off the goal's
    direction ``(B,)``."""
    to_goal, drift = (sim.goal - sim.pos)[:, 0], (sim.force + u)[:, 0]
    cross = to_goal[:, 0] * drift[:, 1] - to_goal[:, 1] * drift[:, 0]
    return np.degrees(np.arctan2(cross, np.sum(to_goal * drift, axis=-1)))


def first_turns(row: Any, seeds: list[int], policy: Any) -> tuple[SwarmSim, np.ndarray, np.ndarray]:
    """The row's worlds of ``seeds`` at their starts, after ``policy`` has acted once (no step taken), and the turn
    (``_turn``, degrees) of the policy's first drift and of the teacher's ``(E,)``."""
    sim, teacher = _start(row, seeds, policy)
    clip = sim.config.u_max
    own = _turn(sim, np.clip(np.asarray(policy.act_sim(sim), float), -clip, clip))
    its = _turn(sim, np.clip(np.asarray(teacher.act_sim(sim), float), -clip, clip))
    return sim, own, its


def first_side(row: Any, seeds: list[int], policy: Any) -> dict[str, Any]:
    """Where the teacher's first drift turns more than ``TURNED`` degrees off the goal, how often the policy's
    turns to the same side (``count_rate``)."""
    _, own, its = first_turns(row, seeds, policy)
    return same_side(own, its)


def same_side(own: np.ndarray, its: np.ndarray) -> dict[str, Any]:
    """Of the turns ``its`` ``(E,)`` (deg) beyond ``TURNED``, how many the turns ``own`` ``(E,)`` share the side of
    (``count_rate``)."""
    turned = np.abs(its) > TURNED
    return count_rate(int(np.sum(np.sign(own[turned]) == np.sign(its[turned]))), int(turned.sum()))


def opening(row_name: str, policy: Any, teacher_steps: Sequence[int], episodes: int = EPISODES,
            skip: int = 0) -> dict[str, Any]:  # fmt: skip
    """The policy's success on ``row_name`` after each opening of the teacher's (module doc)."""
    row = row_named(row_name)
    if row.dim != 2:
        raise ValueError(f"row {row_name!r} is {row.dim}-D; the opening probe runs 2-D rows")
    seeds = row.seeds(episodes, skip)
    sim_policy = as_sim_policy(policy)
    results = {int(k): count_rate(int(_success(row, seeds, sim_policy, int(k)).sum()), len(seeds))
               for k in teacher_steps}  # fmt: skip
    return {
        "row": row_name,
        "episodes": len(seeds),
        "seeds": [seeds[0], seeds[-1]],
        "teacher_steps": results,
        "teacher_success": count_rate(int(_success(row, seeds, None, 0).sum()), len(seeds)),
        "first_side": first_side(row, seeds, sim_policy),
    }


def render_markdown(res: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = [
        f"# Opening: `{res['policy']}` on `{res['row']}`, the teacher's first steps",
        "",
        f"Command: `{meta['command']}`; created {meta['created']}; {meta['total_seconds']} s; seeds "
        f"{res['seeds'][0]}-{res['seeds'][1]}.",
        "",
        "| the teacher acts the first ... steps, then the policy | success: count, % [Wilson 95 % interval] |",
        "| --- | --- |",
        *[f"| {k} | {count_cell(r)} |" for k, r in res["teacher_steps"].items()],
        f"| (the teacher throughout) | {count_cell(res['teacher_success'])} |",
        "",
        f"Where the teacher's first drift turns more than {TURNED:g} degrees off the goal's direction, the policy's "
        f"first drift turns to the same side in {count_cell(res['first_side'])}.",
        "",
    ]
    return "\n".join(lines)


def _steps(text: str) -> list[int]:
    try:
        steps = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--teacher-steps must be integers joined by commas, got {text!r}") from None
    if not steps or any(s < 0 for s in steps):
        raise argparse.ArgumentTypeError(f"--teacher-steps must be integers >= 0, got {text!r}")
    return steps


def build_parser() -> argparse.ArgumentParser:
    p = probe_parser("python -m training.opening", __doc__.split("\n\n")[0],
                     "a 2-D suite row (python -m training.suite --list)", "opening")  # fmt: skip
    p.add_argument("--teacher-steps", type=_steps, default=[0, 1, 5, 10], help="openings K (default 0,1,5,10)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The opening probe's entry point; returns the exit status (2 for bad input)."""
    args = build_parser().parse_args(argv)
    res = run_probe("training.opening", "opening", args, argv,
                    lambda policy: opening(args.row, policy, args.teacher_steps, args.episodes, args.skip),
                    render_markdown)  # fmt: skip
    if res is None:
        return 2
    rates = ", ".join(f"K={k}: {100 * r['rate']:.1f} %" for k, r in res["teacher_steps"].items())
    side = res["first_side"]
    print(f"{rates}; the teacher: {100 * res['teacher_success']['rate']:.1f} %; first step's side as the teacher's: "
          f"{side['k']} / {side['n']}; report: {Path(args.out) / 'opening.md'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
