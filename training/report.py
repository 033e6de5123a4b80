"""The end of a run: the learned residual against the zero residual on held-out seeds, ``eval.md`` and the curve."""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.fileio import atomic_write, atomic_write_text
from swarm_env.render import require_matplotlib
from swarm_env.scenarios import get_scenario
from training.builders import build_scenario, evaluation_sets
from training.callback import act_fn
from training.checkpoints import RunState
from training.config import TrainConfig
from training.vec_env import TRAIN_SEED_LOW, SwarmVecEnv

log = logging.getLogger("training.train")


def plot_curve(state: RunState, title: str, path: Path) -> None:
    """Training curve: episode success in training and on the validation seeds, and the mean episode reward."""
    plt = require_matplotlib()
    rows = state.rows
    steps = np.array([r["steps"] for r in rows], float)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    ax1.plot(steps, [r["success"] for r in rows], label="training episodes (last 100)", lw=1)
    val = [(r["steps"], r["val_success"]) for r in rows if r["val_success"] != ""]
    if val:
        vs, vv = zip(*val, strict=True)
        ax1.plot(vs, vv, "o-", label="validation seeds, learned residual", ms=4)
    if state.zero_val is not None:
        ax1.axhline(state.zero_val, color="k", ls="--", lw=1, label="validation seeds, zero residual")
    ax1.set(xlabel="env steps (agent-steps)", ylabel="success rate", ylim=(-0.03, 1.03), title=title)
    ax1.legend(loc="lower right", fontsize=8)
    ax2.plot(steps, [r["ep_reward"] for r in rows], lw=1)
    ax2.set(xlabel="env steps (agent-steps)", ylabel="mean episode reward (last 100)")
    fig.tight_layout()
    try:
        atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    finally:
        plt.close(fig)


def evaluate_model(cfg: TrainConfig, model: Any) -> dict[str, Any]:
    """The learned residual against the zero residual on the held-out test seeds of the training scenario
    or family, and on each easy scenario of ``eval.easy``."""
    from training.evaluation import compare

    sets = evaluation_sets(cfg.env)
    _, scenario, _ = sets[0]
    seeds = list(range(cfg.eval.test_seed, cfg.eval.test_seed + cfg.eval.episodes))
    act = act_fn(model, cfg.env)
    results = {label: compare(sc, seeds, act, sa) for label, sc, sa in sets}
    result: dict[str, Any] = {"train": results[sets[0][0]], "families": {}, "easy": {}}
    if cfg.env.mixture:
        result["families"] = results
    for name in cfg.eval.families:
        fam = dataclasses.replace(cfg.env, family=name, scenario="", family_params={})
        fam_scenario, fam_sampler = build_scenario(fam)
        result["families"][name] = compare(fam_scenario, seeds, act, fam_sampler)
    obs_dim = int(model.observation_space.shape[0])
    on_sim = hasattr(act, "act_sim")
    for name in cfg.eval.easy:
        easy = get_scenario(name)
        if easy.dim != scenario.dim or (
            not on_sim and SwarmVecEnv(easy, 1, progress="euclidean").observation_space.shape[0] != obs_dim
        ):
            result["easy"][name] = {"skipped": "observation layout differs from the training scenario's"}
            continue
        easy_seeds = list(range(cfg.eval.test_seed, cfg.eval.test_seed + cfg.eval.easy_episodes))
        result["easy"][name] = compare(easy, easy_seeds, act)
    return result


def eval_markdown(cfg: TrainConfig, result: dict[str, Any], state: RunState) -> str:
    """A short report of the evaluation and the run's timing."""
    what = (
        f"family `{cfg.env.family}`"
        if cfg.env.family
        else f"scenario `{cfg.env.scenario}`"
        if cfg.env.scenario
        else f"a mixture of {len(result['families'])} family/field sets"
    )
    lines = [
        f"# Learned residual vs zero residual ({what}, field `{cfg.env.field or 'default'}`)",
        "",
        "| layouts | seeds | policy | success | 95% CI | collisions (total) | path length, m | time, steps |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def rows(label: str, r: dict[str, Any]) -> None:
        for arm in ("learned", "zero"):
            s = r[arm]
            lo, hi = s["success_ci"]
            pl, tm = s["path_length_success"][0], s["time_success"][0]
            lines.append(
                f"| {label} | {r['seeds'][0]}..{r['seeds'][1]} | {arm} | {s['success_rate']:.3f} | "
                f"[{lo:.3f}, {hi:.3f}] | {s['collisions_total']:.0f} | {pl:.2f} | {tm:.0f} |"
            )

    if not cfg.env.mixture:
        rows(cfg.env.family or cfg.env.scenario, result["train"])
    for name, r in result["families"].items():
        rows(name if cfg.env.mixture else f"{name} (default parameters)", r)
    for name, r in result["easy"].items():
        if "skipped" not in r:
            rows(name, r)
    t = result["train"]
    lines += [
        "",
        "Path length and time are means over successful episodes; both policies run the same seeds.",
        "",
        f"Success gain: {t['success_gain_points']:+.1f} percentage points over {t['learned']['episodes']} held-out "
        f"episodes (layout seeds below {TRAIN_SEED_LOW}; training draws its layouts above).",
        "",
    ]
    if state.steps:
        best = (
            f" Best validation success {state.best_val:.3f} at step {state.best_step}." if state.best_step >= 0 else ""
        )
        lines.append(
            f"Training: {state.steps} env steps in {state.wall_s:.0f} s wall; collection {state.collect_s:.0f} s "
            f"({state.steps / max(state.collect_s, 1e-9):.0f} env steps/s), update {state.update_s:.0f} s "
            f"(collection/update = {state.collect_s / max(state.update_s, 1e-9):.2f}), validation and checkpoints "
            f"{state.other_s:.0f} s.{best}"
        )
    else:  # the imitated policy alone (train.total_steps = 0): no PPO step, no validation to report
        lines.append("Training: no PPO step (`train.total_steps = 0`): the model is the imitated policy.")
    dagger = [r for r in state.imitation_rows if "iteration" in r]
    if dagger:
        lines += [
            "",
            f"Imitation before PPO (DAgger from the `{cfg.imitation.teacher}` teacher): {len(dagger)} iterations, "
            f"{dagger[-1]['samples']} labels kept, final loss {dagger[-1]['loss']:.4f}, then "
            f"{len(state.imitation_rows) - len(dagger)} rounds fitting the value net; {state.imitation_s:.0f} s. "
            f"Whole training: {state.imitation_s + state.wall_s:.0f} s.",
        ]
    return "\n".join(lines) + "\n"


def write_evaluation(out: Path, cfg: TrainConfig, result: dict[str, Any], state: RunState, **training: Any) -> None:
    """Add the run's timings (and ``training``, e.g. the backend) to ``result``, then write ``eval.json`` and
    ``eval.md`` into ``out`` (each atomically)."""
    result["training"] = {
        **training,
        "env_steps": state.steps,
        "wall_s": state.wall_s,
        "collect_s": state.collect_s,
        "update_s": state.update_s,
        "other_s": state.other_s,
        "collect_steps_per_s": state.steps / max(state.collect_s, 1e-9),
        "collect_over_update": state.collect_s / max(state.update_s, 1e-9),
        "best_val_success": state.best_val,
        "best_step": state.best_step,
        "zero_val_success": state.zero_val,
        "imitation_s": state.imitation_s,
        "imitation": state.imitation_rows,
        "total_s": state.imitation_s + state.wall_s,
        "threads": cfg.train.threads,
    }
    atomic_write_text(out / "eval.json", json.dumps(result, indent=1, default=json_default))
    atomic_write_text(out / "eval.md", eval_markdown(cfg, result, state))


def json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")
