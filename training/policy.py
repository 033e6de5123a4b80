"""A trained residual policy behind the evaluation's ``Policy`` interface (``baselines.policies``).

``load(path)`` reads an SB3 PPO model (``model.zip``, or a run folder holding one; or the policy export of an
RLlib checkpoint folder of ``swarm-train --backend rllib``) as data, never running code from the file
(``training.archive``, ``training.rllib_backend.load_policy``), and returns a
:class:`TrainedPolicy`: ``reset(env, seed)`` reads the env's action bounds, ``act(observations)`` maps
every live agent's observation to its residual u_i with one batched forward pass of the shared network.

Actions are the policy's *deterministic* output (the mean of its Gaussian) clipped to the env's action
box ``[-u_max, u_max]``: the Gaussian is unbounded, and SB3 clips the same way when it steps an env in
training, so clipping here is what the policy was trained with.

A model trained on the point model's observation also flies the quadrotor (``dynamics = "quadrotor"``), whose
rows are the point layout followed by attitude and body rates: it reads the point layout and its residual keeps
its meaning (a velocity added to the field's, which the drone's PD controller tracks).

A model on the env's own observation trained with ``env.action = "path"`` outputs a world-frame direction of
travel: :class:`PathPolicy` turns it into the residual by the teacher's rule (``training.path_residual``) on the
env's simulator, so it acts on the simulator's state too (a ``SimPolicy``); ``#path_agree=`` sets the rule's cosine.

A model trained with the residual observer (``training.observation``; its settings travel inside the
model) computes its own goal-frame sensors from the env's simulator (range scan, own history, neighbours)
and its actions are turned from the goal frame to the world's: :class:`SimActor` does this for B worlds of
a ``SwarmSim`` at once, and ``TrainedPolicy`` uses one on the env's simulator.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.spaces import ObservationLayout
from swarm_env.validation import require_cosine
from training.observation import ObserverConfig, ResidualObserver
from training.path_residual import AGREE, direction_residual

Obs = dict[str, NDArray[np.float32]]


def model_path(path: str | os.PathLike[str]) -> Path:
    """The model file of ``path``: the path itself, ``path + '.zip'``, or ``model.zip`` in a folder."""
    p = Path(path)
    for candidate in (p, p.with_name(p.name + ".zip"), p / "model.zip"):
        if candidate.is_file():
            return candidate
    raise ValueError(f"no trained model at {str(path)!r} (expected a .zip file or a folder with model.zip)")


def observer_of(model: Any) -> ObserverConfig | None:
    """The residual observer a model was trained with (None: it reads the env's own observation)."""
    # A PPO model keeps them in policy_kwargs, a bare ActorCriticPolicy (a model read as data) on itself.
    kwargs = getattr(model, "policy_kwargs", None) or {}
    extractor = kwargs.get("features_extractor_kwargs") or getattr(model, "features_extractor_kwargs", None) or {}
    settings = extractor.get("observer")
    return None if settings is None else ObserverConfig(**settings)


#: The model-path options that set the path rule or its opening: a path-action model's only.
PATH_OPTIONS = ("path_agree", "path_push", "sight", "opening")


class SimActor:
    """A residual-observer model acting on every agent of a ``SwarmSim`` (a ``baselines.policies.SimPolicy``):
    ``reset_sim(sim)`` after its reset, then ``act_sim(sim)`` once per step gives the residuals ``(B, N, 2)``
    (m/s, clipped to ``+-u_max``)."""

    def __init__(self, model: Any, observer: ObserverConfig, blank: tuple[str, ...] = ()) -> None:
        self.model = model
        self.config = observer
        #: Observation blocks shown empty to the model (``ResidualObserver.blank``): an input ablation.
        self.blank = tuple(blank)
        self.observer: ResidualObserver | None = None
        self._fresh = True

    def reset_sim(self, sim: Any) -> None:
        self.observer = ResidualObserver(self.config, sim.B, sim.N)
        self.observer.reset(sim)
        self._fresh = True

    def features(self, sim: Any) -> NDArray[np.float32]:
        """The step's observations ``(B N, obs_dim)``: the history updated with the last step, blanked blocks."""
        if self.observer is None:
            raise ValueError(f"{type(self).__name__}.act_sim called before reset_sim")
        if not self._fresh:
            self.observer.push(sim)
        self._fresh = False
        feats = self.observer.features(sim)
        if self.blank:
            feats = self.observer.blank(feats, self.blank)
        return feats.reshape(sim.B * sim.N, -1)

    def act_sim(self, sim: Any) -> NDArray[np.float64]:
        a, _ = self.model.predict(self.features(sim), deterministic=True)
        return self.observer.to_world(sim, np.asarray(a, float).reshape(sim.B, sim.N, 2))


class TrainedPolicy:
    """A PPO residual policy, deterministic, its actions clipped to the env's action bounds (module doc)."""

    def __init__(self, model: Any, name: str = "trained") -> None:
        # ``model``: anything with SB3's ``predict`` and spaces (an ``ActorCriticPolicy`` or a PPO model).
        self.model = model
        self.name = name
        self.obs_dim = int(model.observation_space.shape[0])
        #: The width of the env's rows (``reset``): wider than ``obs_dim`` where a point-model policy flies the
        #: quadrotor, whose rows append attitude and body rates to the point layout.
        self.env_obs_dim = self.obs_dim
        self.dim = int(model.action_space.shape[0])
        self.u_max = float(np.max(model.action_space.high))
        observer = observer_of(model)
        self.actor = None if observer is None else SimActor(model, observer)
        self._env: Any = None

    def reset(self, env: Any, seed: int | None) -> None:
        """Take the action bound of ``env`` (a ``SwarmEnv``) and check its observation layout matches."""
        cfg = env.config
        # Policies that act on the env's simulator (the observer's features, the path rule) find their rows here.
        self._env, self._rows = env, {a: i for i, a in enumerate(env.possible_agents)}
        if self.actor is not None:
            if cfg.dim != 2:
                raise ValueError(f"policy {self.name!r} is 2-D only; scenario {cfg.name!r} is {cfg.dim}-D")
            self.actor.reset_sim(env.sim)
            self.u_max = float(cfg.u_max)
            return
        self._fit_layout(cfg, int(env.observation_space(env.possible_agents[0]).shape[0]))

    def _fit_layout(self, cfg: Any, obs_dim: int) -> None:
        """Read rows of ``obs_dim`` columns of scenario ``cfg`` and its action bound; refuse a layout that differs."""
        # A point-model policy flies the quadrotor by the same velocity-level residual: it reads the point
        # layout, which the quadrotor's observation holds as its prefix, and leaves attitude and body rates unseen.
        point = ObservationLayout(cfg.dim, cfg.k_neighbors, cfg.k_obstacles).size
        if self.obs_dim not in (obs_dim, point) or cfg.dim != self.dim:
            raise ValueError(
                f"policy {self.name!r} was trained on observations of size {self.obs_dim} in {self.dim}-D; "
                f"scenario {cfg.name!r} gives {obs_dim} in {cfg.dim}-D (k_neighbors, k_obstacles and dim must match)"
            )
        self.env_obs_dim = obs_dim
        self.u_max = float(cfg.u_max)

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Residuals ``(M, dim)`` for observations ``(M, obs_dim)``, clipped to ``+-u_max``."""
        obs = np.asarray(obs, np.float32).reshape(-1, self.env_obs_dim)[:, : self.obs_dim]
        if obs.shape[0] == 0:
            return np.zeros((0, self.dim), np.float32)
        action, _ = self.model.predict(obs, deterministic=True)
        return np.clip(np.asarray(action, np.float32), -self.u_max, self.u_max)

    def act(self, observations: Obs) -> Obs:
        """Residuals ``(dim,)`` float32 for the agents in ``observations``, one batched forward pass."""
        if not observations:
            return {}
        names = list(observations)
        if self.actor is not None:
            return self._env_rows(self.actor.act_sim(self._env.sim), names)
        u = self.act_batch(np.stack([observations[a] for a in names]))
        return {a: u[k] for k, a in enumerate(names)}

    def _env_rows(self, u: NDArray[np.float64], names: list[str]) -> Obs:
        """The actions ``(dim,)`` float32 of the agents ``names`` from residuals ``(1, N, dim)`` of the env's world."""
        u = u[0].astype(np.float32)
        return {a: u[self._rows[a]] for a in names}


class PathPolicy(TrainedPolicy):
    """A model on the env's own observation whose outputs are world-frame directions of travel (``env.action =
    "path"``): the path rule (``training.path_residual``) with the field's cosine ``agree`` turns them into
    residuals on the simulator's state; also a ``SimPolicy`` on the batched core."""

    def __init__(self, model: Any, name: str = "trained", agree: float = AGREE) -> None:
        super().__init__(model, name)
        require_cosine("path_agree", agree)
        self.agree = float(agree)

    def reset_sim(self, sim: Any) -> None:
        """Check that the model reads the rows of ``sim`` (after its reset)."""
        self._fit_layout(sim.config, sim.obs_dim)

    def act_sim(self, sim: Any) -> NDArray[np.float64]:
        """Residuals ``(B, N, dim)`` for every agent of ``sim``, within ``+-u_max``."""
        obs = sim.observe().reshape(sim.B * sim.N, self.env_obs_dim)[:, : self.obs_dim]
        a, _ = self.model.predict(obs, deterministic=True)
        return direction_residual(sim, np.asarray(a, float).reshape(sim.B, sim.N, self.dim), self.agree)

    def act_batch(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        raise ValueError(f"policy {self.name!r} outputs directions of travel: it acts on the simulator (act_sim)")

    def act(self, observations: Obs) -> Obs:
        return self._env_rows(self.act_sim(self._env.sim), list(observations)) if observations else {}


class ObserverPolicy(TrainedPolicy):
    """A ``TrainedPolicy`` whose model reads the residual observer: also a ``SimPolicy`` on the batched core."""

    def reset_sim(self, sim: Any) -> None:
        """Start the observer's history on every world of ``sim`` (after ``sim.reset``)."""
        self.actor.reset_sim(sim)

    def act_sim(self, sim: Any) -> NDArray[np.float64]:
        """Residuals ``(B, N, 2)`` for every agent of ``sim``."""
        return self.actor.act_sim(sim)


def load(path: str | os.PathLike[str]) -> TrainedPolicy:
    """The trained policy saved at ``path`` (a model zip or a run/export folder; an RLlib checkpoint folder of
    ``swarm-train --backend rllib``, ``model/`` or its run folder), on the CPU, read as data: nothing in the file
    is run (``training.archive``); a refused or corrupt file raises ValueError. A path ending in
    ``#blank=rays+history`` shows those observer blocks empty to the model (an input ablation); ``parked``
    lets the rays pass the parked agents (``observer.parked``). ``#path_agree=1`` acts a path-action model by
    the path rule with that cosine (``observer.path_agree``), ``#path_push=corner`` with that push
    (``observer.path_push``), ``#sight=0.5`` leaves the field alone where the goal is in sight with that margin (m,
    ``observer.sight_margin``), ``#opening=tangent`` takes each episode's first direction by TangentBug's rule
    (``observer.opening``), ``#stand=0.2`` pushes an agent that moved less than 0.2 m over the history's longest
    lag along the nearest obstacle (``observer.stand_escape``), ``#release=0.5`` frees an agent from the sight gate
    where it stands within 0.5 m of its goal (``observer.sight_release``), ``#field=10`` looks every 10 steps which
    agents the field alone, imagined forward, brings home and leaves those to it (``observer.field_check``); the
    weights unchanged."""
    path, *options = str(path).split("#")
    settings = dict(o.partition("=")[::2] for o in options)
    unknown_options = sorted(set(settings) - {"blank", "stand", "release", "field", *PATH_OPTIONS})
    if unknown_options or any("=" not in o for o in options):
        raise ValueError(
            f"{path}: unknown model option(s) {options}; known are #blank=..., #path_agree=..., #path_push=..., "
            "#sight=..., #opening=..., #stand=..., #release=... and #field=..."
        )
    if len(settings) < len(options):
        raise ValueError(f"{path}: a model option is given twice in {options}")
    blank = settings.get("blank", "")
    for folder in (Path(path), Path(path) / "model"):
        if (folder / "rllib_checkpoint.json").is_file():
            from training.rllib_checkpoints import load_policy

            return TrainedPolicy(load_policy(folder), name=str(path))

    from training.archive import build_policy, read_archive

    file = model_path(path)
    archive = read_archive(file)
    model = build_policy(archive)
    observer = observer_of(model)
    if observer is None:
        if needs_observer := [o for o in ("blank", "stand", "release", "field") if o in settings]:
            raise ValueError(f"{file}: #{needs_observer[0]}= needs a model trained with the residual observer")
        if archive.spec.action != "path":
            if set(settings) & set(PATH_OPTIONS):
                raise ValueError(
                    f"{file}: #path_agree= / #path_push= / #sight= / #opening= need a path-action model; its action "
                    "is 'residual'"
                )
            return TrainedPolicy(model, name=str(path))
        if observer_only := sorted(set(settings) & {"path_push", "sight", "opening"}):
            raise ValueError(f"{file}: #{observer_only[0]}= is for a model on the residual observer")
        agree = _agree_option(settings, archive.spec.path_agree)
        name = str(path) if "path_agree" not in settings else f"{path} (path_agree {agree:g})"
        return PathPolicy(model, name=name, agree=agree)
    policy = ObserverPolicy(model, name=str(path))
    if (path_options := [o for o in PATH_OPTIONS if o in settings]) and observer.action != "path":
        raise ValueError(f"{file}: #{path_options[0]}= needs a path-action model; its action is {observer.action!r}")
    if "path_agree" in settings:
        agree = _agree_option(settings, observer.path_agree)
        policy.actor.config = observer = dataclasses.replace(observer, path_agree=agree)
        policy.name = f"{path} (path_agree {agree:g})"
    if "path_push" in settings:
        policy.actor.config = observer = dataclasses.replace(observer, path_push=settings["path_push"])
        policy.name = f"{policy.name} (path_push {observer.path_push})"
    if "opening" in settings:
        policy.actor.config = observer = dataclasses.replace(observer, opening=settings["opening"])
        policy.name = f"{policy.name} (opening {observer.opening})"
    for key, name, label in METRES_OPTIONS:
        if key in settings:
            policy.actor.config = observer = dataclasses.replace(observer, **{name: _metres_option(settings, key)})
            policy.name = f"{policy.name} ({label} {getattr(observer, name):g} m)"
    if "field" in settings:
        policy.actor.config = observer = dataclasses.replace(observer, field_check=_steps_option(settings, "field"))
        policy.name = f"{policy.name} (field check every {observer.field_check} steps)"
    if blank:
        names = tuple(blank.split("+"))
        hideable = observer.blank_names()
        unknown = sorted(set(names) - set(hideable))
        if unknown:
            raise ValueError(f"#blank=: unknown block(s) {unknown}; the model's observer has {sorted(hideable)}")
        if "parked" in names:  # not a block of its own: the rays that the parked agents stop, let through
            policy.actor.config = dataclasses.replace(observer, parked=False)
        policy.actor.blank = tuple(n for n in names if n != "parked")
        policy.name = f"{path} (blank {blank})"
    return policy


#: The model-path options that set an observer distance (m): the option, the ``ObserverConfig`` field, the label.
METRES_OPTIONS = (
    ("sight", "sight_margin", "sight"),
    ("stand", "stand_escape", "stand escape"),
    ("release", "sight_release", "sight release"),
)


def _metres_option(settings: dict[str, str], key: str) -> float:
    """The model-path option ``#key=`` as a distance (m); the observer settings it goes to check its sign."""
    try:
        return float(settings[key])
    except ValueError:
        raise ValueError(f"#{key}= must be a number (m), got {settings[key]!r}") from None


def _steps_option(settings: dict[str, str], key: str) -> int:
    """The model-path option ``#key=`` as a whole number of steps; the observer settings it goes to check its range."""
    try:
        return int(settings[key])
    except ValueError:
        raise ValueError(f"#{key}= must be a whole number of steps, got {settings[key]!r}") from None


def _agree_option(settings: dict[str, str], default: float) -> float:
    """The ``#path_agree=`` option of a model path as a number (``default`` without one); the policy or the observer
    settings it goes to check that it is a cosine."""
    if "path_agree" not in settings:
        return float(default)
    try:
        agree = float(settings["path_agree"])
    except ValueError:
        raise ValueError(f"#path_agree= must be a number, got {settings['path_agree']!r}") from None
    return agree
