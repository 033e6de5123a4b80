"""Scenario families: randomised layouts drawn from a seeded ``np.random.Generator``.

A family is a ``LayoutSampler`` (``callable(rng) -> ScenarioConfig``) with fixed agent and obstacle
counts, as ``SwarmSim(config, n_worlds, sampler=...)`` expects; everything but the layout (domain,
dynamics, field, reward) comes from the family's base scenario, which a training config may override.

| name | agents | obstacles | layout (random size, position, orientation) | trap for the pure field |
| --- | --- | --- | --- | --- |
| ``cup`` | 1 | 3 boxes | a U-shaped cup between start and goal, mouth towards the start | stalls at the cup's bottom |
| ``line`` | 1 | 1 circle | a circle exactly on the straight start-goal line | forces cancel on the line (002 D) |
| ``crowd`` | 6 | 0 | agents on a ring converging on one small target area | crowding at the shared goal (000 C) |
| ``trap_U/V/C/L`` | 1 | 3/2/5/2 | a U, V-wedge, C-arc or L of walls, 1-8 m wide, start inside to 10 m before | stalls |
| ``clutter`` | 1 | 6 | circles and boxes scattered round the start-goal line, none near either end | mostly none |
| ``swarm_own`` | 8 | 3 walls | a lattice of agents before a U trap, a goal each on a lattice past it | stalls inside |
| ``swarm_shared`` | 8 | 3 walls | the same agents sharing one target area past the trap | stalls inside |
| ``swarm_edge`` | 8 | 2 circles | agents from random bearings parking on a target area's edge (000 B) | mostly none |
| ``cup3d`` | 1 | 5 boxes | a 3-D cup between start and goal, its axis along x, y or z | stalls at the bottom |
| ``swarm3d`` | 8 | 5 boxes | a lattice across the axis before a 3-D cup, a goal each past it | stalls inside |
| ``clutter3d`` | 6 | 2 spheres, 2 boxes | a lattice crossing open 3-D clutter, a goal each | mostly none |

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
from swarm_env.geometry import signed_distance
from swarm_env.validation import require_int, require_positive

#: The dynamics shared by the trap families (the first measured trial): traditional APF with attraction capped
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
            reach = float(
                np.max(
                    np.abs(
                        (np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]]) * [0.5 * h + t, 0.5 * w + t])
                        @ np.stack([a, n])
                        @ across
                    )
                )
            )
            centre = centre + side * (reach + clear - (centre - start) @ across * side) * across
        bottom = ObstacleSpec(
            "box", center=tuple(centre + (0.5 * h + 0.5 * t) * a), half_extents=(0.5 * t, 0.5 * w + t), angle=phi
        )
        sides = [
            ObstacleSpec(
                "box", center=tuple(centre + s * (0.5 * w + 0.5 * t) * n), half_extents=(0.5 * h, 0.5 * t), angle=phi
            )
            for s in (-1.0, 1.0)
        ]
        return self.base.replace(name="cup", starts=(tuple(start),), goals=(tuple(goal),), obstacles=(bottom, *sides))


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


#: The generalisation families' dynamics: a 30 m square domain (approaches up to 10 m, traps up to 8 m
#: wide), a longer horizon; otherwise ``TRAP_BASE``.
WIDE_BASE: dict[str, Any] = {
    **TRAP_BASE,
    "domain_low": (0.0, 0.0),
    "domain_high": (30.0, 30.0),
    "horizon": 400,
}
TRAP_SHAPES = ("U", "V", "C", "L")


def _wall(p: np.ndarray, q: np.ndarray, t: float) -> ObstacleSpec:
    """A box of thickness ``t`` from ``p`` to ``q`` (extended by ``t / 2`` at both ends so corners close)."""
    d = q - p
    length = float(np.hypot(*d))
    return ObstacleSpec(
        "box", center=tuple(0.5 * (p + q)), half_extents=(0.5 * length + 0.5 * t, 0.5 * t), angle=math.atan2(d[1], d[0])
    )


def _segment_distance(p: np.ndarray, seg: np.ndarray) -> float:
    d = seg[1] - seg[0]
    f = float(np.clip((p - seg[0]) @ d / max(float(d @ d), 1e-12), 0.0, 1.0))
    return float(np.hypot(*(p - seg[0] - f * d)))


def trap_walls(shape: str, width: float, depth: float, wall: float, rng: np.random.Generator) -> list[np.ndarray]:
    """The wall segments ``[(p, q), ...]`` of a trap in its own frame: mouth at x = 0, closed side at x = depth,
    opening towards -x, ``width`` across (m)."""
    h = 0.5 * width
    if shape == "U":
        return [np.array(seg) for seg in ([[depth, -h], [depth, h]], [[0.0, -h], [depth, -h]], [[0.0, h], [depth, h]])]
    if shape == "V":
        return [np.array([[0.0, -h], [depth, 0.0]]), np.array([[0.0, h], [depth, 0.0]])]
    if shape == "L":
        s = float(rng.choice([-1.0, 1.0]))
        return [np.array([[depth, -h], [depth, h]]), np.array([[0.0, s * h], [depth, s * h]])]
    # C: an arc of 5 walls round (depth - h, 0), spanning +-alpha about +x.
    alpha = float(rng.uniform(0.5 * math.pi, 0.75 * math.pi))
    ang = np.linspace(-alpha, alpha, 6)
    pts = np.stack([depth - h + h * np.cos(ang), h * np.sin(ang)], axis=-1)
    return [pts[i : i + 2] for i in range(5)]


@dataclass(frozen=True)
class TrapFamily:
    """A concave trap of walls (``shape`` U, V, C or L) between start and goal, its mouth towards the start.

    ``width`` is the inner width (m), ``depth`` its length along the axis, ``approach`` the start's distance
    before the mouth (negative: inside the trap, as a fraction of the depth down to ``-0.8 depth``),
    ``behind`` the goal's distance past the closed side, ``offset`` the start's shift across the axis as a
    fraction of half the width, ``tilt`` the rotation of the trap axis off the start-goal line (rad).
    The whole layout is turned by a uniform random angle and centred in the domain.
    """

    base: ScenarioConfig
    shape: str = "U"
    width: tuple[float, float] = (1.0, 8.0)
    depth: tuple[float, float] = (1.5, 4.0)
    wall: tuple[float, float] = (0.2, 0.5)
    approach: tuple[float, float] = (-0.8, 10.0)
    behind: tuple[float, float] = (1.5, 6.0)
    offset: float = 0.5
    tilt: float = 0.3

    def __post_init__(self) -> None:
        if self.shape not in TRAP_SHAPES:
            raise ValueError(f"shape must be one of {list(TRAP_SHAPES)}, got {self.shape!r}")
        for name in ("width", "depth", "wall", "behind"):
            _check_range(name, getattr(self, name))
        lo, hi = self.approach
        if not (math.isfinite(lo) and lo >= -0.8 and hi >= lo):
            raise ValueError(f"approach must be (low, high) with -0.8 <= low <= high, got {self.approach!r}")
        require_positive("offset", self.offset, allow_zero=True)
        require_positive("tilt", self.tilt, allow_zero=True)

    def layout(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, list[ObstacleSpec]]:
        """Start and goal in world frame, and the walls."""
        w, h, t = (float(rng.uniform(*r)) for r in (self.width, self.depth, self.wall))
        a = float(rng.uniform(*self.approach))
        y0 = float(rng.uniform(-self.offset, self.offset)) * 0.5 * w
        x0 = -a
        if a < 0:  # inside: on the axis (the V narrows), a fraction of the depth past the mouth, clear of the back
            half_angle = math.atan2(0.5 * w, h) if self.shape == "V" else 0.5 * math.pi
            x0, y0 = min(-a * h, h - (0.5 * t + 0.3) / math.sin(half_angle)), 0.0
        gx = h + t + float(rng.uniform(*self.behind))
        gy = float(rng.uniform(-0.25, 0.25)) * w
        walls = trap_walls(self.shape, w, h, t, rng)
        tilt = float(rng.uniform(-self.tilt, self.tilt))
        theta = float(rng.uniform(0.0, 2 * math.pi))
        start, goal = np.array([x0, y0]), np.array([gx, gy])
        # The trap turned by tilt about the mouth, then everything by theta about the start-goal midpoint.
        ct, st = math.cos(tilt), math.sin(tilt)
        rt = np.array([[ct, -st], [st, ct]])
        walls = [seg @ rt.T for seg in walls]
        # A start on or too near a wall (a tilted wall's end by the mouth, the V's narrow end) steps back.
        for _ in range(40):
            if min(_segment_distance(start, seg) for seg in walls) > 0.5 * t + 0.3:
                break
            start = start - np.array([0.25, 0.0])
        mid = 0.5 * (start + goal)
        c, s = math.cos(theta), math.sin(theta)
        rot = np.array([[c, -s], [s, c]])
        centre = 0.5 * (np.asarray(self.base.domain_low) + np.asarray(self.base.domain_high)) + rng.uniform(-1, 1, 2)

        def place(p: np.ndarray) -> np.ndarray:
            return (p - mid) @ rot.T + centre

        obstacles = [_wall(*place(seg), t) for seg in walls]
        return place(start), place(goal), obstacles

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        start, goal, obstacles = self.layout(rng)
        return self.base.replace(
            name=f"trap_{self.shape}", starts=(tuple(start),), goals=(tuple(goal),), obstacles=tuple(obstacles)
        )


@dataclass(frozen=True)
class ClutterFamily:
    """Open clutter: ``n_obstacles`` circles and boxes of size in ``size`` (m) scattered over the domain,
    none within ``clear`` of the start or the goal, which lie ``length`` apart; the field alone mostly arrives."""

    base: ScenarioConfig
    n_obstacles: int = 6
    length: tuple[float, float] = (6.0, 18.0)
    size: tuple[float, float] = (0.3, 1.2)
    clear: float = 2.0

    def __post_init__(self) -> None:
        require_int("n_obstacles", self.n_obstacles, minimum=0)
        _check_range("length", self.length)
        _check_range("size", self.size)
        require_positive("clear", self.clear, allow_zero=True)

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        low, high = np.asarray(self.base.domain_low), np.asarray(self.base.domain_high)
        centre = 0.5 * (low + high)
        theta = float(rng.uniform(0.0, 2 * math.pi))
        half = 0.5 * float(rng.uniform(*self.length))
        mid = centre + rng.uniform(-1.0, 1.0, 2)
        start, goal = mid - half * _unit(theta), mid + half * _unit(theta)
        obstacles = []
        for j in range(self.n_obstacles):
            r = float(rng.uniform(*self.size))
            # Centres drawn round the start-goal segment, rejected near its ends (a fixed number of tries).
            for _ in range(50):
                p = mid + rng.uniform(-1.0, 1.0, 2) * (half + 3.0)
                if min(np.hypot(*(p - start)), np.hypot(*(p - goal))) > self.clear + r:
                    break
            # Alternating kinds: the simulator needs the same count of each kind in every layout.
            if j % 2 == 0:
                obstacles.append(ObstacleSpec("circle", center=tuple(p), radius=r))
            else:
                obstacles.append(
                    ObstacleSpec(
                        "box", center=tuple(p), half_extents=(r, 0.5 * r), angle=float(rng.uniform(0, math.pi))
                    )
                )
        return self.base.replace(
            name="clutter", starts=(tuple(start),), goals=(tuple(goal),), obstacles=tuple(obstacles)
        )


@dataclass(frozen=True)
class SwarmTrapFamily:
    """``n_agents`` on a jittered lattice (spacing ``spacing``, m) before a ``shape`` trap of ``TrapFamily``'s
    ranges (``width``, ``approach``), each with its own goal on a lattice past it (``shared=False``) or all
    aiming at one target area's centre (``shared=True``, arrival on entering it). Inter-agent repulsion comes
    from the base scenario."""

    base: ScenarioConfig
    n_agents: int = 8
    shape: str = "U"
    shared: bool = False
    width: tuple[float, float] = (2.5, 6.0)
    approach: tuple[float, float] = (1.0, 6.0)
    spacing: float = 1.0

    def __post_init__(self) -> None:
        require_int("n_agents", self.n_agents)
        if self.shape not in TRAP_SHAPES:
            raise ValueError(f"shape must be one of {list(TRAP_SHAPES)}, got {self.shape!r}")
        if not isinstance(self.shared, bool):
            raise ValueError(f"shared must be true or false, got {self.shared!r}")
        _check_range("width", self.width)
        _check_range("approach", self.approach)
        require_positive("spacing", self.spacing)

    def _lattice(self, rng: np.random.Generator, back: float) -> np.ndarray:
        n = self.n_agents
        cols = math.ceil(math.sqrt(n))
        i = np.arange(n)
        grid = np.stack([back * (i // cols), (i % cols) - 0.5 * (cols - 1)], axis=-1) * self.spacing
        return grid + rng.uniform(-0.15, 0.15, (n, 2)) * self.spacing

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        trap = TrapFamily(self.base, shape=self.shape, width=self.width, approach=self.approach, offset=0.2)
        start, goal, obstacles = trap.layout(rng)
        axis = (goal - start) / max(float(np.hypot(*(goal - start))), 1e-9)
        rot = np.array([[axis[0], -axis[1]], [axis[1], axis[0]]])
        starts = start + self._lattice(rng, -1.0) @ rot.T
        low, high = np.asarray(self.base.domain_low) + 0.5, np.asarray(self.base.domain_high) - 0.5
        starts = np.clip(starts, low, high)
        if self.shared:
            area = TargetArea(center=tuple(goal), half_extents=(1.0, 1.0), mode="center")
            return self.base.replace(
                name="swarm_shared",
                starts=tuple(map(tuple, starts)),
                goals=(),
                target_area=area,
                obstacles=tuple(obstacles),
            )
        goals = np.clip(goal + self._lattice(rng, 1.0) @ rot.T, low, high)
        return self.base.replace(
            name="swarm_own",
            starts=tuple(map(tuple, starts)),
            goals=tuple(map(tuple, goals)),
            target_area=None,
            obstacles=tuple(obstacles),
        )


@dataclass(frozen=True)
class EdgeParkingFamily:
    """``n_agents`` starting ``ring`` m from a target area of half side in ``half`` (m), on random bearings (so
    that several come from one side), parking on its edge (mode ``edge``: each aims at the closest free point
    of the boundary, ``swarm_env.perimeter``) past ``n_circles`` circles of radius in ``radius``; parked agents
    stay as obstacles (the base's ``arrived_repel``). Starts keep ``spacing`` m from each other and 1 m from
    the circles' surfaces."""

    base: ScenarioConfig
    n_agents: int = 8
    half: tuple[float, float] = (1.0, 2.5)
    ring: tuple[float, float] = (8.0, 13.0)
    n_circles: int = 2
    radius: tuple[float, float] = (0.8, 1.5)
    spacing: float = 1.0

    def __post_init__(self) -> None:
        require_int("n_agents", self.n_agents)
        require_int("n_circles", self.n_circles, minimum=0)
        for name in ("half", "ring", "radius"):
            _check_range(name, getattr(self, name))
        require_positive("spacing", self.spacing)
        if self.ring[0] <= math.sqrt(2) * self.half[1] + 2 * self.radius[1] + 1.0:
            raise ValueError(
                f"ring must start beyond the area's corner and a circle: ring[0] > sqrt(2) half[1] + "
                f"2 radius[1] + 1 = {math.sqrt(2) * self.half[1] + 2 * self.radius[1] + 1.0:g}, got {self.ring[0]!r}"
            )

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        low, high = np.asarray(self.base.domain_low, float), np.asarray(self.base.domain_high, float)
        centre = 0.5 * (low + high) + rng.uniform(-1.5, 1.5, 2)
        half = float(rng.uniform(*self.half))
        circles = []
        for _ in range(self.n_circles):  # between the area's corner and the ring
            r = float(rng.uniform(*self.radius))
            d = float(rng.uniform(math.sqrt(2) * half + r + 0.5, self.ring[0] - r - 0.5))
            circles.append((centre + d * _unit(float(rng.uniform(0.0, 2 * math.pi))), r))
        starts: list[np.ndarray] = []
        for _ in range(1000 * self.n_agents):
            if len(starts) == self.n_agents:
                break
            p = centre + float(rng.uniform(*self.ring)) * _unit(float(rng.uniform(0.0, 2 * math.pi)))
            inside = bool(np.all(p >= low + 0.5) and np.all(p <= high - 0.5))
            clear = all(np.hypot(*(p - c)) > r + 1.0 for c, r in circles)
            if inside and clear and all(np.hypot(*(p - q)) >= self.spacing for q in starts):
                starts.append(p)
        if len(starts) < self.n_agents:
            raise ValueError(
                f"swarm_edge: {self.n_agents} starts {self.spacing:g} m apart do not fit on the ring {self.ring}"
            )
        area = TargetArea(center=tuple(centre), half_extents=(half, half), mode="edge")
        obstacles = tuple(ObstacleSpec("circle", center=tuple(c), radius=r) for c, r in circles)
        return self.base.replace(
            name="swarm_edge", starts=tuple(map(tuple, starts)), goals=(), target_area=area, obstacles=obstacles
        )


@dataclass(frozen=True)
class Cup3DFamily:
    """A 3-D cup of five axis-aligned boxes (a bottom and four sides) between start and goal, its axis along
    a random one of the six coordinate directions and its mouth towards the start. ``width``/``depth`` are
    its inner size across/along the axis, the start ``approach`` m before the mouth (negative: inside the
    cup), the goal ``behind`` m past the bottom, both shifted across the axis by up to ``lateral`` of half
    the inner width; with probability ``p_clear`` the cup is moved clear of the line (the field alone
    arrives). With ``n_agents`` > 1 the agents stand on a jittered square lattice (``spacing``, m) across the
    axis round that start, each with its own goal on the same lattice round the goal."""

    base: ScenarioConfig
    width: tuple[float, float] = (1.0, 4.0)
    depth: tuple[float, float] = (0.8, 3.0)
    wall: tuple[float, float] = (0.15, 0.45)
    approach: tuple[float, float] = (-0.5, 6.0)
    behind: tuple[float, float] = (0.5, 4.0)
    lateral: float = 0.8
    p_clear: float = 0.25
    n_agents: int = 1
    spacing: float = 1.0

    def __post_init__(self) -> None:
        require_int("n_agents", self.n_agents)
        require_positive("spacing", self.spacing)
        if self.base.dim != 3:
            raise ValueError(f"{self.base.name} needs a 3-D base scenario, got dim = {self.base.dim}")
        for name in ("width", "depth", "wall", "behind"):
            _check_range(name, getattr(self, name))
        if not self.approach[1] >= self.approach[0]:
            raise ValueError(f"approach must be (low, high) with high >= low, got {self.approach!r}")
        if not 0 <= self.lateral < 1:
            raise ValueError(f"lateral must be in [0, 1), got {self.lateral!r}")
        require_positive("p_clear", self.p_clear, allow_zero=True)

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        low, high = np.asarray(self.base.domain_low) + 0.5, np.asarray(self.base.domain_high) - 0.5
        for _ in range(100):
            w, h, t = (float(rng.uniform(*r)) for r in (self.width, self.depth, self.wall))
            ahead, back = float(rng.uniform(*self.approach)), float(rng.uniform(*self.behind))
            ahead = max(ahead, -0.8 * h)  # a start inside stays inside
            axis, sign = int(rng.integers(3)), float(rng.choice([-1.0, 1.0]))
            # Local frame: coordinate 0 along the axis (mouth at 0, bottom at h), 1 and 2 across.
            boxes = [(np.array([h + 0.5 * t, 0.0, 0.0]), np.array([0.5 * t, 0.5 * w + t, 0.5 * w + t]))]
            for j in (1, 2):
                for side in (1.0, -1.0):
                    centre = np.zeros(3)
                    centre[0], centre[j] = 0.5 * h, side * 0.5 * (w + t)
                    half = np.array([0.5 * h, 0.5 * w + t, 0.5 * w + t])
                    half[j] = 0.5 * t
                    boxes.append((centre, half))
            lat = rng.uniform(-self.lateral, self.lateral, (2, 2)) * 0.5 * w
            start, goal = np.array([-ahead, *lat[0]]), np.array([h + t + back, *lat[1]])
            starts, goals = start[None], goal[None]
            if self.n_agents > 1:  # drawn only for swarms, so that one agent keeps the single cup's stream
                starts, goals = start + self._lattice(rng), goal + self._lattice(rng)
            if rng.uniform() < self.p_clear:
                shift_across = np.zeros(3)
                shift_across[int(rng.integers(1, 3))] = float(rng.choice([-1.0, 1.0])) * (w + 2 * t + 1.0)
                boxes = [(c + shift_across, hh) for c, hh in boxes]
            across = [k for k in range(3) if k != axis]
            perm = np.zeros((3, 3))
            perm[axis, 0], perm[across[0], 1], perm[across[1], 2] = sign, 1.0, 1.0
            corners = [perm @ (c + hh * sgn) for c, hh in boxes for sgn in ((1, 1, 1), (-1, -1, -1))]
            extent = np.stack([*(starts @ perm.T), *(goals @ perm.T), *corners])
            slack_low, slack_high = low - extent.min(axis=0), high - extent.max(axis=0)
            if np.any(slack_high < slack_low):
                continue
            shift = rng.uniform(slack_low, slack_high)
            specs = tuple(
                ObstacleSpec("box", center=tuple(perm @ c + shift), half_extents=tuple(np.abs(perm) @ hh))
                for c, hh in boxes
            )
            try:
                cfg = self.base.replace(
                    starts=tuple(map(tuple, starts @ perm.T + shift)),
                    goals=tuple(map(tuple, goals @ perm.T + shift)),
                    obstacles=specs,
                )
            except ValueError:  # a lattice point in a wall (the config refuses it): draw again
                continue
            ends = np.asarray([*cfg.starts, *cfg.goals], float)
            if np.all(signed_distance(ends, cfg.obstacle_arrays()) > cfg.agent_radius + 0.15):
                return cfg
        raise ValueError(f"{self.base.name} layout does not fit the domain in 100 draws: reduce its ranges")

    def _lattice(self, rng: np.random.Generator) -> np.ndarray:
        """Offsets ``(n_agents, 3)`` of a jittered square lattice across the axis (local coordinates 1 and 2)."""
        n = self.n_agents
        cols = math.ceil(math.sqrt(n))
        i = np.arange(n)
        grid = np.stack([np.zeros(n), i // cols - 0.5 * (cols - 1), i % cols - 0.5 * (cols - 1)], axis=-1)
        return (grid + rng.uniform(-0.15, 0.15, (n, 3))) * self.spacing


@dataclass(frozen=True)
class Clutter3DFamily:
    """Open 3-D clutter for a swarm: ``n_agents`` on a jittered square lattice (``spacing``, m) across a random
    direction of travel, each with its own goal on the same lattice ``length`` m along it, and ``n_obstacles``
    spheres and axis-aligned boxes (alternating) of size ``size`` (m: a radius, a box's largest half-extent) round
    the segment, none within ``clear`` of a start or a goal; the field alone mostly brings every agent in."""

    base: ScenarioConfig
    n_agents: int = 6
    n_obstacles: int = 4
    length: tuple[float, float] = (6.0, 11.0)
    size: tuple[float, float] = (0.5, 1.6)
    clear: float = 1.0
    spacing: float = 1.0

    def __post_init__(self) -> None:
        if self.base.dim != 3:
            raise ValueError(f"{self.base.name} needs a 3-D base scenario, got dim = {self.base.dim}")
        require_int("n_agents", self.n_agents)
        require_int("n_obstacles", self.n_obstacles, minimum=0)
        for name in ("length", "size"):
            _check_range(name, getattr(self, name))
        require_positive("clear", self.clear, allow_zero=True)
        require_positive("spacing", self.spacing)

    def __call__(self, rng: np.random.Generator) -> ScenarioConfig:
        low, high = np.asarray(self.base.domain_low) + 0.5, np.asarray(self.base.domain_high) - 0.5
        n = self.n_agents
        cols = math.ceil(math.sqrt(n))
        i = np.arange(n)
        grid = np.stack([i // cols - 0.5 * (cols - 1), i % cols - 0.5 * (cols - 1)], axis=-1) * self.spacing
        for _ in range(100):
            axis = rng.normal(size=3)
            axis /= max(float(np.linalg.norm(axis)), 1e-9)
            # Two unit vectors across the travel direction span the lattice.
            side = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
            side /= np.linalg.norm(side)
            across = np.stack([side, np.cross(axis, side)])  # (2, 3)
            centre = 0.5 * (low + high) + rng.uniform(-1.0, 1.0, 3)
            half = 0.5 * float(rng.uniform(*self.length))
            starts = centre - half * axis + (grid + rng.uniform(-0.15, 0.15, (n, 2)) * self.spacing) @ across
            goals = centre + half * axis + (grid + rng.uniform(-0.15, 0.15, (n, 2)) * self.spacing) @ across
            ends = np.concatenate([starts, goals])
            if np.any(ends < low) or np.any(ends > high):
                continue
            obstacles = []
            for j in range(self.n_obstacles):
                r = float(rng.uniform(*self.size))
                # Centres round the segment, rejected near the ends (a fixed number of tries, then a new layout).
                for _ in range(50):
                    p = centre + rng.uniform(-1.0, 1.0) * half * axis + rng.uniform(-2.0, 2.0, 2) @ across
                    if np.min(np.linalg.norm(ends - p, axis=-1)) > self.clear + r * math.sqrt(3):
                        break
                else:
                    break
                # Alternating kinds: the simulator needs the same count of each kind in every layout.
                if j % 2 == 0:
                    obstacles.append(ObstacleSpec("sphere", center=tuple(p), radius=r))
                else:
                    extents = tuple(float(x) for x in r * rng.uniform(0.4, 1.0, 3))
                    obstacles.append(ObstacleSpec("box", center=tuple(p), half_extents=extents))
            if len(obstacles) < self.n_obstacles:
                continue
            cfg = self.base.replace(
                starts=tuple(map(tuple, starts)), goals=tuple(map(tuple, goals)), obstacles=tuple(obstacles)
            )
            if np.all(signed_distance(ends, cfg.obstacle_arrays()) > cfg.agent_radius + 0.15):
                return cfg
        raise ValueError(f"{self.base.name} layout does not fit the domain in 100 draws: reduce its ranges")


#: The 3-D cup family's dynamics: ``TRAP_BASE`` in a 14 m cube (start-goal distances up to 13 m, as far as
#: ``sphere3d_single``'s diagonal).
CUP3D_BASE: dict[str, Any] = {
    **TRAP_BASE,
    "dim": 3,
    "domain_low": (0.0, 0.0, 0.0),
    "domain_high": (14.0, 14.0, 14.0),
    "starts": ((1.0, 1.0, 1.0),),
    "goals": ((9.0, 9.0, 9.0),),
}


@dataclass(frozen=True)
class FamilySpec:
    """A registered family: its sampler class, base scenario fields, a one-line description and the sampler's
    default parameters."""

    cls: type
    base: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    params: dict[str, Any] = field(default_factory=dict)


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
    **{
        f"trap_{shape}": FamilySpec(
            TrapFamily,
            {**WIDE_BASE, "name": f"trap_{shape}"},
            f"a {shape}-shaped trap, width 1-8 m, start from inside it to 10 m before it",
            {"shape": shape},
        )
        for shape in TRAP_SHAPES
    },
    "cup3d": FamilySpec(Cup3DFamily, {**CUP3D_BASE, "name": "cup3d"}, "a 3-D cup of five boxes, axis along x, y or z"),
    "swarm3d": FamilySpec(
        Cup3DFamily,
        {**CUP3D_BASE, "name": "swarm3d", "agent_radius": 0.15, "agent_repulsion": 0.5, "goal_tolerance": 0.2},
        "eight agents, a goal each, before a 3-D cup",
        # Before the mouth and clear of the bottom: a lattice 2 m across would stand in the walls of a narrow cup.
        {"n_agents": 8, "approach": (1.0, 6.0), "behind": (1.0, 4.0)},
    ),
    "clutter3d": FamilySpec(
        Clutter3DFamily,
        {**CUP3D_BASE, "name": "clutter3d", "agent_radius": 0.15, "agent_repulsion": 0.5, "goal_tolerance": 0.2},
        "six agents, a goal each, through open 3-D clutter of spheres and boxes",
    ),
    "clutter": FamilySpec(ClutterFamily, {**WIDE_BASE, "name": "clutter"}, "open clutter of six small obstacles"),
    "swarm_own": FamilySpec(
        SwarmTrapFamily,
        {**WIDE_BASE, "name": "swarm_own", "agent_radius": 0.15, "agent_repulsion": 0.5, "goal_tolerance": 0.2},
        "eight agents, a goal each, before a U trap",
    ),
    "swarm_shared": FamilySpec(
        SwarmTrapFamily,
        {**WIDE_BASE, "name": "swarm_shared", "agent_radius": 0.15, "agent_repulsion": 0.5, "goal_tolerance": 0.2},
        "eight agents sharing one target area behind a U trap",
        {"shared": True},
    ),
    # Seed 000 case B's dynamics (edge_parking): agents of radius 0.2 parking round an area's edge.
    "swarm_edge": FamilySpec(
        EdgeParkingFamily,
        {
            **WIDE_BASE,
            "name": "swarm_edge",
            "field_params": {"k_att": 0.5, "k_rep": 1.0, "d0": 1.5, "att_cap": 2.0},
            "agent_radius": 0.2,
            "agent_repulsion": 0.5,
            "agent_influence": 0.5,
            "goal_tolerance": 0.2,
            "arrived_repel": True,
        },
        "eight agents from random bearings parking on a target area's edge past two circles",
    ),
}


def family_names() -> list[str]:
    """Registered family names, sorted."""
    return sorted(FAMILIES)


def family_dim(name: str) -> int:
    """The dimension of the registered family ``name``'s worlds (2 or 3)."""
    return int(FAMILIES[name].base.get("dim", 2))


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
    params = {**spec.params, **(family_params or {})}
    try:
        sampler = spec.cls(base=base, **{k: tuple(v) if isinstance(v, list) else v for k, v in params.items()})
    except TypeError as err:
        raise ValueError(f"family {name!r}: bad parameters {sorted(params)}: {err}") from None
    return sampler(np.random.default_rng(0)), sampler
