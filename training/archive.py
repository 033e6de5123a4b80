"""Model archives (SB3 ``.zip``) read as data: loading a model runs no code from the file.

SB3's own ``load`` unpickles the archive's ``data`` entry (cloudpickle), so a crafted file runs arbitrary
code. Here nothing the archive brings is unpickled:

- the zip is opened by hand; members other than SB3's and ours, symlinked or directory members,
  duplicated names and oversized members are refused with a ``ValueError`` naming the file;
- ``data`` is parsed as JSON only for its plain values (step counters); its pickled entries are never
  unpickled, only read with ``pickletools``, and an entry that names any class or function other than
  those SB3 saves for this project's PPO (``KNOWN_GLOBALS``) is refused;
- the network sizes and spaces come from the ``swarm_apf.json`` entry the project writes into every
  archive, or, for archives made before it existed, from the run's ``config.toml`` and ``scenario.toml``
  beside the model (its folder or the run folder above ``checkpoints/``);
- ``policy.pth``, ``policy.optimizer.pth`` and ``pytorch_variables.pth`` are read with
  ``torch.load(..., weights_only=True)``, which accepts tensors and plain containers only, and checked
  against the network that the config builds.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import stat
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarm_env.fileio import atomic_write
from training.path_residual import ACTIONS, AGREE

#: Members SB3 writes, plus ours; anything else is refused.
SB3_MEMBERS = (
    "data",
    "policy.pth",
    "policy.optimizer.pth",
    "pytorch_variables.pth",
    "_stable_baselines3_version",
    "system_info.txt",
)
META = "swarm_apf.json"
MEMBERS = (*SB3_MEMBERS, META)
MAX_MEMBER_BYTES = 64 * 2**20
MAX_ARCHIVE_MEMBERS = len(MEMBERS)
#: ``data`` keys read back (plain JSON values); every other key, pickled or not, is ignored.
COUNTERS = ("num_timesteps", "_n_updates", "_episode_num")


#: The hidden layers' activation of a policy network, by name: SB3's default ``tanh`` (every archive without one), or
#: ``relu``.
ACTIVATIONS = ("tanh", "relu")


def activation_kwargs(name: str) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for the activation ``name`` (one of ``ACTIVATIONS``): none for tanh, SB3's default, so
    that the networks of earlier versions are built exactly as before."""
    import torch as th

    return {} if name == "tanh" else {"activation_fn": {"relu": th.nn.ReLU}[name]}


@dataclass(frozen=True)
class ModelSpec:
    """What rebuilds the policy network: observation size, action dimension and bound, and the PPO section's
    network keys (``training.train.PPOSection``)."""

    obs_dim: int
    dim: int
    u_max: float
    net_arch: tuple[int, ...]
    log_std_init: float
    goal_features: bool
    use_sde: bool = False
    #: The residual observer's settings (``training.observation.ObserverConfig`` as a plain mapping) of a model
    #: that reads the observer instead of the env's observation; None for the others.
    observer: Mapping[str, Any] | None = None
    #: The hidden layers' activation (``ACTIVATIONS``).
    activation: str = "tanh"
    #: The observer's inputs standardised by statistics saved with the weights (``training.features``).
    input_norm: bool = False
    #: What a model on the env's own observation outputs (``training.path_residual.ACTIONS``): the residual, or a
    #: world-frame direction of travel acted by the path rule with the field's cosine ``path_agree``. A model on
    #: the observer keeps ``residual`` here: its observer settings say it.
    action: str = "residual"
    path_agree: float = AGREE

    def __post_init__(self) -> None:
        from swarm_env.validation import require_choice, require_cosine, require_finite, require_int

        require_choice("activation", self.activation, ACTIVATIONS)
        require_choice("action", self.action, ACTIONS)
        require_cosine("path_agree", self.path_agree)
        object.__setattr__(self, "path_agree", float(self.path_agree))
        if self.action != "residual" and self.observer is not None:
            raise ValueError(f"action = {self.action!r} is for a model on the env's observation; its observer says it")

        require_int("obs_dim", self.obs_dim)
        if self.dim not in (2, 3) or isinstance(self.dim, bool):
            raise ValueError(f"dim must be 2 or 3, got {self.dim!r}")
        require_finite("u_max", self.u_max)
        require_finite("log_std_init", self.log_std_init)
        object.__setattr__(self, "net_arch", tuple(self.net_arch))
        for i, n in enumerate(self.net_arch):
            require_int(f"net_arch[{i}]", n)
        flags = (self.goal_features, self.use_sde, self.input_norm)
        if not all(isinstance(flag, bool) for flag in flags):
            raise ValueError(f"goal_features, use_sde, input_norm must be booleans, got {flags!r}")
        if self.input_norm and self.observer is None:
            raise ValueError("input_norm standardises the residual observer's inputs: it needs an observer")
        if self.observer is not None:
            from swarm_env.validation import dataclass_from_mapping
            from training.observation import ObserverConfig

            if not isinstance(self.observer, Mapping):
                raise ValueError(f"observer must be a table of observer settings, got {self.observer!r}")
            observer = dataclass_from_mapping(ObserverConfig, dict(self.observer), "observer")
            if observer.obs_dim != self.obs_dim:
                raise ValueError(f"observer gives {observer.obs_dim} inputs, the spec says obs_dim = {self.obs_dim}")
            object.__setattr__(self, "observer", dict(self.observer))


@dataclass
class Archive:
    """A model archive's contents: the spec, the counters and the run state (if any), the state dicts."""

    path: Path
    spec: ModelSpec
    counters: dict[str, int]
    state: dict[str, Any] | None
    policy: dict[str, Any]
    optimizer: dict[str, Any] | None
    extra: dict[str, Any]


def _fail(path: Path, why: str) -> ValueError:
    return ValueError(f"{path}: not a model archive this project writes ({why}); a model is loaded as data, not code")


def _members(path: Path) -> dict[str, bytes]:
    try:
        zf = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError) as err:
        raise _fail(path, f"not a zip file: {err}") from None
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_ARCHIVE_MEMBERS:
            raise _fail(path, f"{len(infos)} members, at most {MAX_ARCHIVE_MEMBERS} expected")
        names = [i.filename for i in infos]
        if len(set(names)) != len(names):
            raise _fail(path, f"duplicated member names in {names}")
        out = {}
        for info in infos:
            mode = info.external_attr >> 16
            if info.filename not in MEMBERS:
                raise _fail(path, f"unknown member {info.filename!r}; expected only {list(MEMBERS)}")
            if info.is_dir() or stat.S_ISLNK(mode) or (stat.S_IFMT(mode) not in (0, stat.S_IFREG)):
                raise _fail(path, f"member {info.filename!r} is not a regular file")
            if info.flag_bits & 0x1:
                raise _fail(path, f"member {info.filename!r} is encrypted")
            if info.file_size > MAX_MEMBER_BYTES:
                raise _fail(path, f"member {info.filename!r} has {info.file_size} bytes, at most {MAX_MEMBER_BYTES}")
            try:
                with zf.open(info) as fh:
                    blob = fh.read(MAX_MEMBER_BYTES + 1)
            except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError, EOFError) as err:
                raise _fail(path, f"member {info.filename!r} cannot be read: {err}") from None
            if len(blob) > MAX_MEMBER_BYTES:
                raise _fail(path, f"member {info.filename!r} is larger than it says")
            out[info.filename] = blob
    for name in ("data", "policy.pth"):
        if name not in out:
            raise _fail(path, f"member {name!r} is missing")
    return out


def _json(path: Path, name: str, blob: bytes) -> dict[str, Any]:
    try:
        value = json.loads(blob.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        raise _fail(path, f"member {name!r} is not JSON: {err}") from None
    if not isinstance(value, dict):
        raise _fail(path, f"member {name!r} is not a JSON object")
    return value


#: The classes and functions that SB3's ``data`` entry names when this project saves a PPO model; a pickled
#: entry that names anything else is not the project's (read statically, never unpickled).
KNOWN_GLOBALS = frozenset(
    {
        ("stable_baselines3.common.policies", "ActorCriticPolicy"),
        ("stable_baselines3.common.buffers", "RolloutBuffer"),
        ("stable_baselines3.common.utils", "FloatSchedule"),
        ("stable_baselines3.common.utils", "ConstantSchedule"),
        ("training.features", "GoalFeatures"),
        ("training.features", "ObserverFeatures"),
        ("gymnasium.spaces.box", "Box"),
        ("numpy", "dtype"),
        ("numpy", "ndarray"),
        ("numpy._core.numeric", "_frombuffer"),
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy.random._pickle", "__generator_ctor"),
        ("numpy.random._pickle", "__bit_generator_ctor"),
        ("numpy.random._pcg64", "PCG64"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
        ("numpy.random.bit_generator", "SeedSequence"),
        ("collections", "deque"),
        ("torch.nn.modules.activation", "Tanh"),
        ("torch.nn.modules.activation", "ReLU"),
        ("torch.optim.adam", "Adam"),
    }
)
_STRING_OPS = {"SHORT_BINUNICODE", "BINUNICODE", "BINUNICODE8", "UNICODE", "STRING", "BINSTRING", "SHORT_BINSTRING"}
_REFUSED_OPS = {"PERSID", "BINPERSID", "EXT1", "EXT2", "EXT4", "INST", "OBJ", "POP", "POP_MARK", "DUP"}


def pickle_globals(blob: bytes) -> list[tuple[str, str]]:
    """The (module, name) pairs a pickle would import, read with ``pickletools`` (nothing is unpickled);
    ValueError if it cannot be read statically (a name built at run time, persistent ids, extensions)."""
    import pickletools

    found: list[tuple[str, str]] = []
    memo: dict[int, str | None] = {}
    recent: list[str | None] = []  # the stack's top items while they are known strings
    try:
        for op, arg, _ in pickletools.genops(blob):
            name = op.name
            if name in _REFUSED_OPS:
                raise ValueError(f"opcode {name}")
            if name in _STRING_OPS:
                recent.append(arg if isinstance(arg, str) else None)
            elif name in ("BINGET", "LONG_BINGET", "GET"):
                recent.append(memo.get(int(arg)))
            elif name == "MEMOIZE":
                memo[len(memo)] = recent[-1] if recent else None
            elif name in ("BINPUT", "LONG_BINPUT", "PUT"):
                memo[int(arg)] = recent[-1] if recent else None
            elif name == "FRAME":
                pass
            elif name == "GLOBAL":
                module, _, attr = str(arg).partition(" ")
                found.append((module, attr))
                recent = []
            elif name == "STACK_GLOBAL":
                if len(recent) < 2 or recent[-1] is None or recent[-2] is None:
                    raise ValueError("a global whose name is not a literal")
                found.append((recent[-2], recent[-1]))
                recent = []
            else:
                recent = []
    except ValueError:
        raise
    except Exception as err:  # pickletools raises assorted errors on a truncated or corrupt stream
        raise ValueError(f"unreadable pickle ({type(err).__name__}: {err})") from None
    return found


def _check_data(path: Path, data: dict[str, Any]) -> None:
    """Refuse a ``data`` entry whose pickled values name anything but ``KNOWN_GLOBALS``."""
    import base64
    import binascii

    for key, value in data.items():
        if not (isinstance(value, dict) and ":serialized:" in value):
            continue
        try:
            blob = base64.b64decode(str(value[":serialized:"]), validate=True)
            names = pickle_globals(blob)
        except (binascii.Error, ValueError) as err:
            raise _fail(path, f"data entry {key!r} is not a pickle this project writes: {err}") from None
        unknown = [f"{m}.{n}" for m, n in names if (m, n) not in KNOWN_GLOBALS]
        if unknown:
            raise _fail(path, f"data entry {key!r} names {unknown[:3]}, which this project never saves")


def _weights(path: Path, name: str, blob: bytes) -> dict[str, Any]:
    import torch

    try:
        value = torch.load(io.BytesIO(blob), map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many kinds of error on a refused or corrupt pickle
        raise _fail(path, f"member {name!r} is not plain weights: {type(err).__name__}: {str(err)[:300]}") from None
    if not isinstance(value, dict):
        raise _fail(path, f"member {name!r} is not a state dict")
    return value


def _spec_beside(path: Path) -> ModelSpec:
    """The spec of an archive without ``swarm_apf.json``: from the run's config and scenario beside it."""
    from swarm_env.config import load_scenario_file
    from swarm_env.sim import SwarmSim
    from training.builders import observer_config
    from training.config import load_config

    for folder in (path.parent, path.parent.parent):
        config, scenario = folder / "config.toml", folder / "scenario.toml"
        if config.is_file() and scenario.is_file():
            train_cfg = load_config(config)
            ppo = train_cfg.ppo
            cfg = load_scenario_file(scenario)
            observer = observer_config(train_cfg.env)
            return ModelSpec(
                obs_dim=SwarmSim(cfg, 1).obs_dim if observer is None else observer.obs_dim,
                dim=cfg.dim,
                u_max=float(cfg.u_max),
                net_arch=ppo.net_arch,
                log_std_init=float(ppo.log_std_init),
                goal_features=ppo.goal_features,
                use_sde=ppo.use_sde,
                observer=None if observer is None else observer.to_mapping(),
                activation=ppo.activation,
                input_norm=ppo.input_norm,
                action=train_cfg.env.action,
                path_agree=train_cfg.env.path_agree,
            )
    raise _fail(path, f"no {META} entry and no config.toml with scenario.toml beside it")


def read_archive(path: str | os.PathLike[str]) -> Archive:
    """The archive at ``path``, read without running any of its code (module doc); ValueError if refused."""
    path = Path(path)
    members = _members(path)
    data = _json(path, "data", members["data"])
    _check_data(path, data)
    meta = _json(path, META, members[META]) if META in members else None
    if meta is not None:
        try:
            spec = ModelSpec(**meta["spec"])
        except (KeyError, TypeError, ValueError) as err:
            raise _fail(path, f"{META} has no valid spec: {err}") from None
        counters_src: Mapping[str, Any] = meta.get("counters", {})
        state = meta.get("state")
        if state is not None and not isinstance(state, dict):
            raise _fail(path, f"{META} state is not an object")
    else:
        spec, counters_src, state = _spec_beside(path), data, None
    counters = {}
    for key in COUNTERS:
        value = counters_src.get(key, 0)
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise _fail(path, f"{key} must be a non-negative integer, got {value!r}")
        counters[key] = value
    policy = _weights(path, "policy.pth", members["policy.pth"])
    optimizer = (
        _weights(path, "policy.optimizer.pth", members["policy.optimizer.pth"])
        if ("policy.optimizer.pth" in members)
        else None
    )
    extra = (
        _weights(path, "pytorch_variables.pth", members["pytorch_variables.pth"])
        if ("pytorch_variables.pth" in members)
        else {}
    )
    return Archive(path, spec, counters, state, policy, optimizer, extra)


def spaces(spec: ModelSpec) -> tuple[Any, Any]:
    """The observation and action spaces of ``spec`` (those of ``training.vec_env.SwarmVecEnv``)."""
    import gymnasium
    import numpy as np

    u = np.float32(spec.u_max)
    return (
        gymnasium.spaces.Box(-np.inf, np.inf, (spec.obs_dim,), np.float32),
        gymnasium.spaces.Box(-u, u, (spec.dim,), np.float32),
    )


def policy_kwargs(spec: ModelSpec) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` for the network of ``spec``."""
    kwargs: dict[str, Any] = {"net_arch": list(spec.net_arch), "log_std_init": spec.log_std_init}
    kwargs.update(activation_kwargs(spec.activation))
    if spec.observer is not None:
        from training.features import ObserverFeatures

        kwargs.update(
            features_extractor_class=ObserverFeatures,
            features_extractor_kwargs={"observer": spec.observer, "input_norm": spec.input_norm},
        )
    elif spec.goal_features:
        from training.features import GoalFeatures

        kwargs.update(features_extractor_class=GoalFeatures, features_extractor_kwargs={"dim": spec.dim})
    return kwargs


def load_weights(module: Any, state: dict[str, Any], path: Path, what: str) -> None:
    """``module.load_state_dict(state)`` with every mismatch (names, shapes) a ValueError naming ``path``."""
    try:
        module.load_state_dict(state)
    except (RuntimeError, ValueError, KeyError, TypeError) as err:
        raise _fail(path, f"{what} does not fit the network of its config: {str(err)[:300]}") from None


def build_policy(archive: Archive) -> Any:
    """The SB3 ``ActorCriticPolicy`` of ``archive``, its weights loaded, in eval mode on the CPU."""
    from stable_baselines3.common.policies import ActorCriticPolicy

    obs_space, act_space = spaces(archive.spec)
    policy = ActorCriticPolicy(
        obs_space, act_space, lambda _: 0.0, use_sde=archive.spec.use_sde, **policy_kwargs(archive.spec)
    )
    load_weights(policy, archive.policy, archive.path, "policy.pth")
    policy.set_training_mode(False)
    return policy


def restore_model(model: Any, archive: Archive) -> None:
    """Put ``archive``'s weights, optimizer state and step counters into ``model`` (a PPO built from the run's
    own config); ValueError if they do not fit."""
    obs_space, act_space = spaces(archive.spec)
    if model.observation_space.shape != obs_space.shape or model.action_space.shape != act_space.shape:
        raise _fail(archive.path, "its spaces differ from the run's")
    load_weights(model.policy, archive.policy, archive.path, "policy.pth")
    if archive.optimizer is None:
        raise _fail(archive.path, "member 'policy.optimizer.pth' is missing")
    load_weights(model.policy.optimizer, archive.optimizer, archive.path, "policy.optimizer.pth")
    for key, value in archive.counters.items():
        setattr(model, key, value)


def save_model(
    model: Any,
    path: str | os.PathLike[str],
    spec: ModelSpec,
    state: dict[str, Any] | None = None,
    root: str | os.PathLike[str] | None = None,
) -> None:
    """``model.save`` plus the ``swarm_apf.json`` entry (spec, counters, optional run ``state``), written as one
    atomic file: a checkpoint's model and state can never be out of step."""
    buf = io.BytesIO()
    model.save(buf)
    meta = {
        "spec": dataclasses.asdict(spec),
        "counters": {key: int(getattr(model, key)) for key in COUNTERS},
        "state": state,
    }
    with zipfile.ZipFile(buf, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(META, json.dumps(meta, allow_nan=True))
    atomic_write(path, buf.getvalue(), root)
