"""The DAgger rollout's step on the shipped mixture, with the sphere tracing compiled or not.

One step is what ``training.imitation.imitate`` does per step of its rollouts: the teacher's labels for every
slot of the 22 worlds groups of ``training/configs/mix_dagger.toml`` (166 agent slots), the student's mean
action, and the env step with its observation (32 traced rays per agent). Three modes, in interleaved rounds
in this one process:

- ``kernel``: the default, each ``free_distance`` call one compiled tracing kernel;
- ``per-step``: the tracing as one compiled closest-point call per tracing step (the earlier implementation,
  ``swarm_env.geometry._free_distance`` with the kernels on);
- ``numpy``: every kernel off (``SWARM_APF_JIT=0``'s numpy reference path).

Prints the median steps/s per mode over the rounds and the ratios to the other two.

    python benchmarks/bench_dagger.py [--steps 40] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from swarm_env import geometry, jit

CONFIG = Path(__file__).resolve().parents[1] / "training" / "configs" / "mix_dagger.toml"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=40, help="rollout steps per mode and round")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()

    import torch as th

    from training.builders import make_model, make_vec_env
    from training.config import load_config
    from training.imitation import Teacher, policy_mean, sub_envs

    th.set_num_threads(1)
    cfg = load_config(CONFIG)
    venv = make_vec_env(cfg.env)
    model = make_model(cfg, venv, None)
    venv.seed(0)
    obs = venv.reset()
    teachers = [Teacher(env, cfg.imitation.margin, cfg.imitation.replan_every) for env in sub_envs(venv)]
    bound = float(venv.action_space.high[0])
    compiled_trace = geometry._free_distance_compiled

    def collect(steps: int) -> float:
        nonlocal obs
        t0 = time.perf_counter()
        for _ in range(steps):
            np.concatenate([t.labels() for t in teachers])
            with th.no_grad():
                student = policy_mean(model.policy, th.as_tensor(obs)).numpy()
            obs = venv.step(np.clip(student, -bound, bound))[0]
        return steps / (time.perf_counter() - t0)

    def run(mode: str, steps: int) -> float:
        geometry._free_distance_compiled = compiled_trace if mode == "kernel" else (lambda *a: None)
        jit.set_enabled(mode != "numpy" and jit.AVAILABLE)
        try:
            return collect(steps)
        finally:
            geometry._free_distance_compiled = compiled_trace
            jit.set_enabled(jit.AVAILABLE)

    modes = ("kernel", "per-step", "numpy")
    for mode in modes:  # warm-up: compiles (or loads) the kernels, fills the first maps
        run(mode, 3)
    rates: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(args.rounds):
        for mode in modes:
            rates[mode].append(run(mode, args.steps))
    load = os.getloadavg()[0]
    what = f"{venv.num_envs} agent slots, {args.steps} steps x {args.rounds} rounds"
    print(f"DAgger rollout step, {what}, load {load:.2f}")
    median = {m: statistics.median(r) for m, r in rates.items()}
    for mode in modes:
        rounds = ", ".join(f"{r:.1f}" for r in rates[mode])
        print(f"{mode:>9}: {median[mode]:6.1f} steps/s (rounds {rounds})")
    print(f"kernel / per-step: {median['kernel'] / median['per-step']:.2f}x")
    print(f"kernel / numpy:    {median['kernel'] / median['numpy']:.2f}x")


if __name__ == "__main__":
    main()
