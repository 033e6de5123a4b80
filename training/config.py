"""The training config: its four sections (``[env]``, ``[ppo]``, ``[train]``, ``[eval]``) as frozen, validated
dataclasses, read from and written to TOML, with ``--set section.key=value`` overrides."""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

from swarm_env.fileio import atomic_write_text
from swarm_env.toml_io import parse_toml_value, read_toml
from swarm_env.validation import dataclass_from_mapping, require_choice, require_cosine, require_int, require_positive
from training.archive import ACTIVATIONS
from training.families import family_dim, family_names
from training.imitation import ImitationSection
from training.path_residual import ACTIONS, AGREE
from training.vec_env import PROGRESS_MODES, TRAIN_SEED_LOW

log = logging.getLogger("training.train")


DEFAULT_CONFIG = Path(__file__).resolve().parent / "configs" / "cup_tapf.toml"


KEEP_MODES = ("best", "last")


BACKENDS = ("sb3", "rllib")


@dataclass(frozen=True)
class EnvSection:
    """What is trained on: a family (``training.families``) or one scenario, the field, B worlds."""

    family: str = "cup"
    scenario: str = ""
    field: str = ""
    n_worlds: int = 64
    progress: str = "geodesic"
    grid_cell: float = 0.2
    overrides: Mapping[str, Any] = dc_field(default_factory=dict)
    family_params: Mapping[str, Any] = dc_field(default_factory=dict)
    #: A mixture of families (``training.mixture.Component`` tables); then family and scenario are "".
    mixture: tuple[Mapping[str, Any], ...] = ()
    mix_seed: int = 0
    #: The residual observer's settings (``training.observation.ObserverConfig``); {} keeps the env's
    #: observation. A mixture of 2-D families always uses the observer, one of 3-D families never (it is 2-D only).
    observer: Mapping[str, Any] | None = None
    #: The mixture's randomised ranges (``training.mixture.GainRanges``: ``u_max``, ``att_cap``); {} keeps
    #: the defaults.
    gains: Mapping[str, Any] = dc_field(default_factory=dict)
    #: What the policy outputs on the env's own observation (``training.path_residual.ACTIONS``): ``residual``, or
    #: ``path``, a world-frame direction of travel that the path rule turns into the residual; a model trained so
    #: keeps it. With an observer, ``observer.action`` says it.
    action: str = "residual"
    #: With ``action = "path"``: the field's cosine to the direction above which the rule leaves the field's
    #: sideways part alone (``training.path_residual``; the teacher's 0.85).
    path_agree: float = AGREE

    def __post_init__(self) -> None:
        given = [bool(self.family), bool(self.scenario), bool(self.mixture)]
        if sum(given) != 1:
            raise ValueError(
                f"env: give exactly one of family, scenario and mixture, got family={self.family!r}, "
                f"scenario={self.scenario!r}, mixture with {len(self.mixture)} components"
            )
        from training.mixture import Component, GainRanges
        from training.observation import ObserverConfig

        comps = []
        for i, c in enumerate(self.mixture):
            if not isinstance(c, Mapping):
                raise ValueError(f"env.mixture[{i}] must be a table, got {c!r}")
            comps.append(dataclass_from_mapping(Component, dict(c), f"env.mixture[{i}]"))
        if self.mixture:  # a component's own: at the env's level they would reach no world
            unset = {"field": "", "overrides": {}, "family_params": {}, "n_worlds": type(self).n_worlds}
            for name, default in unset.items():
                if (value := getattr(self, name)) != default:
                    raise ValueError(
                        f"env.{name} = {value!r} applies to one family or scenario; with env.mixture give it in "
                        f"each component (env.mixture[i].{name})"
                    )
        object.__setattr__(self, "mixture", tuple(dict(c) for c in self.mixture))
        object.__setattr__(self, "_components", tuple(comps))
        require_int("env.mix_seed", self.mix_seed, minimum=0)
        if not isinstance(self.gains, Mapping):
            raise ValueError(f"env.gains must be a table, got {self.gains!r}")
        if self.gains and not self.mixture:
            raise ValueError(f"env.gains applies to a mixture only, got {dict(self.gains)!r} without env.mixture")
        gains = {k: tuple(v) if isinstance(v, list) else v for k, v in self.gains.items()}
        dataclass_from_mapping(GainRanges, gains, "env.gains")
        object.__setattr__(self, "gains", gains)
        dims = sorted({family_dim(c.family) for c in comps})
        if len(dims) > 1:
            raise ValueError(f"env.mixture mixes 2-D and 3-D families: {[c.family for c in comps]}; one dimension only")
        if self.observer is not None:
            if dims == [3]:
                raise ValueError("env.observer is 2-D only; a mixture of 3-D families reads the env's own observation")
            obs = dict(self.observer)
            if "lags" in obs:
                obs["lags"] = tuple(obs["lags"])
            dataclass_from_mapping(ObserverConfig, obs, "env.observer")
            object.__setattr__(self, "observer", obs)
        elif dims == [2]:  # a 2-D mixture always uses the observer; a 3-D one the env's own observation
            object.__setattr__(self, "observer", {})
        require_choice("env.action", self.action, ACTIONS)
        require_cosine("env.path_agree", self.path_agree)
        object.__setattr__(self, "path_agree", float(self.path_agree))
        if self.action != "residual" and self.observer is not None:
            raise ValueError(
                f"env.action = {self.action!r} is for the env's own observation; this env uses the residual observer "
                "(a 2-D mixture always does): set env.observer.action instead"
            )
        if self.family:
            require_choice("env.family", self.family, family_names())
        require_int("env.n_worlds", self.n_worlds)
        require_choice("env.progress", self.progress, PROGRESS_MODES)
        require_positive("env.grid_cell", self.grid_cell)
        object.__setattr__(self, "overrides", dict(self.overrides))
        object.__setattr__(self, "family_params", dict(self.family_params))


@dataclass(frozen=True)
class PPOSection:
    """Stable-Baselines3 PPO hyper-parameters (same names as ``PPO(...)``), and the MLP's hidden sizes."""

    learning_rate: float = 3e-4
    n_steps: int = 64
    batch_size: int = 1024
    n_epochs: int = 5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    use_sde: bool = False
    sde_sample_freq: int = -1
    log_std_init: float = 0.0
    net_arch: tuple[int, ...] = (64, 64)
    #: Feed the network the goal's unit direction and log distance too (``training.features``).
    goal_features: bool = True
    #: The hidden layers' activation: ``tanh`` (SB3's default) or ``relu`` (``training.archive.ACTIVATIONS``).
    activation: str = "tanh"
    #: Standardise the residual observer's inputs by each column's mean and spread in DAgger's first iteration,
    #: fixed from then on and saved with the weights (``training.features.ObserverFeatures``).
    input_norm: bool = False

    def __post_init__(self) -> None:
        for name in ("learning_rate", "gamma", "gae_lambda", "clip_range", "max_grad_norm"):
            require_positive(f"ppo.{name}", getattr(self, name))
        for name in ("ent_coef", "vf_coef"):
            require_positive(f"ppo.{name}", getattr(self, name), allow_zero=True)
        for name in ("n_steps", "batch_size", "n_epochs"):
            require_int(f"ppo.{name}", getattr(self, name))
        if not self.gamma <= 1 or not self.gae_lambda <= 1:
            raise ValueError(f"ppo.gamma and ppo.gae_lambda must be <= 1, got {self.gamma}, {self.gae_lambda}")
        require_choice("ppo.activation", self.activation, ACTIVATIONS)
        arch = tuple(self.net_arch)
        for i, n in enumerate(arch):
            require_int(f"ppo.net_arch[{i}]", n)
        object.__setattr__(self, "net_arch", arch)


@dataclass(frozen=True)
class TrainSection:
    """Length, seed, checkpointing and CPU threads of a run; the backend (``sb3``: the batched core in one
    process; ``rllib``: RLlib PPO on Ray with ``env_runners`` sampling processes, ``training.rllib_backend``)."""

    total_steps: int = 3_000_000
    seed: int = 0
    checkpoint_every: int = 250_000
    threads: int = 1
    backend: str = "sb3"
    env_runners: int = 2
    #: Ray cluster to join with the rllib backend ("" = RAY_ADDRESS, else a local Ray).
    ray_address: str = ""

    def __post_init__(self) -> None:
        require_int("train.total_steps", self.total_steps, minimum=0)
        require_int("train.seed", self.seed, minimum=0)
        require_int("train.checkpoint_every", self.checkpoint_every)
        require_int("train.threads", self.threads)
        require_choice("train.backend", self.backend, BACKENDS)
        require_int("train.env_runners", self.env_runners, minimum=0)
        if not isinstance(self.ray_address, str):
            raise ValueError(f"train.ray_address must be a string, got {self.ray_address!r}")


@dataclass(frozen=True)
class EvalSection:
    """Held-out test seeds ``[test_seed, test_seed + episodes)``, validation seeds for picking the best
    checkpoint, and easy scenarios on which the residual must not do worse than the zero residual."""

    episodes: int = 200
    test_seed: int = 0
    validate_every: int = 250_000
    validation_episodes: int = 100
    validation_seed: int = 1_000_000
    keep: str = "best"
    easy: tuple[str, ...] = ("apf_vs_nf_a",)
    easy_episodes: int = 20
    #: Families also evaluated on the test seeds, with their default parameters (e.g. the pure trap "cup"
    #: when training on a mix), the training field and scenario overrides.
    families: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        require_int("eval.episodes", self.episodes)
        require_int("eval.test_seed", self.test_seed, minimum=0)
        require_int("eval.validate_every", self.validate_every, minimum=0)
        require_int("eval.validation_episodes", self.validation_episodes)
        require_int("eval.validation_seed", self.validation_seed, minimum=0)
        require_int("eval.easy_episodes", self.easy_episodes)
        require_choice("eval.keep", self.keep, KEEP_MODES)
        object.__setattr__(self, "easy", tuple(self.easy))
        object.__setattr__(self, "families", tuple(self.families))
        for name in self.families:
            require_choice("eval.families", name, family_names())
        test = range(self.test_seed, self.test_seed + self.episodes)
        val = range(self.validation_seed, self.validation_seed + self.validation_episodes)
        if max(test.stop, val.stop) > TRAIN_SEED_LOW:
            raise ValueError(f"eval seeds must stay below {TRAIN_SEED_LOW} (training draws its layouts above it)")
        if test.start < val.stop and val.start < test.stop:
            raise ValueError(f"eval test seeds {test} and validation seeds {val} overlap")


@dataclass(frozen=True)
class TrainConfig:
    """A whole run: ``[env]``, ``[imitation]`` (DAgger before PPO, off by default), ``[ppo]``, ``[train]``,
    ``[eval]``."""

    env: EnvSection = dc_field(default_factory=EnvSection)
    ppo: PPOSection = dc_field(default_factory=PPOSection)
    train: TrainSection = dc_field(default_factory=TrainSection)
    eval: EvalSection = dc_field(default_factory=EvalSection)
    imitation: ImitationSection = dc_field(default_factory=ImitationSection)

    def __post_init__(self) -> None:
        if self.imitation.teacher and self.train.backend != "sb3":
            raise ValueError(f"imitation runs with train.backend 'sb3' only, got {self.train.backend!r}")
        if self.ppo.activation != "tanh" and self.train.backend != "sb3":
            raise ValueError(f"ppo.activation = {self.ppo.activation!r} runs with train.backend 'sb3' only (RLlib's "
                             f"policies here are tanh), got {self.train.backend!r}")  # fmt: skip
        if self.env.mixture and self.train.backend != "sb3":
            raise ValueError(f"env.mixture runs with train.backend 'sb3' only (the RLlib env is one family or "
                             f"scenario), got {self.train.backend!r}")  # fmt: skip
        if self.env.action != "residual" and self.train.backend != "sb3":
            raise ValueError(f"env.action = {self.env.action!r} runs with train.backend 'sb3' only (the ParallelEnv's "
                             f"actions are residuals), got {self.train.backend!r}")  # fmt: skip
        if self.ppo.input_norm and not self.imitation.teacher:  # (imitation itself is refused off sb3, above)
            raise ValueError("ppo.input_norm takes its statistics from DAgger's first iteration: it needs "
                             "imitation.teacher")  # fmt: skip
        if self.train.total_steps == 0 and not self.imitation.teacher:
            raise ValueError("train.total_steps = 0 trains nothing: give a positive total_steps or imitation.teacher")


SECTIONS: dict[str, type] = {
    "env": EnvSection,
    "ppo": PPOSection,
    "train": TrainSection,
    "eval": EvalSection,
    "imitation": ImitationSection,
}


def config_from_mapping(data: Mapping[str, Any], where: str = "config") -> TrainConfig:
    """A validated ``TrainConfig`` from a parsed TOML mapping; unknown sections and keys raise ValueError."""
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ValueError(f"{where}: unknown section(s) {unknown}; known sections are {sorted(SECTIONS)}")
    parts = {}
    for name, cls in SECTIONS.items():
        table = dict(data.get(name, {}))
        for key, value in table.items():
            if isinstance(value, list):
                table[key] = tuple(value)
        parts[name] = dataclass_from_mapping(cls, table, f"{where} [{name}]")
    return TrainConfig(**parts)


def config_to_mapping(cfg: TrainConfig) -> dict[str, Any]:
    """A plain, TOML-serialisable mapping that loads back to an equal config."""

    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {k: plain(x) for k, x in v.items() if x is not None}
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        return v

    return {name: plain(dataclasses.asdict(getattr(cfg, name))) for name in SECTIONS}


def load_config(path: str | os.PathLike[str]) -> TrainConfig:
    """Load a training config TOML file; errors name the file, the section and the key."""
    return config_from_mapping(read_toml(path, "training config"), str(Path(path)))


def save_config(cfg: TrainConfig, path: str | os.PathLike[str]) -> None:
    """Save ``cfg`` as TOML, atomically."""
    import tomli_w

    atomic_write_text(path, tomli_w.dumps(config_to_mapping(cfg)))


def apply_sets(cfg: TrainConfig, sets: Sequence[str]) -> TrainConfig:
    """Apply ``section.key=value`` (or ``env.overrides.key=value``, ``env.family_params.key=value``)."""
    data = config_to_mapping(cfg)
    for text in sets:
        key, sep, value = text.partition("=")
        parts = key.strip().split(".")
        if not sep or len(parts) < 2 or not all(parts):
            raise ValueError(f"--set must look like section.key=value, got {text!r}")
        if parts[0] not in SECTIONS:
            raise ValueError(f"--set {key}: unknown section {parts[0]!r}; known sections are {sorted(SECTIONS)}")
        table = data[parts[0]]
        for depth, p in enumerate(parts[1:-1]):
            # Inside the free-form tables (scenario overrides, family parameters) sub-tables are created.
            if p not in table and depth >= 1 and parts[1] in ("overrides", "family_params"):
                table[p] = {}
            if not isinstance(table.get(p), dict):
                raise ValueError(f"--set {key}: {p!r} is not a table")
            table = table[p]
        table[parts[-1]] = parse_toml_value(value.strip())
        if parts[:2] == ["env", "family"]:
            data["env"]["scenario"] = ""
        if parts[:2] == ["env", "scenario"]:
            data["env"]["family"] = ""
    return config_from_mapping(data, "--set")
