"""The SB3 callback of a run: throughput, periodic checkpoints, validation and the best model."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.config import ScenarioConfig
from swarm_env.sim import LayoutSampler
from training.checkpoints import RunState, atomic_save_model, write_checkpoint
from training.config import TrainConfig

log = logging.getLogger("training.train")


def act_fn(model: Any, env: Any):
    """How ``model`` acts in evaluation rollouts (``training.evaluation``): a ``SimPolicy`` where its outputs need
    the simulator (the residual observer's features; path actions of the env section ``env``), else a batch map."""
    from training.policy import PathPolicy, SimActor, observer_of

    observer = observer_of(model)
    if observer is not None:
        return SimActor(model, observer)
    if env.action == "path":
        return PathPolicy(model, agree=env.path_agree)
    return lambda obs: model.predict(obs, deterministic=True)[0]


def make_callback(
    cfg: TrainConfig,
    out: Path,
    state: RunState,
    val_sets: list[tuple[str, ScenarioConfig, LayoutSampler | None]],
    progress: bool,
):
    """The run's SB3 callback: progress bar, timing, validation (keeps ``best.zip``), checkpoints."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    from training.evaluation import rollout

    ev = cfg.eval
    val_seeds = list(range(ev.validation_seed, ev.validation_seed + ev.validation_episodes))

    def validate(act: Any) -> float:
        return _mean(float(rollout(sc, val_seeds, act, sa)["success"].mean()) for _, sc, sa in val_sets)

    class RunCallback(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(
                total=cfg.train.total_steps,
                initial=self.model.num_timesteps,
                unit="step",
                disable=not progress,
                dynamic_ncols=True,
                smoothing=0.05,
            )
            self.next_ckpt = (self.model.num_timesteps // cfg.train.checkpoint_every + 1) * cfg.train.checkpoint_every
            every = ev.validate_every
            self.next_val = (self.model.num_timesteps // every + 1) * every if every else math.inf
            self.seg_start = time.perf_counter()
            self.wall0 = state.wall_s
            if state.zero_val is None and ev.validate_every:
                state.zero_val = validate(None)
            if state.imitation_rows and self.model.num_timesteps == 0 and state.best_step < 0 and ev.validate_every:
                # The imitated policy PPO starts from is a candidate too: PPO must beat it to replace it.
                state.best_val, state.best_step = validate(act_fn(self.model, cfg.env)), 0
                nan = float("nan")  # no training episodes yet: only the validation point
                state.rows.append({"steps": 0, "wall_s": state.wall_s, "success": nan, "ep_reward": nan,
                                   "ep_length": nan, "collect_fps": nan, "val_success": state.best_val})  # fmt: skip
                atomic_save_model(self.model, out / "best.zip", cfg, {"best_val": state.best_val, "best_step": 0})
            self.t_mark = time.perf_counter()
            state.other_s += self.t_mark - self.seg_start
            self.t_rollout = self.t_mark

        def _on_rollout_start(self) -> None:
            now = time.perf_counter()
            state.update_s += now - self.t_mark
            self.t_rollout = now

        def _on_step(self) -> bool:
            self.bar.update(self.training_env.num_envs)
            return True

        def _on_rollout_end(self) -> None:
            now = time.perf_counter()
            n = self.model.num_timesteps
            collect = now - self.t_rollout
            state.collect_s += collect
            row: dict[str, Any] = {
                "steps": n,
                "success": _mean(self.model.ep_success_buffer),
                "ep_reward": _mean([e["r"] for e in self.model.ep_info_buffer]),
                "ep_length": _mean([e["l"] for e in self.model.ep_info_buffer]),
                "collect_fps": self.model.n_steps * self.training_env.num_envs / max(collect, 1e-9),
                "val_success": "",
            }
            if n >= self.next_val:
                self.next_val += ev.validate_every
                val = validate(act_fn(self.model, cfg.env))
                row["val_success"] = val
                self.logger.record("eval/val_success", val)
                if val > state.best_val:
                    state.best_val, state.best_step = val, n
                    atomic_save_model(self.model, out / "best.zip", cfg, {"best_val": val, "best_step": n})
                self.bar.set_postfix(val=f"{val:.2f}", best=f"{state.best_val:.2f}")
            self.logger.record("time/collect_fps", row["collect_fps"])
            state.wall_s = self.wall0 + (time.perf_counter() - self.seg_start)
            row["wall_s"] = state.wall_s
            state.rows.append(row)
            state.steps = n
            if n >= self.next_ckpt:
                self.next_ckpt += cfg.train.checkpoint_every
                write_checkpoint(self.model, out, state, cfg)
            end = time.perf_counter()
            state.other_s += end - now
            self.t_mark = end

        def _on_training_end(self) -> None:
            state.wall_s = self.wall0 + (time.perf_counter() - self.seg_start)
            state.steps = self.model.num_timesteps
            self.bar.close()

    return RunCallback()


def _mean(values: Any) -> float:
    values = list(values)
    return float(np.mean(values)) if values else math.nan
