"""The symmetries of a cube-shaped world acting on the env's own observation and action.

Turning a whole world by a signed permutation of the axes about the domain's centre (an axis swapped with
another, or flipped) maps the world onto another world of the same kind when the domain is a cube and the
field, the walls and the action box (``+-u_max`` per axis) treat every axis alike. Every vector of the env's
own observation (the scaled position, the velocity, the offset to the goal, the field's force, the neighbour
and obstacle offsets) turns with it, the masks do not, and the residual turns as a vector. A label learned in
one orientation is then a label in all ``2^d d!`` of them (48 in 3-D): the 3-D residual, which reads
world-frame vectors (the residual observer's goal frame is 2-D only), learns them from each of its samples.

The goal frame of the residual observer (``training.observation``) takes rotations out but not reflections:
mirroring the world across the line from the agent to its goal flips every across-the-goal component and
reverses the range scan's ray order. ``mirror`` turns the observer's samples by that group of two.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.spaces import ObservationLayout
from training.observation import VELOCITY_COLUMNS, ObserverConfig

#: Choices of ``imitation.symmetry``: none, the cube's signed axis permutations (the env's own observation),
#: or the mirror across the goal direction (the residual observer's goal frame).
SYMMETRIES = ("", "cube", "mirror")


def signed_permutations(dim: int) -> tuple[NDArray[np.intp], NDArray[np.float32]]:
    """The ``2^dim dim!`` signed permutations of the axes as ``perm`` ``(G, dim)`` and ``sign`` ``(G, dim)``:
    element g turns a vector v into ``(R_g v)_i = sign[g, i] v[perm[g, i]]``; element 0 is the identity."""
    perms = list(itertools.permutations(range(dim)))
    signs = list(itertools.product((1.0, -1.0), repeat=dim))
    pairs = [(p, s) for p in perms for s in signs]
    return np.array([p for p, _ in pairs], np.intp), np.array([s for _, s in pairs], np.float32)


def vector_starts(layout: ObservationLayout) -> list[int]:
    """First column of every ``dim``-vector of the env's observation ``layout`` (the rest are masks)."""
    if layout.quadrotor:
        raise ValueError("imitation.symmetry: a quadrotor's attitude and body rates do not turn as vectors")
    d = layout.dim
    starts = [layout.position.start, layout.velocity.start, layout.to_goal.start, layout.force.start]
    starts += [layout.neighbours.start + d * j for j in range(layout.k)]
    return starts + [layout.obstacles.start + d * j for j in range(layout.m)]


@dataclass(frozen=True)
class Turns:
    """Every signed permutation as column maps: turned ``x[:, j] = obs_sign[g, j] x[:, obs_index[g, j]]`` for
    observations ``(M, obs_dim)``, and ``act_index``/``act_sign`` the same for actions ``(M, dim)``."""

    obs_index: NDArray[np.intp]
    obs_sign: NDArray[np.float32]
    act_index: NDArray[np.intp]
    act_sign: NDArray[np.float32]

    @classmethod
    def of(cls, layout: ObservationLayout) -> Turns:
        perm, sign = signed_permutations(layout.dim)
        obs_index = np.tile(np.arange(layout.size), (len(perm), 1))
        obs_sign = np.ones((len(perm), layout.size), np.float32)
        for start in vector_starts(layout):
            obs_index[:, start : start + layout.dim] = start + perm
            obs_sign[:, start : start + layout.dim] = sign
        return cls(obs_index, obs_sign, perm, sign)

    @classmethod
    def mirror(cls, config: ObserverConfig) -> Turns:
        """The identity and the mirror across the goal direction for the residual observer ``config``: the
        across components (odd columns of each 2-vector) flip, ray ``k`` swaps with ray ``-k``."""
        size = config.obs_dim
        index = np.tile(np.arange(size), (2, 1))
        sign = np.ones((2, size), np.float32)
        # Column 3: the field block's across component (goal 0-1, field along / across / magnitude 2-4).
        across = [3] + ([VELOCITY_COLUMNS.start + 1] if config.velocity else [])
        blocks = config.blocks()
        if "rays" in blocks:
            rays = blocks["rays"]
            index[1, rays] = rays.start + (-np.arange(config.n_rays)) % config.n_rays
        if "history" in blocks:
            across += list(range(blocks["history"].start + 1, blocks["history"].stop - 1, 2))
        if "neighbors" in blocks:
            start = blocks["neighbors"].start
            across += list(range(start + 1, start + 2 * config.k_neighbors, 2))
        sign[1, across] = -1.0
        act_index = np.tile(np.arange(2), (2, 1))
        act_sign = np.array([[1.0, 1.0], [1.0, -1.0]], np.float32)
        return cls(index, sign, act_index, act_sign)

    def __len__(self) -> int:
        return len(self.act_index)

    def observations(self, x: NDArray[np.float32], g: NDArray[np.intp]) -> NDArray[np.float32]:
        """Observations ``(M, obs_dim)`` turned by elements ``g`` ``(M,)`` (numpy)."""
        return np.take_along_axis(x, self.obs_index[g], axis=1) * self.obs_sign[g]

    def actions(self, a: NDArray[np.float32], g: NDArray[np.intp]) -> NDArray[np.float32]:
        """Actions (or any world vectors) ``(M, dim)`` turned by elements ``g`` ``(M,)`` (numpy)."""
        return np.take_along_axis(a, self.act_index[g], axis=1) * self.act_sign[g]

    def torch(self) -> dict[str, Any]:
        """The four maps as torch tensors, for turning batches inside the fit."""
        import torch as th

        return {name: th.as_tensor(getattr(self, name)) for name in ("obs_index", "obs_sign", "act_index", "act_sign")}


def symmetry_turns(name: str, envs: list[Any]) -> Turns | None:
    """The turns of ``imitation.symmetry`` ``name`` for ``envs`` (None for ``""``)."""
    if name == "cube":
        return cube_turns(envs)
    if name == "mirror":
        return mirror_turns(envs)
    return None


def mirror_turns(envs: list[Any]) -> Turns:
    """The mirror of the residual observer shared by ``envs``; a ValueError where there is none to mirror: no
    observer, the ``heading`` block (the world's axes break the mirror), observers that differ."""
    configs = set()
    for env in envs:
        if env.observer is None:
            raise ValueError(
                "imitation.symmetry = 'mirror' needs the residual observer's goal frame (env.observer); the env's "
                "own world-frame observation turns by imitation.symmetry = 'cube'"
            )
        config = env.observer.config
        if config.heading:
            raise ValueError(
                "imitation.symmetry = 'mirror': observer.heading shows the world's axes, which the mirror does not "
                "turn; switch it off"
            )
        configs.add(config)
    if len(configs) != 1:
        raise ValueError(f"imitation.symmetry: the envs' observers differ: {sorted(map(str, configs))}")
    return Turns.mirror(configs.pop())


def cube_turns(envs: list[Any]) -> Turns:
    """The turns of the env's own observation shared by ``envs`` (``SwarmVecEnv``); a ValueError naming what
    breaks the symmetry: the residual observer, a domain that is not a cube, differing layouts."""
    layouts = set()
    for env in envs:
        sim = env.sim
        cfg = sim.config
        if env.observer is not None:
            raise ValueError(
                "imitation.symmetry = 'cube' needs the env's own observation: the residual observer's goal frame "
                "already takes the orientation out"
            )
        span = np.asarray(cfg.domain_high, float) - np.asarray(cfg.domain_low, float)
        if not np.allclose(span, span[0], rtol=1e-12, atol=0.0):
            raise ValueError(
                f"imitation.symmetry = 'cube' needs a cube-shaped domain (equal sides), scenario {cfg.name!r} "
                f"spans {tuple(float(s) for s in span)}"
            )
        layouts.add(sim.layout)
    if len(layouts) != 1:
        raise ValueError(f"imitation.symmetry: the envs' observation layouts differ: {sorted(map(str, layouts))}")
    return Turns.of(layouts.pop())
