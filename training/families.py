"""Scenario families: randomised layouts drawn from a seeded ``np.random.Generator``.

A family is a ``LayoutSampler`` (``callable(rng) -> ScenarioConfig``) with fixed agent and obstacle
counts, as ``SwarmSim(config, n_worlds, sampler=...)`` expects; everything but the layout (domain,
dynamics, field, reward) comes from the family's base scenario, which a training config may override.

| name | agents | obstacles | layout (random size, position, orientation) | trap for the pure field |
| --- | --- | --- | --- | --- |
| ``cup`` | 1 | 3 boxes | a U-shaped cup between start and goal, mouth towards the start | stalls at the cup's bottom |
| ``line`` | 1 | 1 circle | a circle exactly on the straight start-goal line | forces cancel on the line (002 D) |
| ``crowd`` | 6 | 0 | agents on a ring converging on one small target area | crowding at the shared goal (000 C) |

``make_family(name, **overrides)`` returns ``(config, sampler)``: the sampler's own draw from seed 0 (a
valid scenario with the family's counts) and the sampler. Both build on the base scenario with
``overrides`` (any ``ScenarioConfig`` field, e.g. ``field="hpf"``, ``sigma=0.0``) applied.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm_env.config import ObstacleSpec, ScenarioConfig, TargetArea
from swarm_env.validation import require_int, require_positive

#: The dynamics shared by the trap families (DESIGN.md's trial): traditional APF with attraction capped
#: at 2 m/s, residual up to 1.5 m/s per axis, the seed's diffusion constant.
TRAP_BASE: dict[str, Any] = {
    "dim": 2,
    "domain_low": (0.0, 0.0),
    "domain_high": (20.0, 20.0),
    "dt": 0.1,
    "sigma": 0.003,
    "horizon": 300,
    "field": "tapf",
    "field_params": {"k_att": 0.5, "k_rep": 1.0, "d0": 1.0, "att_cap": 2.0},
    "speed_cap": 2.0,
    "u_max": 1.5,
    # As tight as the tightest named scenario's (seed 002): a policy never trained closer to its goal than
    # its tolerance can learn a residual that stalls just outside a tighter one.
    "goal_tolerance": 0.1,
    "agent_radius": 0.1,
}


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _check_range(name: str, lo_hi: tuple[float, float]) -> None:
    lo, hi = lo_hi
    require_positive(f"{name}[0]", lo, allow_zero=True)
    if not hi >= lo:
        raise ValueError(f"{name} must be (low, high) with high >= low, got {lo_hi!r}")


def _endpoints(rng: np.random.Generator, length: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, float]:
    """A start and a goal ``length`` apart through a jittered domain centre, in a random direction."""
    theta = float(rng.uniform(0.0, 2 * math.pi))
    half = 0.5 * float(rng.uniform(*length))
    centre = np.array([10.0, 10.0]) + rng.uniform(-1.0, 1.0, 2)
    return centre - half * _unit(theta), centre + half * _unit(theta), theta


@dataclass(frozen=True)
class CupFamily:
    """A concave U of three boxes between start and goal, its mouth facing the start.

    ``width``/``depth`` are the cup's inner size across/along the start-goal line, ``wall`` the wall
    thickness, ``offset`` the cup's shift across the line as a fraction of half the inner width (the
    straight line always runs through the mouth), ``tilt`` the cup's rotation off the line (rad).
    ``p_flip`` and ``p_clear`` mix in easier layouts for training: with probability ``p_flip`` the cup is
    turned round (its closed side faces the start: a convex block on the line), with ``p_clear`` it is
    moved 1-2.5 m clear of the straight line. The defaults (0, 0) give the pure trap.
    """

    base: ScenarioConfig
    length: tuple[float, float] = (12.0, 15.0)
    width: tuple[float, float] = (2.5, 4.5)
    depth: tuple[float, float] = (2.0, 3.5)
    wall: tuple[float, float] = (0.3, 0.5)
    offset: float = 0.3
    tilt: float = 0.25
    p_flip: float = 0.0
    p_clear: float = 0.0

    def __post_init__(self) -> None:
        for name in ("length", "width", "depth", "wall"):
            _check_range(name, getattr(self, name))
        require_positive("offset", self.offset, allow_zero=True)
        require_positive("tilt", self.tilt, allow_zero=True)
        for name in ("p_flip", "p_clear"):
            require_positive(name, getattr(self, name), allow_zero=True)
        if self.p_flip + self.p_clear > 1:
            raise ValueError(f"p_flip + p_clear must be <= 1, got {self.p_flip} + {self.p_clear}")

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        start, goal, theta = _endpoints(rng, self.length)
        w, h, t = (float(rng.uniform(*r)) for r in (self.width, self.depth, self.wall))
        phi = theta + float(rng.uniform(-self.tilt, self.tilt))
        a, n = _unit(phi), _unit(phi + 0.5 * math.pi)  # cup axis (towards the goal) and across it
        along = 0.5 * (start + goal) + float(rng.uniform(-1.0, 1.0)) * _unit(theta)
        centre = along + float(rng.uniform(-self.offset, self.offset)) * 0.5 * w * n
        # Drawn after the layout so that the pure trap (both probabilities 0) does not depend on them.
        mode, clear, side = float(rng.uniform()), float(rng.uniform(1.0, 2.5)), float(rng.choice([-1.0, 1.0]))
        if mode < self.p_flip:
            phi += math.pi
            a, n = -a, -n
        elif mode < self.p_flip + self.p_clear:
            across = _unit(theta + 0.5 * math.pi)
            # Move the cup across the line until its nearest wall is ``clear`` metres from it.
            reach = float(np.max(np.abs((np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [0.5 * h + t, 0.5 * w + t])
                                        @ np.stack([a, n]) @ across)))
            centre = centre + side * (reach + clear - (centre - start) @ across * side) * across
        bottom = ObstacleSpec(
            "box", center=tuple(centre + (0.5 * h + 0.5 * t) * a), half_extents=(0.5 * t, 0.5 * w + t), angle=phi
        )
        sides = [
            ObstacleSpec("box", center=tuple(centre + s * (0.5 * w + 0.5 * t) * n), half_extents=(0.5 * h, 0.5 * t),
                         angle=phi)
            for s in (-1.0, 1.0)
        ]
        return self.base.replace(
            name="cup", starts=(tuple(start),), goals=(tuple(goal),), obstacles=(bottom, *sides)
        )


@dataclass(frozen=True)
class LineFamily:
    """A circle of radius in ``radius`` centred on the start-goal line at a fraction in ``at`` of the way."""

    base: ScenarioConfig
    length: tuple[float, float] = (12.0, 15.0)
    radius: tuple[float, float] = (1.0, 2.5)
    at: tuple[float, float] = (0.4, 0.6)

    def __post_init__(self) -> None:
        for name in ("length", "radius", "at"):
            _check_range(name, getattr(self, name))

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        start, goal, _ = _endpoints(rng, self.length)
        r, f = float(rng.uniform(*self.radius)), float(rng.uniform(*self.at))
        circle = ObstacleSpec("circle", center=tuple(start + f * (goal - start)), radius=r)
        return self.base.replace(name="line", starts=(tuple(start),), goals=(tuple(goal),), obstacles=(circle,))


@dataclass(frozen=True)
class CrowdFamily:
    """``n_agents`` on a ring of radius in ``ring`` (random phase, jittered angles) around a target area of
    half side ``half`` whose centre is every agent's goal."""

    base: ScenarioConfig
    n_agents: int = 6
    ring: tuple[float, float] = (6.0, 8.0)
    half: float = 0.5
    jitter: float = 0.3

    def __post_init__(self) -> None:
        require_int("n_agents", self.n_agents)
        _check_range("ring", self.ring)
        require_positive("half", self.half)
        require_positive("jitter", self.jitter, allow_zero=True)

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        centre = np.array([10.0, 10.0]) + rng.uniform(-1.5, 1.5, 2)
        phase = float(rng.uniform(0.0, 2 * math.pi))
        angles = phase + 2 * math.pi * np.arange(self.n_agents) / self.n_agents
        angles = angles + rng.uniform(-self.jitter, self.jitter, self.n_agents) * math.pi / self.n_agents
        radii = rng.uniform(*self.ring, self.n_agents)
        starts = centre + radii[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        area = TargetArea(center=tuple(centre), half_extents=(self.half, self.half), mode="center")
        return self.base.replace(
            name="crowd", starts=tuple(map(tuple, starts)), goals=(), target_area=area, obstacles=()
        )


@dataclass(frozen=True)
class FamilySpec:
    """A registered family: its sampler class, base scenario fields and a one-line description."""

    cls: type
    base: dict[str, Any] = field(default_factory=dict)
    description: str = ""


FAMILIES: dict[str, FamilySpec] = {
    "cup": FamilySpec(CupFamily, {**TRAP_BASE, "name": "cup"}, "U-shaped cup of three boxes between start and goal"),
    # Without noise, as in seed 002 case D: with the seed's sigma the agent slides off the line by itself.
    "line": FamilySpec(
        LineFamily, {**TRAP_BASE, "name": "line", "sigma": 0.0}, "a circle on the straight start-goal line"
    ),
    "crowd": FamilySpec(
        CrowdFamily,
        {**TRAP_BASE, "name": "crowd", "agent_radius": 0.2, "goal_tolerance": 0.3},
        "six agents converging on one small target area",
    ),
}


def family_names() -> list[str]:
    """Registered family names, sorted."""
    return sorted(FAMILIES)


def make_family(
    name: str, family_params: dict[str, Any] | None = None, **overrides: Any
) -> tuple[ScenarioConfig, Callable[[np.random.Generator], ScenarioConfig]]:
    """The family ``name``: (its layout from seed 0, the sampler); ``overrides`` replace base scenario fields,
    ``family_params`` the sampler's own ranges (``width``, ``radius``, ``n_agents`` ...)."""
    if name not in FAMILIES:
        raise ValueError(f"family must be one of {family_names()}, got {name!r}")
    spec = FAMILIES[name]
    # Layout fields come from the sampler; the base's own must already be valid, so start from a default.
    base = ScenarioConfig().replace(**{**spec.base, **overrides})
    params = dict(family_params or {})
    try:
        sampler = spec.cls(base=base, **{k: tuple(v) if isinstance(v, list) else v for k, v in params.items()})
    except TypeError as err:
        raise ValueError(f"family {name!r}: bad parameters {sorted(params)}: {err}") from None
    return sampler(np.random.default_rng(0)), sampler
