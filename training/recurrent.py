"""``python -m training.recurrent``: memory from a recurrent policy against memory from features, measured.

    python -m training.recurrent --config training/configs/mix.toml --steps 500000 --out reports/recurrent

From one config's mixture, the same seed and the same number of agent-steps, it trains

- ``mlp_history``: SB3 PPO with the MLP of the config on the residual observer as configured (its
  progress history is the memory);
- ``lstm``: sb3-contrib's ``RecurrentPPO`` (``MlpLstmPolicy``: an LSTM of ``--lstm`` units, then the MLP)
  on the same observer without the history block: its memory is the LSTM's state;

then runs both on the evaluation suite's rows (``training.suite``, held-out seeds) beside the zero residual,
and writes ``recurrent.md`` and ``recurrent.json`` into ``--out`` (atomically), with each run's wall time.
The PPO hyper-parameters are the config's for both (RecurrentPPO's minibatches are sequences of whole
rollouts per slot, so the same ``batch_size`` means the same number of transitions per gradient step).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.fileio import atomic_write_text
from swarm_env.validation import require_int
from training.config import TrainConfig, apply_sets, load_config
from training.policy import SimActor

ROWS = ("trap_u", "trap_c", "trap_l", "clutter", "swarm8_u")


class RecurrentActor(SimActor):
    """A ``RecurrentPPO`` model on every agent of a ``SwarmSim``: ``SimActor`` with the LSTM state carried
    from step to step and reset with the episode."""

    def reset_sim(self, sim: Any) -> None:
        super().reset_sim(sim)
        self._state: Any = None
        self._start = np.ones(sim.B * sim.N, bool)

    def act_sim(self, sim: Any) -> NDArray[np.float64]:
        a, self._state = self.model.predict(self.features(sim), self._state, self._start, deterministic=True)
        self._start = np.zeros_like(self._start)
        return self.observer.to_world(sim, np.asarray(a, float).reshape(sim.B, sim.N, 2))


def _observer_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    from training.builders import observer_config
    from training.features import ObserverFeatures

    return {
        "features_extractor_class": ObserverFeatures,
        "features_extractor_kwargs": {"observer": observer_config(cfg.env).to_mapping()},
    }


def train_lstm(cfg: TrainConfig, steps: int, lstm: int) -> tuple[Any, float]:
    """RecurrentPPO on ``cfg``'s env for ``steps`` agent-steps; (model, wall seconds)."""
    from sb3_contrib import RecurrentPPO

    from training.archive import activation_kwargs
    from training.builders import make_vec_env

    p = dataclasses.asdict(cfg.ppo)
    kwargs = {"net_arch": list(p.pop("net_arch")), "log_std_init": p.pop("log_std_init"), "lstm_hidden_size": lstm}
    kwargs.update(activation_kwargs(p.pop("activation")))
    if p.pop("input_norm"):
        raise ValueError("ppo.input_norm takes its statistics from DAgger, which the recurrent comparison does not run")
    p.pop("goal_features")
    model = RecurrentPPO(
        "MlpLstmPolicy",
        make_vec_env(cfg.env),
        seed=cfg.train.seed,
        policy_kwargs={**kwargs, **_observer_kwargs(cfg)},
        device="cpu",
        verbose=0,
        **p,
    )
    t0 = time.perf_counter()
    model.learn(steps)
    return model, time.perf_counter() - t0


def train_mlp(cfg: TrainConfig, steps: int) -> tuple[Any, float]:
    """SB3 PPO with the config's MLP for ``steps`` agent-steps; (model, wall seconds)."""
    from training.builders import make_model, make_vec_env

    model = make_model(cfg, make_vec_env(cfg.env), None)
    t0 = time.perf_counter()
    model.learn(steps)
    return model, time.perf_counter() - t0


def run(cfg: TrainConfig, steps: int, lstm: int, rows: Sequence[str], episodes: int) -> dict[str, Any]:
    """Train both variants and run them on the suite's ``rows`` (module doc)."""
    import torch

    from training import suite
    from training.builders import observer_config

    torch.set_num_threads(cfg.train.threads)
    if observer_config(cfg.env) is None:
        raise ValueError("the comparison needs a config with the residual observer (env.observer)")
    no_history = apply_sets(cfg, ["env.observer.history=false"])
    mlp, mlp_s = train_mlp(cfg, steps)
    rec, rec_s = train_lstm(no_history, steps, lstm)
    policies = {
        "mlp_history": SimActor(mlp, observer_config(cfg.env)),
        "lstm": RecurrentActor(rec, observer_config(no_history.env)),
    }
    result = suite.run_suite(policies, rows=suite.select_rows(list(rows)), episodes=episodes, baselines=("zero",))
    result["training"] = {"steps": steps, "lstm_hidden": lstm, "wall_s": {"mlp_history": mlp_s, "lstm": rec_s}}
    return result


def render(result: dict[str, Any], command: str) -> str:
    from training.ablation import success_table

    t = result["training"]
    lines = [
        "# Memory: progress-history features (MLP PPO) against a recurrent policy (RecurrentPPO, no history)",
        "",
        f"Command: `{command}`. Both trained for {t['steps']} agent-steps from the same seed; training wall time "
        f"{t['wall_s']['mlp_history']:.0f} s (MLP) and {t['wall_s']['lstm']:.0f} s (LSTM, {t['lstm_hidden']} units).",
        "",
    ]
    return "\n".join(lines + success_table(result)) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.recurrent", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, required=True, help="training config with a mixture and env.observer")
    p.add_argument("--steps", type=int, default=500_000, help="agent-steps for each variant")
    p.add_argument("--lstm", type=int, default=128, help="LSTM hidden units")
    p.add_argument("--rows", action="append", default=None, help=f"suite rows (default {', '.join(ROWS)})")
    p.add_argument("--episodes", type=int, default=50, help="episodes per row")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a config key")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    args = p.parse_args(argv)
    try:
        for name in ("steps", "lstm", "episodes"):
            require_int(f"--{name}", getattr(args, name))
        cfg = load_config(args.config)
        cfg = apply_sets(cfg, args.set) if args.set else cfg
        result = run(cfg, args.steps, args.lstm, args.rows or ROWS, args.episodes)
    except ValueError as err:
        print(f"training.recurrent: error: {err}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    command = "python -m training.recurrent " + " ".join(sys.argv[1:] if argv is None else argv)
    atomic_write_text(args.out / "recurrent.json", json.dumps(result, indent=1, default=_json))
    atomic_write_text(args.out / "recurrent.md", render(result, command))
    print((args.out / "recurrent.md").read_text())
    return 0


def _json(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


if __name__ == "__main__":
    sys.exit(main())
