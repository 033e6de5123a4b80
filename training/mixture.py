"""A seeded mixture of layout families as one SB3 ``VecEnv``: traps, clutter and swarms, two base fields.

Each component is a family (``training.families``) on a field with ``n_worlds`` worlds; it is split into
``splits`` simulators, each with its own field gains and ``u_max`` drawn from the stated ranges by a
generator seeded with ``mix_seed`` (a simulator's gains are fixed, its layouts redrawn at every reset).
All simulators share one observation (the residual observer, ``training.observation``, in 2-D; the env's own,
``observer = None``, in 3-D, where the observer does not go) and one action box (the largest ``u_max``), so one
policy trains on all of them: ``MixtureVecEnv`` concatenates their slots.

| field | randomised gains (uniform) |
| --- | --- |
| ``tapf`` | ``k_att`` in [0.3, 1.0], ``k_rep`` in [0.5, 2.0], ``d0`` in [0.7, 1.5], ``att_cap`` in ``gains.att_cap`` |
| ``hpf`` | ``k_att`` in [6, 15], ``k_rep`` in [0.5, 2.0], ``gamma`` in [1, 2], obstacles as boundary points |
| every field | ``u_max`` in ``gains.u_max`` |

``GainRanges`` (the config's ``env.gains``) holds the two ranges a config may widen: ``u_max`` (default
[1.0, 1.5] m/s) and the attraction's cap ``att_cap`` (default 2 m/s, above every ``u_max``: a residual cannot
climb out of a trap against it, so a start inside a trap is then a lost cause; a cap under ``u_max`` makes
those starts escapable). A range of one value draws no random number, so the defaults reproduce the draws
of configs written before the ranges existed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from swarm_env.validation import require_choice, require_int
from training.families import family_names, make_family
from training.observation import ObserverConfig
from training.path_residual import AGREE
from training.vec_env import SharedSlotsVecEnv, SwarmVecEnv

MIX_FIELDS = ("tapf", "hpf")


@dataclass(frozen=True)
class GainRanges:
    """The (low, high) ranges of ``u_max`` and of tapf's ``att_cap`` (m/s) every simulator of the mixture draws."""

    u_max: tuple[float, float] = (1.0, 1.5)
    att_cap: tuple[float, float] = (2.0, 2.0)

    def __post_init__(self) -> None:
        for name in ("u_max", "att_cap"):
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"gains.{name} must be [low, high], got {value!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"gains.{name} must be [low, high] with 0 < low <= high, got {value!r}")
            object.__setattr__(self, name, (lo, hi))

    @staticmethod
    def draw(lo_hi: tuple[float, float], rng: np.random.Generator) -> float:
        lo, hi = lo_hi
        return lo if lo == hi else float(rng.uniform(lo, hi))


@dataclass(frozen=True)
class Component:
    """One family of the mixture on one field, ``n_worlds`` worlds over ``splits`` gain draws."""

    family: str
    field: str = "tapf"
    n_worlds: int = 8
    splits: int = 2
    family_params: Mapping[str, Any] = dc_field(default_factory=dict)
    overrides: Mapping[str, Any] = dc_field(default_factory=dict)

    def __post_init__(self) -> None:
        require_choice("mixture.family", self.family, family_names())
        require_choice("mixture.field", self.field, MIX_FIELDS)
        require_int("mixture.n_worlds", self.n_worlds)
        require_int("mixture.splits", self.splits)
        if self.splits > self.n_worlds:
            raise ValueError(f"mixture.splits must be <= n_worlds, got {self.splits} > {self.n_worlds}")
        object.__setattr__(self, "family_params", dict(self.family_params))
        object.__setattr__(self, "overrides", dict(self.overrides))


def field_gains(field: str, rng: np.random.Generator, ranges: GainRanges | None = None) -> dict[str, Any]:
    """Scenario overrides of one gain draw of ``field`` (module doc's ranges), ``u_max`` included."""
    ranges = ranges or GainRanges()
    u = GainRanges.draw(ranges.u_max, rng)
    if field == "tapf":
        params = {
            "k_att": rng.uniform(0.3, 1.0),
            "k_rep": rng.uniform(0.5, 2.0),
            "d0": rng.uniform(0.7, 1.5),
            "att_cap": GainRanges.draw(ranges.att_cap, rng),
        }
    else:
        params = {
            "k_att": rng.uniform(6.0, 15.0),
            "k_rep": rng.uniform(0.5, 2.0),
            "gamma": rng.uniform(1.0, 2.0),
            "obstacle_points": "boundary",
        }
    return {
        "field": field,
        "u_max": u,
        "field_params": {k: (float(v) if not isinstance(v, str) else v) for k, v in params.items()},
    }


def default_field_overrides(field: str) -> dict[str, Any]:
    """The mid-range gains of ``field`` (for evaluation on a fixed field)."""
    if field == "tapf":
        return {"field": "tapf", "field_params": {"k_att": 0.5, "k_rep": 1.0, "d0": 1.0, "att_cap": 2.0}}
    return {"field": "hpf", "field_params": {"k_att": 10.0, "k_rep": 1.0, "gamma": 1.0, "obstacle_points": "boundary"}}


class MixtureVecEnv(SharedSlotsVecEnv):
    """The slots of several ``SwarmVecEnv`` (one per component split) side by side, one observation layout."""

    def __init__(
        self,
        components: Sequence[Component],
        observer: ObserverConfig | None,
        mix_seed: int = 0,
        grid_cell: float = 0.25,
        gains: GainRanges | None = None,
        action: str = "residual",
        path_agree: float = AGREE,
        progress: str = "geodesic",
    ) -> None:
        if not components:
            raise ValueError("mixture needs at least one component, got none")
        require_int("mix_seed", mix_seed, minimum=0)
        rng = np.random.default_rng(mix_seed)
        gains = gains or GainRanges()
        bound = gains.u_max[1]
        self.envs: list[SwarmVecEnv] = []
        self.labels: list[str] = []
        for comp in components:
            sizes = np.full(comp.splits, comp.n_worlds // comp.splits)
            sizes[: comp.n_worlds % comp.splits] += 1
            for size in sizes:
                over = {**field_gains(comp.field, rng, gains), **comp.overrides}
                scenario, sampler = make_family(comp.family, comp.family_params, **over)
                self.envs.append(
                    SwarmVecEnv(
                        scenario,
                        int(size),
                        sampler=sampler,
                        progress=progress,
                        grid_cell=grid_cell,
                        observer=observer,
                        action_bound=bound,
                        action=action,
                        path_agree=path_agree,
                    )
                )
                self.labels.append(f"{comp.family}/{comp.field}")
        bounds = sorted({float(e.config.u_max) for e in self.envs})
        if observer is None and len(bounds) > 1:
            raise ValueError(
                f"a mixture on the env's own observation needs one u_max (gains.u_max = [u, u]): the observation "
                f"does not show it, got {bounds}"
            )
        self.offsets = np.cumsum([0] + [e.num_envs for e in self.envs])
        first = self.envs[0]
        self.dim = first.dim
        super().__init__(int(self.offsets[-1]), first.observation_space, first.action_space)
        self.render_mode = None
        self._actions: NDArray[np.float64] | None = None

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed sub-env j with ``seed + 10007 j`` (fresh entropy for None)."""
        out: list[int | None] = []
        for j, env in enumerate(self.envs):
            out += env.seed(None if seed is None else int(seed) + 10007 * j)
        return out

    def reset(self) -> VecEnvObs:
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return np.concatenate([env.reset() for env in self.envs])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise ValueError("step_wait called without step_async")
        obs, rewards, dones, infos = [], [], [], []
        for j, env in enumerate(self.envs):
            env.step_async(self._actions[self.offsets[j] : self.offsets[j + 1]])
            o, r, d, i = env.step_wait()
            obs.append(o)
            rewards.append(r)
            dones.append(d)
            infos += i
        self._actions = None
        return np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones), infos
