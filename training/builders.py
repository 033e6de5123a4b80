"""What a training config builds: the scenario or layout family, the vector env (one slot per agent), the
evaluation sets and the PPO model."""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

from swarm_env.config import ScenarioConfig
from swarm_env.scenarios import get_scenario
from swarm_env.sim import LayoutSampler
from training.archive import activation_kwargs
from training.config import EnvSection, TrainConfig
from training.families import FAMILIES, make_family
from training.vec_env import SwarmVecEnv

log = logging.getLogger("training.train")


# -- building the environment --------------------------------------------------------------------------
def scenario_overrides(env: EnvSection, base_field: str) -> dict[str, Any]:
    """The scenario field overrides of ``env``, with ``env.field`` applied: a new field starts from its own
    default parameters unless ``overrides`` gives ``field_params``."""
    over = dict(env.overrides)
    if env.field:
        if env.field != base_field and "field_params" not in over:
            over["field_params"] = {}
        over["field"] = env.field
    return over


def build_scenario(env: EnvSection) -> tuple[ScenarioConfig, LayoutSampler | None]:
    """The training scenario (for a family: its seed-0 layout) and the layout sampler (None for a scenario)."""
    if env.family:
        base_field = FAMILIES[env.family].base.get("field", "tapf")
        return make_family(env.family, env.family_params, **scenario_overrides(env, base_field))
    base = get_scenario(env.scenario)
    over = scenario_overrides(env, base.field)
    return (base.replace(**over) if over else base), None


def observer_config(env: EnvSection) -> Any:
    """The env section's ``ObserverConfig`` (None: the env's own observation)."""
    from training.observation import ObserverConfig

    if env.observer is None:
        return None
    obs = dict(env.observer)
    if "lags" in obs:
        obs["lags"] = tuple(obs["lags"])
    return ObserverConfig(**obs)


def rollout_env(cfg: TrainConfig) -> EnvSection:
    """``cfg.env`` with straight-line progress where no step reads the reward (DAgger alone: no PPO step, no value
    rounds): the geodesic maps are rebuilt at every world reset and change no label or weight."""
    reads_reward = cfg.train.total_steps > 0 or cfg.imitation.value_rounds > 0
    if cfg.env.progress != "geodesic" or reads_reward:
        return cfg.env
    log.info("no step reads the reward (train.total_steps = 0, imitation.value_rounds = 0): rollouts skip the "
             "geodesic progress maps")  # fmt: skip
    return dataclasses.replace(cfg.env, progress="euclidean")


def make_vec_env(env: EnvSection) -> Any:
    """The SB3 VecEnv of ``env``."""
    if env.mixture:
        from training.mixture import GainRanges, MixtureVecEnv

        gains = GainRanges(**env.gains)
        return MixtureVecEnv(
            env._components,
            observer_config(env),
            env.mix_seed,
            env.grid_cell,
            gains,
            env.action,
            env.path_agree,
            progress=env.progress,
        )
    scenario, sampler = build_scenario(env)
    return SwarmVecEnv(
        scenario,
        env.n_worlds,
        sampler=sampler,
        progress=env.progress,
        grid_cell=env.grid_cell,
        observer=observer_config(env),
        action=env.action,
        path_agree=env.path_agree,
    )


def evaluation_sets(env: EnvSection) -> list[tuple[str, ScenarioConfig, LayoutSampler | None]]:
    """What validation and testing run: the scenario or family, or each distinct family/field/``family_params``
    of a mixture at the field's mid-range gains and the family's own ``u_max``, labelled ``family/field`` (with
    the parameters where the same family and field come with other ones earlier in the mixture)."""
    if not env.mixture:
        scenario, sampler = build_scenario(env)
        return [(env.family or env.scenario, scenario, sampler)]
    from training.mixture import default_field_overrides

    sets, seen, labels = [], set(), set()
    for comp in env._components:
        key = (comp.family, comp.field, tuple(sorted((k, repr(v)) for k, v in comp.family_params.items())))
        if key in seen:
            continue
        seen.add(key)
        label = f"{comp.family}/{comp.field}"
        if label in labels:  # one family and field with other layout parameters: a set of its own
            label += " (" + ", ".join(f"{k}={v}" for k, v in key[2]) + ")"
        labels.add(label)
        scenario, sampler = make_family(
            comp.family, comp.family_params, **{**default_field_overrides(comp.field), **comp.overrides}
        )
        sets.append((label, scenario, sampler))
    return sets


def make_model(cfg: TrainConfig, venv: SwarmVecEnv, tb_dir: Path | None) -> Any:
    """A fresh PPO with the config's hyper-parameters, seeded with ``train.seed``."""
    from stable_baselines3 import PPO

    p = dataclasses.asdict(cfg.ppo)
    policy_kwargs: dict[str, Any] = {"net_arch": list(p.pop("net_arch")), "log_std_init": p.pop("log_std_init")}
    policy_kwargs.update(activation_kwargs(p.pop("activation")))
    observer, input_norm = observer_config(cfg.env), p.pop("input_norm")
    if input_norm and observer is None:
        raise ValueError("ppo.input_norm standardises the residual observer's inputs: it needs env.observer")
    if observer is not None:
        from training.features import ObserverFeatures

        p.pop("goal_features")
        policy_kwargs.update(
            features_extractor_class=ObserverFeatures,
            features_extractor_kwargs={"observer": observer.to_mapping(), "input_norm": input_norm},
        )
    elif p.pop("goal_features"):
        from training.features import GoalFeatures

        policy_kwargs.update(features_extractor_class=GoalFeatures, features_extractor_kwargs={"dim": venv.dim})
    return PPO(
        "MlpPolicy",
        venv,
        seed=cfg.train.seed,
        tensorboard_log=None if tb_dir is None else str(tb_dir),
        policy_kwargs=policy_kwargs,
        device="cpu",
        verbose=0,
        **p,
    )
