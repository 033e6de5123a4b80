"""An SB3 ``VecEnv`` driven directly by the batched core: every agent of every world is one slot.

Slot ``k`` is agent ``k % N`` of world ``k // N`` of one ``SwarmSim`` with B worlds, so ``num_envs = B N``
and one ``step`` advances all worlds with one vectorised ``SwarmSim.step`` (no Python loop over agents).
One shared policy acts for every slot (parameter sharing).

| | |
| --- | --- |
| Observation | ``SwarmSim.observe()`` of the slot's agent, ``(obs_dim,)`` float32 (layout in ``SwarmEnv``) |
| Action | the residual u_i, ``Box(-u_max, u_max, (dim,))``; clipped to the box before the step (with |
| | ``action="path"``: a direction of travel, turned into u_i by the path rule, ``training.path_residual``) |
| Reward | the scenario's reward (``RewardWeights``); with ``progress="geodesic"`` its progress term is the |
| | decrease of the shortest-path distance round the obstacles (``training.geodesic``), not the straight one |

Episode semantics, as SB3 expects them (``DummyVecEnv`` of a gymnasium env):

- A slot's episode *terminates* when its agent arrives: ``done`` with ``info["terminal_observation"]``,
  ``info["TimeLimit.truncated"] = False``, ``info["is_success"] = True`` and ``info["episode"]``.
- A slot's episode is *truncated* when its world reaches the horizon: ``done``,
  ``TimeLimit.truncated = True`` (PPO bootstraps from the terminal observation), ``is_success = False``.
- An arrived agent stays in its world as a stationary obstacle until the world resets (when all its
  agents have arrived, or at the horizon). Meanwhile its slot *idles*: it returns the arrived agent's
  observation with reward 0 and ``done = False``, its actions are ignored, and when the world resets the
  idle stretch ends as one more terminated pseudo-episode (``done``, ``TimeLimit.truncated = False``,
  no ``episode``/``is_success`` info). So the idle observations get value target 0 exactly, nothing
  bootstraps across the arrival, and SB3's episode statistics count only real episodes. With one agent
  per world there is no idling: the world resets as its agent arrives.
- Auto-reset: a finished world is reset inside ``step_wait``; the returned observation is the new
  episode's first one.

Seeding: ``seed(s)`` (called by ``PPO(seed=s)``) makes the next ``reset()`` seed world w's generator
with ``s + w``, as ``DummyVecEnv`` seeds its env w; each world then draws every layout seed from its own
generator, in ``[world_seed_low, 2**63)``. The default ``world_seed_low = 2**32`` keeps training layouts
disjoint from the held-out evaluation seeds, which are below ``2**32`` (``training.evaluation``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from swarm_env.config import ScenarioConfig
from swarm_env.sim import LayoutSampler, SwarmSim
from swarm_env.validation import require_choice, require_cosine, require_positive
from training.geodesic import GeodesicMaps
from training.observation import ObserverConfig, ResidualObserver
from training.path_residual import ACTIONS, AGREE, direction_residual

#: Training layouts are drawn from seeds at or above this; held-out evaluation seeds lie below it.
TRAIN_SEED_LOW = 2**32
PROGRESS_MODES = ("geodesic", "euclidean")


class SharedSlotsVecEnv(VecEnv):
    """The parts of SB3's ``VecEnv`` interface for a VecEnv whose slots share one object (a batched
    simulator): attributes and methods are this object's, asked once per slot; nothing is wrapped or drawn."""

    def close(self) -> None:
        return None

    def _indices(self, indices: VecEnvIndices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of this VecEnv, once per slot (all slots share one simulator)."""
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of this VecEnv (shared by every slot)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any):
        """Call a method of this VecEnv once per slot."""
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


class SwarmVecEnv(SharedSlotsVecEnv):
    """B worlds x N agents of one scenario (or layout family) as ``B N`` SB3 slots (see the module doc).

    Args:
        config: the scenario (for a family, any layout of it: its counts and dynamics are used).
        n_worlds: B.
        sampler: optional layout family, drawn at every world reset.
        progress: ``"geodesic"`` (shortest path around obstacles) or ``"euclidean"`` (the core's reward).
        grid_cell: geodesic grid cell side, m.
        world_seed_low: lower bound of the layout seeds drawn at resets.
        observer: optional ``training.observation.ObserverConfig``: slots then see the residual observer's
            goal-frame observation instead of the env's, and actions are read in the goal frame (clipped to
            the scenario's ``u_max`` per axis after the turn).
        action_bound: the action box's bound with an observer (default the scenario's ``u_max``); a mixture
            of scenarios with different ``u_max`` shares the largest.
        action: without an observer, what the actions are (``training.path_residual.ACTIONS``): ``residual``
            (u itself) or ``path``, a world-frame direction of travel that the path rule turns into the residual
            (``direction_residual``, with the field's cosine ``path_agree``); an observer says it itself.
    """

    def __init__(
        self,
        config: ScenarioConfig,
        n_worlds: int,
        sampler: LayoutSampler | None = None,
        progress: str = "geodesic",
        grid_cell: float = 0.2,
        world_seed_low: int = TRAIN_SEED_LOW,
        observer: ObserverConfig | None = None,
        action_bound: float | None = None,
        action: str = "residual",
        path_agree: float = AGREE,
    ) -> None:
        require_choice("progress", progress, PROGRESS_MODES)
        require_choice("action", action, ACTIONS)
        require_cosine("path_agree", path_agree)
        if observer is not None and action != "residual":
            raise ValueError(
                f"action = {action!r} is for the env's own observation; with an observer set observer.action"
            )
        self.action, self.path_agree = action, float(path_agree)
        require_positive("grid_cell", grid_cell)
        if not isinstance(world_seed_low, int) or not 0 <= world_seed_low < 2**62:
            raise ValueError(f"world_seed_low must be an integer in [0, 2**62), got {world_seed_low!r}")
        if progress == "geodesic" and config.target_path.kind != "static":
            raise ValueError(
                "progress='geodesic' needs static goals (no moving target_path); "
                f"scenario {config.name!r} has target_path {config.target_path.kind!r}; use progress='euclidean'"
            )
        self.config = config
        self.sim = SwarmSim(config, n_worlds, sampler=sampler)
        self.B, self.N, self.dim = self.sim.B, self.sim.N, self.sim.dim
        self.progress = progress
        self.world_seed_low = world_seed_low
        self.render_mode = None
        self.observer = None if observer is None else ResidualObserver(observer, self.B, self.N)
        if action_bound is not None:
            require_positive("action_bound", action_bound)
        u = np.float32(config.u_max if action_bound is None or observer is None else action_bound)
        obs_dim = self.sim.obs_dim if observer is None else observer.obs_dim
        super().__init__(
            self.B * self.N,
            gymnasium.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32),
            gymnasium.spaces.Box(-u, u, (self.dim,), np.float32),
        )
        self.geo = (
            GeodesicMaps(self.sim.low, self.sim.high, grid_cell, config.agent_radius, self.B, self.N)
            if progress == "geodesic"
            else None
        )
        self._pending_seed: int | None = None
        self._rngs: list[np.random.Generator] | None = None
        self._actions: NDArray[np.float64] | None = None
        self._geo_prev = np.zeros((self.B, self.N))
        self._ep_return = np.zeros((self.B, self.N))
        self._ep_len = np.zeros((self.B, self.N), np.int64)
        self._t0 = time.perf_counter()
        #: Layout seeds each world has drawn so far (for checks that training never saw a held-out seed).
        self.world_seeds_used: list[int] = []
        #: Called with the worlds' indices after they reset (e.g. a teacher's maps, ``training.imitation``).
        self.reset_hooks: list[Callable[[NDArray[np.intp]], None]] = []

    @property
    def path_action(self) -> bool:
        """Whether the actions are directions of travel (the observer's or the env's ``action = "path"``)."""
        return self.action == "path" or (self.observer is not None and self.observer.config.action == "path")

    def set_path_agree(self, agree: float) -> float:
        """Act by the path rule with the field's cosine ``agree`` from now on; returns the cosine it replaces."""
        if not self.path_action:
            raise ValueError("set_path_agree needs path actions (observer.action or action = 'path')")
        if self.observer is None:
            before, self.path_agree = self.path_agree, float(agree)
            return before
        return self._swap_observer("path_agree", float(agree))

    def set_opening(self, opening: str) -> str:
        """Open every episode by ``opening`` (``observer.opening``) from now on; returns the one it replaces."""
        if self.observer is None:
            raise ValueError("set_opening needs the residual observer")
        return self._swap_observer("opening", opening)

    def set_sight_margin(self, margin: float) -> float:
        """Gate the residual by ``margin`` (m, ``observer.sight_margin``; 0 off) from now on; returns the one it
        replaces."""
        if self.observer is None or not self.path_action:
            raise ValueError("set_sight_margin needs the residual observer with action = 'path'")
        return self._swap_observer("sight_margin", float(margin))

    def set_stand_escape(self, reach: float) -> float:
        """Push agents that moved less than ``reach`` m over the longest lag (``observer.stand_escape``; 0 off)
        from now on; returns the one it replaces."""
        if self.observer is None:
            raise ValueError("set_stand_escape needs the residual observer")
        return self._swap_observer("stand_escape", float(reach))

    def set_field_check(self, every: int) -> int:
        """Every ``every`` steps, leave the agents the field alone brings home to the field (``observer.field_check``;
        0 off) from now on; returns the one it replaces."""
        if self.observer is None:
            raise ValueError("set_field_check needs the residual observer")
        return self._swap_observer("field_check", every)

    def _swap_observer(self, name: str, value: Any) -> Any:
        """Set the observer's setting ``name`` to ``value``; returns the value it replaces."""
        before = getattr(self.observer.config, name)
        self.observer.config = dataclasses.replace(self.observer.config, **{name: value})
        return before

    # -- seeding and resets ----------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next ``reset()``: world w's generator gets ``seed + w`` (fresh entropy for None)."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._pending_seed = int(seed)
        return [self._pending_seed + w for w in range(self.B) for _ in range(self.N)]

    def _draw_seeds(self, worlds: NDArray[np.intp]) -> list[int]:
        assert self._rngs is not None
        seeds = [int(self._rngs[w].integers(self.world_seed_low, 2**63)) for w in worlds]
        self.world_seeds_used.extend(seeds)
        return seeds

    def _reset_worlds(self, worlds: NDArray[np.intp]) -> None:
        self.sim.reset(self._draw_seeds(worlds), worlds)
        if self.geo is not None:
            area = self.config.target_area
            if area is not None and area.mode == "edge":
                # Each agent's point of the edge slides as it moves: progress is towards the area's boundary.
                centres = np.broadcast_to(self.sim.area_center[:, None, :], self.sim.goal.shape)
                self.geo.update(worlds, self.sim.obstacles, centres, self.sim.area_half)
            else:
                self.geo.update(worlds, self.sim.obstacles, self.sim.goal)
            self._geo_prev[worlds] = self.geo.distance(self.sim.pos)[worlds]
        self._ep_return[worlds] = 0.0
        self._ep_len[worlds] = 0
        if self.observer is not None:
            self.observer.reset(self.sim, worlds)
        for hook in self.reset_hooks:
            hook(worlds)

    def _observe(self) -> NDArray[np.float32]:
        obs = self.sim.observe() if self.observer is None else self.observer.features(self.sim)
        return obs.reshape(self.num_envs, -1)

    def reset(self) -> VecEnvObs:
        if self._pending_seed is not None or self._rngs is None:
            base = self._pending_seed
            self._rngs = [np.random.default_rng(None if base is None else base + w) for w in range(self.B)]
            self._pending_seed = None
        self._reset_worlds(np.arange(self.B))
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._observe()

    # -- stepping --------------------------------------------------------------------------------------
    def step_async(self, actions: np.ndarray) -> None:
        a = np.asarray(actions, dtype=np.float64)
        if a.shape not in ((self.num_envs, self.dim), (self.num_envs * self.dim,)):
            raise ValueError(f"actions must have shape {(self.num_envs, self.dim)}, got {a.shape}")
        self._actions = a.reshape(self.B, self.N, self.dim)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise ValueError("step_wait called without step_async")
        if self._rngs is None:
            raise ValueError("step called before reset")
        sim, cfg = self.sim, self.config
        u = self._actions
        self._actions = None
        if self.observer is not None or self.action == "path":  # actions that are not yet the world's residuals
            bound = float(self.action_space.high[0]) * (1 + 1e-6)
            if not np.all(np.isfinite(u) & (np.abs(u) <= bound)):
                raise ValueError(f"actions must be finite and within +-{bound:g}")
            if self.observer is not None:
                u = self.observer.to_world(sim, u)
            else:
                u = direction_residual(sim, u, self.path_agree)
        # SB3 clips to the action space before stepping; anything else out of bounds is the caller's bug.
        bad = ~np.all(np.isfinite(u) & (np.abs(u) <= cfg.u_max * (1 + 1e-6)), axis=-1)
        if np.any(bad):
            b, i = np.argwhere(bad)[0]
            raise ValueError(
                f"action of slot {b * self.N + i} (world {b}, agent {i}) = {u[b, i]} is not finite or "
                f"outside +-u_max = {cfg.u_max}"
            )
        moving = ~sim.arrived
        res = sim.step(u)
        reward = res.reward
        if self.geo is not None:
            # Swap the core's straight-line progress term for the geodesic one.
            geo_now = self.geo.distance(sim.pos)
            geodesic = np.where(moving, self._geo_prev - geo_now, 0.0)
            reward = reward + cfg.reward.progress * (geodesic - res.progress)
            self._geo_prev = geo_now
        if self.observer is not None:
            self.observer.push(sim)
        flat_obs = self._observe()
        self._ep_return += np.where(moving, reward, 0.0)
        self._ep_len += moving
        world_done = res.truncated | np.all(sim.arrived, axis=1)
        arrived_now = res.arrived_now
        timed_out = moving & ~arrived_now & res.truncated[:, None]
        idle_end = ~moving & world_done[:, None]
        done = arrived_now | timed_out | idle_end
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        elapsed = round(time.perf_counter() - self._t0, 6)
        for k in np.flatnonzero(done.reshape(-1)):
            b, i = divmod(int(k), self.N)
            info = infos[k]
            info["terminal_observation"] = flat_obs[k].copy()
            info["TimeLimit.truncated"] = bool(timed_out[b, i])
            if not idle_end[b, i]:
                info["is_success"] = bool(arrived_now[b, i])
                info["episode"] = {"r": float(self._ep_return[b, i]), "l": int(self._ep_len[b, i]), "t": elapsed}
        worlds = np.flatnonzero(world_done)
        if worlds.size:
            self._reset_worlds(worlds)
            flat_obs = self._observe()
        rewards = np.where(moving, reward, 0.0).reshape(-1).astype(np.float32)
        return flat_obs, rewards, done.reshape(-1), infos
