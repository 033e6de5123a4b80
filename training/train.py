"""``swarm-train`` (also ``python -m training.train``): PPO learns the residual control u_i on top of a field.

    swarm-train --config training/configs/cup_tapf.toml --out runs/cup
    swarm-train --family line --field tapf --total-steps 1000000 --n-worlds 32 --seed 1 --out runs/line
    swarm-train --config training/configs/cup_tapf.toml --set ppo.learning_rate=1e-3 --set env.overrides.sigma=0.0
    swarm-train --out runs/cup --resume                 # continue from runs/cup/checkpoints/last.zip
    swarm-train --out runs/cup --resume --total-steps 4000000   # ... and train longer
    swarm-train --backend rllib --env-runners 2 --out runs/cup_rllib   # RLlib PPO on Ray (training.rllib_backend)
    swarm-train --config training/configs/mix_dagger_field.toml --out runs/mix_dagger_field  # DAgger only

One shared MLP policy acts for every agent of every world (``training.vec_env.SwarmVecEnv``). The run
folder ``--out`` gets: ``config.toml`` (the full resolved config), ``tb/`` (TensorBoard),
``checkpoints/last.zip`` (every ``train.checkpoint_every`` steps: the model and the run state in one
atomic file, so a kill at any moment resumes; ``checkpoints/state.json`` is a readable copy),
``best.zip`` (the best policy on the validation seeds, with its score), and at the end
``model.zip``, ``metrics.csv``, ``curve.png`` (training curve), ``eval.json`` and ``eval.md``: the learned
residual against the zero residual of the same field on held-out seeds (never drawn in training), on
the training scenario or family and on the easy scenarios of ``eval.easy``. ``--export DIR`` copies
the model, its config (and the scenario it resolved to), the evaluation and the curve to DIR
(e.g. ``training/models/...``).

Config file sections (every key optional; defaults in the dataclasses below): ``[env]`` (family or
scenario, field, n_worlds, progress, grid_cell, ``overrides`` for scenario fields, ``family_params``; or a
``mixture`` of families with ``mix_seed``, the residual ``observer`` and the randomised ``gains``; ``action``
and ``path_agree``: residuals or, on the env's own observation, directions of travel),
``[imitation]`` (DAgger from the shortest-path teacher before PPO, ``training.imitation``; off unless
``teacher = "shortest"``; with ``train.total_steps = 0`` the imitated policy is the model),
``[ppo]`` (SB3 PPO hyper-parameters and ``net_arch``), ``[train]`` (total_steps, seed, checkpoint_every,
threads, backend, env_runners, ray_address), ``[eval]`` (episodes, test_seed, validate_every,
validation_episodes, validation_seed, keep, easy, easy_episodes). ``--set section.key=value`` overrides any
key (values parsed as TOML literals).

This module runs a training and holds the command line; the config is ``training.config``, what it builds (env,
model, evaluation sets) ``training.builders``, checkpoints and resuming ``training.checkpoints``, the callback
``training.callback``, the final evaluation and its report ``training.report``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarm_env.config import ScenarioConfig, scenario_to_mapping
from swarm_env.fileio import TEMP_SUFFIX, atomic_write, atomic_write_text, remove_stale_temps
from training.archive import build_policy, read_archive
from training.builders import evaluation_sets, make_model, make_vec_env, rollout_env
from training.callback import make_callback
from training.checkpoints import RunState, atomic_save_model, resume_from, write_checkpoint, write_metrics
from training.config import BACKENDS, DEFAULT_CONFIG, TrainConfig, apply_sets, load_config, save_config
from training.families import family_names
from training.imitation import imitate
from training.report import evaluate_model, plot_curve, write_evaluation

log = logging.getLogger("training.train")


def run(cfg: TrainConfig, out: Path, resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Train (or continue) the run in ``out`` and evaluate it; returns the evaluation (also in eval.json)."""
    import torch

    torch.set_num_threads(cfg.train.threads)
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temps(out)  # left by a killed run
    rollouts = rollout_env(cfg)
    venv = make_vec_env(rollouts)
    val_sets = evaluation_sets(cfg.env)
    val_scenario = val_sets[0][1]
    state = RunState()
    last = out / "checkpoints" / "last.zip"
    if not (out / "config.toml").is_file():
        save_config(cfg, out / "config.toml")
    if not (out / "scenario.toml").is_file():
        atomic_write_text(out / "scenario.toml", scenario_text(val_scenario))
    model = make_model(cfg, venv, out / "tb")
    if resume and last.is_file():  # else killed before its first checkpoint: start again from step 0
        state = resume_from(model, out)
    else:
        if resume:
            log.info("no checkpoint in %s yet: training from step 0 with its saved config", out)
        if cfg.imitation.teacher:
            t0 = time.perf_counter()
            opening = make_vec_env(rollouts) if cfg.imitation.opening_resets else None
            state.imitation_rows = imitate(model, venv, cfg.imitation, cfg.train.seed, opening)
            state.imitation_s = time.perf_counter() - t0
            write_checkpoint(model, out, state, cfg)  # a kill during PPO resumes after the imitation
    remaining = cfg.train.total_steps - model.num_timesteps
    if remaining > 0:
        callback = make_callback(cfg, out, state, val_sets, progress)
        model.learn(remaining, callback=callback, reset_num_timesteps=not resume, tb_log_name="ppo")
        write_checkpoint(model, out, state, cfg)
    final = model
    if cfg.eval.keep == "best" and (out / "best.zip").is_file():
        final = build_policy(read_archive(out / "best.zip"))
        atomic_write(out / "model.zip", (out / "best.zip").read_bytes())
    else:
        atomic_save_model(final, out / "model.zip", cfg)
    write_metrics(out, state)
    title = f"{cfg.env.family or cfg.env.scenario or 'mixture'} / {cfg.env.field or val_scenario.field}"
    if state.rows:
        plot_curve(state, title, out / "curve.png")
    result = evaluate_model(cfg, final)
    write_evaluation(out, cfg, result, state)
    return result


def scenario_text(cfg: ScenarioConfig) -> str:
    import tomli_w

    return tomli_w.dumps(scenario_to_mapping(cfg))


EXPORTED = ("model.zip", "config.toml", "scenario.toml", "eval.json", "eval.md", "curve.png")
#: The rllib backend's model is an RLlib checkpoint folder.
EXPORTED_DIRS = ("model",)


def export(out: Path, dest: Path) -> None:
    """Copy the run's model, config, evaluation and curve to ``dest`` (each file atomically)."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in EXPORTED:
        src = out / name
        if src.is_file():
            atomic_write(dest / name, src.read_bytes(), dest)
    for name in EXPORTED_DIRS:
        src = out / name
        if src.is_dir():
            tmp = Path(tempfile.mkdtemp(dir=dest, prefix=f".{name}.", suffix=TEMP_SUFFIX))  # fresh: no symlink
            shutil.copytree(src, tmp, dirs_exist_ok=True, symlinks=True)
            shutil.rmtree(dest / name, ignore_errors=True)
            os.replace(tmp, dest / name)


# -- command line --------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarm-train", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--config", type=Path, default=None, help=f"training config TOML (default {DEFAULT_CONFIG.name})")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--family", help=f"scenario family: {', '.join(family_names())}")
    what.add_argument("--scenario", help="a registered scenario name or a scenario TOML path")
    p.add_argument("--field", help="potential field the residual rides on (tapf, hpf, ...)")
    p.add_argument("--total-steps", type=int, help="total env steps (agent-steps), counting resumed ones")
    p.add_argument("--n-worlds", type=int, help="number of worlds B simulated together")
    p.add_argument("--seed", type=int, help="training seed (PPO and the worlds)")
    p.add_argument("--backend", choices=BACKENDS, help="sb3 (default): batched core; rllib: RLlib PPO on Ray")
    p.add_argument("--env-runners", type=int, help="rllib backend: number of sampling processes (default 2)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config key")
    p.add_argument("--out", type=Path, default=None, help="run folder (default runs/<family or scenario>_<field>)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint (read as code-free data: weights and optimizer "
        "state only, nothing unpickled or run; the network comes from the run's config.toml)",
    )
    p.add_argument("--export", type=Path, default=None, help="copy model, config, eval and curve to this folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def resolve_config(args: argparse.Namespace) -> TrainConfig:
    """The run's config from the file, then ``--set``, then the dedicated flags."""
    cfg = load_config(args.config or DEFAULT_CONFIG)
    sets = list(args.set)
    if args.family:
        sets.append(f"env.family={json.dumps(args.family)}")
    if args.scenario:
        sets.append(f"env.scenario={json.dumps(args.scenario)}")
    if args.field:
        sets.append(f"env.field={json.dumps(args.field)}")
    if args.backend:
        sets.append(f"train.backend={json.dumps(args.backend)}")
    flags = (
        ("total_steps", "train.total_steps"),
        ("n_worlds", "env.n_worlds"),
        ("seed", "train.seed"),
        ("env_runners", "train.env_runners"),
    )
    for flag, key in flags:
        if getattr(args, flag) is not None:
            sets.append(f"{key}={getattr(args, flag)}")
    return apply_sets(cfg, sets) if sets else cfg


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = build_parser().parse_args(argv)
    try:
        if args.resume:
            if args.out is None:
                raise ValueError("--resume needs --out, the run folder to continue")
            fixed = ("config", "family", "scenario", "field", "n_worlds", "seed", "backend")
            changed = [f for f in fixed if getattr(args, f) is not None]
            if changed or args.set:
                raise ValueError(
                    f"--resume continues the run with its saved config; only --total-steps and --env-runners may "
                    f"change, got {['--' + c.replace('_', '-') for c in changed] + ['--set'] * bool(args.set)}"
                )
            cfg = load_config(args.out / "config.toml")
            more = [f"train.total_steps={args.total_steps}"] if args.total_steps is not None else []
            more += [f"train.env_runners={args.env_runners}"] if args.env_runners is not None else []
            if more:
                cfg = apply_sets(cfg, more)
                save_config(cfg, args.out / "config.toml")
            out = args.out
        else:
            cfg = resolve_config(args)
            name = cfg.env.family or (Path(cfg.env.scenario).stem if cfg.env.scenario else "mixture")
            out = args.out or Path("runs") / f"{name}_{cfg.env.field or 'default'}"
            if any((out / p).exists() for p in ("checkpoints/last.zip", "checkpoints/last", "config.toml")):
                raise ValueError(f"{out} already holds a run: pass --resume to continue it, or another --out")
            if out.exists() and (not out.is_dir() or any(out.iterdir())):
                raise ValueError(f"--out {str(out)!r} exists and is not an empty folder; give a new or empty one")
        if cfg.train.backend == "rllib":
            from training.rllib_backend import run_rllib

            t = cfg.train
            result = run_rllib(cfg, out, args.resume, not args.no_progress, t.env_runners, t.ray_address)
        else:
            result = run(cfg, out, resume=args.resume, progress=not args.no_progress)
    except ValueError as err:
        print(f"swarm-train: error: {err}", file=sys.stderr)
        return 2
    if args.export:
        export(out, args.export)
    t, tr = result["train"], result["training"]
    print((out / "eval.md").read_text())
    print(
        f"learned {t['learned']['success_rate']:.3f} vs zero {t['zero']['success_rate']:.3f} success "
        f"({t['success_gain_points']:+.1f} points), collisions {t['learned']['collisions_total']:.0f} vs "
        f"{t['zero']['collisions_total']:.0f}; {tr['env_steps']} steps in {tr['wall_s']:.0f} s; run folder {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
