"""Checkpoints of a run: the model and the run state in one atomic archive, the metrics rows, and resuming."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import logging
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.fileio import atomic_write_text
from training.archive import ModelSpec, read_archive, restore_model, save_model
from training.builders import observer_config
from training.config import TrainConfig

log = logging.getLogger("training.train")


def model_spec(cfg: TrainConfig, model: Any) -> ModelSpec:
    """What rebuilds ``model``'s network from its archive without unpickling (``training.archive``)."""
    return ModelSpec(
        obs_dim=int(model.observation_space.shape[0]),
        dim=int(model.action_space.shape[0]),
        u_max=float(model.action_space.high[0]),
        net_arch=cfg.ppo.net_arch,
        log_std_init=float(cfg.ppo.log_std_init),
        goal_features=cfg.ppo.goal_features,
        use_sde=cfg.ppo.use_sde,
        observer=None if observer_config(cfg.env) is None else observer_config(cfg.env).to_mapping(),
        activation=cfg.ppo.activation,
        input_norm=cfg.ppo.input_norm,
        action=cfg.env.action,
        path_agree=cfg.env.path_agree,
    )


def atomic_save_model(
    model: Any, path: Path, cfg: TrainConfig | None = None, state: dict[str, Any] | None = None
) -> None:
    """``model`` (with its spec and, for a checkpoint, the run ``state``) as one atomic zip (``save_model``)."""
    save_model(model, path, model_spec(cfg or TrainConfig(), model), state)


# -- the run -------------------------------------------------------------------------------------------
@dataclass
class RunState:
    """What a checkpoint carries besides the model: elapsed times, the best validation score, the curve."""

    steps: int = 0
    wall_s: float = 0.0
    collect_s: float = 0.0
    update_s: float = 0.0
    other_s: float = 0.0
    best_val: float = -1.0
    best_step: int = -1
    zero_val: float | None = None
    rows: list[dict[str, Any]] = dc_field(default_factory=list)
    #: DAgger before PPO (``training.imitation``): its wall time and one row per iteration.
    imitation_s: float = 0.0
    imitation_rows: list[dict[str, Any]] = dc_field(default_factory=list)


def write_checkpoint(model: Any, out: Path, state: RunState, cfg: TrainConfig) -> None:
    """``checkpoints/last.zip``: the model and the run state in one atomic file, so that a kill at any moment
    leaves a checkpoint that resumes; then ``state.json`` (a readable copy) and ``metrics.csv``."""
    atomic_save_model(model, out / "checkpoints" / "last.zip", cfg, dataclasses.asdict(state))
    atomic_write_text(out / "checkpoints" / "state.json", json.dumps(dataclasses.asdict(state), indent=1))
    write_metrics(out, state)


def write_metrics(out: Path, state: RunState) -> None:
    """The training curve's rows as ``metrics.csv`` (atomically)."""
    buf = io.StringIO()
    cols = ["steps", "wall_s", "success", "ep_reward", "ep_length", "collect_fps", "val_success"]
    writer = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(state.rows)
    atomic_write_text(out / "metrics.csv", buf.getvalue())


def resume_from(model: Any, out: Path) -> RunState:
    """Load the run's last checkpoint into ``model`` (weights, optimizer, step count; read as data) and return
    its run state, with the best validation score taken from ``best.zip`` if that is newer."""
    archive = read_archive(out / "checkpoints" / "last.zip")
    raw = archive.state
    if raw is None:  # a checkpoint written before the state went into the archive
        path = out / "checkpoints" / "state.json"
        if not path.is_file():
            raise ValueError(f"--resume: {archive.path} holds no run state and {path} is missing")
        raw = json.loads(path.read_text())
    try:
        state = RunState(**raw)
    except TypeError as err:
        raise ValueError(f"--resume: {archive.path}: bad run state: {err}") from None
    restore_model(model, archive)
    steps = model.num_timesteps
    state.rows = [r for r in state.rows if r["steps"] <= steps]
    state.steps = steps
    best = out / "best.zip"
    if best.is_file():
        best_state = read_archive(best).state or {}
        if isinstance(best_state.get("best_val"), (int, float)) and best_state["best_val"] > state.best_val:
            state.best_val, state.best_step = float(best_state["best_val"]), int(best_state.get("best_step", -1))
    # A resumed run draws fresh worlds: seed them (and torch) from the run's seed and the step count.
    model.set_random_seed(int(np.random.SeedSequence([model.seed or 0, steps]).generate_state(1)[0]))
    return state
