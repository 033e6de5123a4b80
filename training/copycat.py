"""Does an imitated residual repeat its own last push? A counterfactual probe of its history inputs.

A student that sees its velocity and displacement history can predict the teacher's label from its own past
pushes (the teacher's pushes change slowly), the copycat problem of imitation from observation histories
(Wen et al. 2020, "Fighting Copycat Agents in Behavioral Cloning from Observation Histories"). It then starts
an episode, where the history is empty, with a weak push, and keeps it weak. This command rolls the policy
out on a suite row and, at the given steps, compares its action with the teacher's label (where the label
pushes harder than 1 m/s) four ways: on its real observation, and with the velocity, the history or both
replaced by what they would show had the agent moved with the field plus the teacher's label. With
``--gain``, it also runs the row with the policy's pushes scaled by each factor.

    python -m training.copycat --policy training/models/mix_dagger_v2 --row trap_u --steps 0,10,60 --gain 1,2
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import numpy as np

from swarm_env.sim import SwarmSim
from training.evaluation import rollout
from training.observation import VELOCITY_COLUMNS
from training.policy import load
from training.shortest_path import ShortestPathFollower
from training.suite_rows import select_rows

#: Labels weaker than this (m/s) are left out: there the teacher lets the field act.
STRONG = 1.0
PROBES = ("actual", "velocity", "history", "both")


def _actor(policy_path: str) -> Any:
    """The ``training.policy.SimActor`` of a model trained with the residual observer."""
    actor = getattr(load(policy_path), "actor", None)
    if actor is None:
        raise ValueError(f"{policy_path}: not a model trained with the residual observer")
    if actor.config.action != "residual":
        raise ValueError(
            f"{policy_path}: its outputs are directions of travel (observer.action = {actor.config.action!r}), "
            "not pushes: the probe compares pushes with the teacher's"
        )
    return actor


def _row(row_name: str, episodes: int) -> tuple[Any, Any, list[int]]:
    """Config, layout sampler and the first ``episodes`` seeds of the 2-D suite row ``row_name``."""
    rows = select_rows([row_name])
    if len(rows) != 1:
        raise ValueError(f"--row must name one suite row, got {row_name!r} ({len(rows)} rows match)")
    cfg, sampler = rows[0].build()
    if cfg.dim != 2:
        raise ValueError(f"--row {row_name!r} is {cfg.dim}-D; the residual observer is 2-D only")
    return cfg, sampler, list(rows[0].seeds(episodes))


def probe(policy_path: str, row_name: str, episodes: int, steps: Sequence[int]) -> list[dict[str, Any]]:
    """Per probed step and probe: the policy's push over the label's (median) and the RMS error, m/s."""
    actor = _actor(policy_path)
    scenario, sampler, seeds = _row(row_name, episodes)
    sim = SwarmSim(scenario, len(seeds), sampler=sampler)
    sim.reset(seeds)
    actor.reset_sim(sim)
    teacher = ShortestPathFollower(replan_every=0)
    teacher.reset_sim(sim)
    u_max, cap, cfg = sim.config.u_max, sim.config.speed_cap, actor.config
    history = cfg.blocks().get("history")
    out: list[dict[str, Any]] = []
    for step in range(max(steps) + 1):
        feats = actor.features(sim)
        label = np.clip(teacher.act_sim(sim), -u_max, u_max)
        if step in steps:
            goal_label = actor.observer.to_goal_frame(sim, label).reshape(-1, 2)
            # What velocity and displacements would show after moving with the field plus the label.
            moved = (feats[:, 2:4] * cap + goal_label) / cap  # the field block: F / speed_cap, clipped
            variants = {"actual": feats}
            if cfg.velocity:
                variants["velocity"] = feats.copy()
                variants["velocity"][:, VELOCITY_COLUMNS] = moved
            if history is not None:
                variants["history"] = feats.copy()
                variants["history"][:, history.start : history.stop - 1] = np.tile(moved, len(cfg.lags))
            if cfg.velocity and history is not None:
                variants["both"] = variants["history"].copy()
                variants["both"][:, VELOCITY_COLUMNS] = moved
            norm = np.linalg.norm(goal_label, axis=-1)
            strong = (norm > STRONG) & ~sim.arrived.reshape(-1)
            for name, f in variants.items():
                a = _act(actor, f)
                ratio = np.linalg.norm(a, axis=-1)[strong] / norm[strong]
                rmse = np.sqrt(np.mean(np.sum((a - goal_label)[strong] ** 2, axis=-1))) if strong.any() else np.nan
                out.append({"step": step, "probe": name, "labels": int(strong.sum()),
                            "push_ratio": float(np.median(ratio)) if strong.any() else np.nan,
                            "rmse": float(rmse)})  # fmt: skip
        sim.step(np.clip(actor.observer.to_world(sim, _act(actor, feats).reshape(sim.B, sim.N, 2)), -u_max, u_max))
    return out


def _act(actor: Any, feats: np.ndarray) -> np.ndarray:
    a, _ = actor.model.predict(feats, deterministic=True)
    return np.asarray(a, float).reshape(-1, 2)


class ScaledActor:
    """A residual-observer actor with its pushes scaled by ``gain`` (a ``baselines.policies.SimPolicy``)."""

    def __init__(self, actor: Any, gain: float) -> None:
        self.actor, self.gain = actor, float(gain)

    def reset_sim(self, sim: SwarmSim) -> None:
        self.actor.reset_sim(sim)

    def act_sim(self, sim: SwarmSim) -> np.ndarray:
        a = self.gain * _act(self.actor, self.actor.features(sim)).reshape(sim.B, sim.N, 2)
        return self.actor.observer.to_world(sim, a)


def gained_success(policy_path: str, row_name: str, episodes: int, gain: float) -> float:
    """Success rate on the row's first ``episodes`` seeds with the policy's pushes scaled by ``gain``."""
    cfg, sampler, seeds = _row(row_name, episodes)
    return float(rollout(cfg, seeds, ScaledActor(_actor(policy_path), gain), sampler)["success"].mean())


def _numbers(text: str, kind: type, flag: str) -> list[Any]:
    try:
        values = [kind(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise SystemExit(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if not values or any(v < 0 for v in values):
        raise SystemExit(f"{flag}: expected non-negative numbers, got {text!r}")
    return values


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.copycat", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", required=True, help="a model trained with the residual observer")
    p.add_argument("--row", default="trap_u", help="a 2-D suite row (default trap_u)")
    p.add_argument("--episodes", type=int, default=200, help="episodes (default 200)")
    p.add_argument("--steps", default="0,10,60", help="the steps to probe (default 0,10,60)")
    p.add_argument("--gain", default="", help="comma-separated factors on the policy's pushes, e.g. 1,2")
    args = p.parse_args(argv)
    if args.episodes < 1:
        raise SystemExit(f"--episodes must be at least 1, got {args.episodes}")
    steps = _numbers(args.steps, int, "--steps")
    try:
        rows = probe(args.policy, args.row, args.episodes, steps)
        print("| step | probe | strong labels | median push / label | RMS error, m/s |")
        print("| --- | --- | --- | --- | --- |")
        for r in rows:
            print(f"| {r['step']} | {r['probe']} | {r['labels']} | {r['push_ratio']:.2f} | {r['rmse']:.2f} |")
        for g in _numbers(args.gain, float, "--gain") if args.gain else []:
            print(f"pushes x {g:g}: success {100 * gained_success(args.policy, args.row, args.episodes, g):.1f} %")
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
