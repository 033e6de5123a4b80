"""The held-out suite's rows: one layout family or scenario each, with its own block of held-out seeds."""

from __future__ import annotations

import dataclasses
import fnmatch
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_env.config import ScenarioConfig
from swarm_env.scenarios import get_scenario, scenario_names
from swarm_env.sim import LayoutSampler
from swarm_env.validation import require_choice
from training.families import TRAP_BASE, make_family
from training.heldout import ClutterLayout, SwarmTrapLayout, Trap3DLayout, TrapLayout

#: The suite's seeds start here (below ``TRAIN_SEED_LOW``); each row has its own block of a million.
SUITE_SEED_LOW = 3_000_000_000
BLOCK_SEEDS = 1_000_000


#: ``limit`` rows carry no bar: they show where the physics leaves no residual a way out.
ROW_KINDS = ("trap", "open", "crowd8", "crowd64", "scenario", "limit")


@dataclass(frozen=True)
class Row:
    """One row of the suite: a name, its kind (which bars apply), a description and its layouts."""

    name: str
    kind: str
    description: str
    build: Callable[[], tuple[ScenarioConfig, LayoutSampler | None]]
    dim: int = 2
    block: int | None = None  # the row's block of a million seeds; None: from its name (``_with_blocks``)
    #: Whether ``on_field`` may run its layouts on another base field: a generated 2-D row on tapf whose meaning
    #: does not rest on tapf's own parameters (``inside_u``'s attraction cap does).
    movable: bool = False

    def __post_init__(self) -> None:
        if self.kind not in ROW_KINDS:
            raise ValueError(f"row kind must be one of {ROW_KINDS}, got {self.kind!r}")

    def seeds(self, episodes: int, skip: int = 0) -> list[int]:
        """The row's held-out seeds: ``episodes`` consecutive ones from its own block, after its first ``skip``."""
        if skip + episodes > BLOCK_SEEDS:
            raise ValueError(
                f"skip + episodes must stay within a row's block of {BLOCK_SEEDS} seeds, got {skip} + {episodes}"
            )
        block = _name_block(self.name) if self.block is None else self.block
        start = SUITE_SEED_LOW + block * BLOCK_SEEDS + skip
        return list(range(start, start + episodes))


#: The base fields ``on_field`` runs a movable row on: its own (tapf), or hpf with the training mixture's gains.
ROW_FIELDS = ("tapf", "hpf")


def on_field(row: Row, field: str) -> Row:
    """``row`` on the base ``field`` (``ROW_FIELDS``): the same seeds and layouts, the field and its gains those of
    the training mixture's ``field`` components (``training.mixture.default_field_overrides``); ``tapf``: the row
    itself. A row that is not ``movable`` raises."""
    require_choice("field", field, ROW_FIELDS)
    if field == "tapf":
        return row
    if not row.movable:
        raise ValueError(f"row {row.name!r} cannot run on another field: only the generated 2-D rows on tapf can")
    from training.mixture import default_field_overrides

    over = default_field_overrides(field)
    build = row.build

    def moved() -> tuple[ScenarioConfig, LayoutSampler | None]:
        cfg, sampler = build()
        if sampler is None:
            return cfg.replace(**over), None
        return cfg.replace(**over), lambda rng: sampler(rng).replace(**over)

    block = _name_block(row.name) if row.block is None else row.block
    return dataclasses.replace(
        row, name=f"{row.name}@{field}", description=f"{row.description}; on {field}", build=moved, block=block
    )


def trap_base() -> ScenarioConfig:
    return ScenarioConfig().replace(**TRAP_BASE)


#: Start-inside layouts: 0.3-4 m deep in a U 1.5-8 m wide.
INSIDE: dict[str, Any] = {"width": (1.5, 8.0), "depth": (1.5, 4.0), "approach": (-4.0, -0.3)}


def _capped(att_cap: float) -> ScenarioConfig:
    base = trap_base()
    return base.replace(field_params={**base.field_params, "att_cap": att_cap})


def _sampled(sampler: LayoutSampler) -> tuple[ScenarioConfig, LayoutSampler]:
    return sampler(np.random.default_rng(0)), sampler


def _family(overrides: dict[str, Any] | None = None, **params: Any) -> Callable[[], Any]:
    return lambda: make_family("cup", family_params=params, **(overrides or {}))


def _swarm(n: int, spacing: float, goal_spacing: float, goal_rows: int | None) -> Callable[[], Any]:
    def build() -> tuple[ScenarioConfig, LayoutSampler]:
        layout = SwarmTrapLayout(trap_base(), n, spacing=spacing, goal_spacing=goal_spacing, goal_rows=goal_rows)
        return _sampled(layout)

    return build


def _trap3d() -> tuple[ScenarioConfig, LayoutSampler]:
    base = get_scenario("sphere3d_single").replace(u_max=TRAP_BASE["u_max"], goal_tolerance=0.1, obstacles=())
    return _sampled(Trap3DLayout(base))


def _rows() -> list[Row]:
    rows = [
        Row(
            f"trap_{s}",
            "trap",
            f"{what}; inner width {w} m, any orientation, start 2-10 m before the mouth",
            lambda s=s, w=w: _sampled(TrapLayout(trap_base(), s, width=w, approach=(2.0, 10.0))),
            movable=True,
        )
        for s, what, w in (
            ("u", "U of three boxes", (1.0, 8.0)),
            ("v", "V-wedge of two walls", (1.5, 8.0)),
            ("c", "C: an arc of seven boxes, opening 70-140 degrees", (1.5, 8.0)),
            ("l", "L: a back wall and one side wall", (1.0, 8.0)),
        )
    ]
    rows += [
        Row(
            "inside_u",
            "trap",
            "start 0.3-4 m inside a U 1.5-8 m wide; attraction capped at 1 m/s (< u_max, so a way out exists)",
            lambda: _sampled(TrapLayout(_capped(1.0), "u", **INSIDE)),
        ),
        Row(
            "inside_u_cap2",
            "limit",
            "the same with the training field's cap of 2 m/s: against an attraction above "
            "u_max along the trap's axis no residual gets out (see `shortest`)",
            lambda: _sampled(TrapLayout(trap_base(), "u", **INSIDE)),
        ),
        Row("cup_train", "trap", "the training `cup` family itself (held-out seeds)", _family(), movable=True),
        *[
            Row(
                f"cup_wide{w}",
                "trap",
                f"`cup` with inner width {w} m (training: 2.5-4.5)",
                _family(width=(w, w)),
                movable=True,
            )
            for w in (5, 6, 7)
        ],
        Row(
            "cup_short",
            "trap",
            "`cup` with start-goal distance 9-11 m (training: 12-15)",
            _family(length=(9.0, 11.0)),
            movable=True,
        ),
        Row(
            "cup_umax1",
            "trap",
            "`cup` with u_max = 1.0, the library's default (training: 1.5)",
            _family({"u_max": 1.0}),
            movable=True,
        ),
        Row(
            "clutter",
            "open",
            "8 circles of radius 0.3-0.9 m, at least 1.5 m apart: the field alone arrives",
            lambda: _sampled(ClutterLayout(trap_base(), 8, 0, gap=1.5)),
            movable=True,
        ),
        Row(
            "free",
            "open",
            "no obstacles, start-goal 10-16 m",
            lambda: _sampled(ClutterLayout(trap_base(), 0, 0)),
            movable=True,
        ),
        Row(
            "swarm8_u",
            "crowd8",
            "8 agents on a 0.7 m grid before a training-size U, a goal each on a line behind it, 1 m apart",
            _swarm(8, 0.7, 1.0, 1),
            movable=True,
        ),
        Row(
            "swarm64_u",
            "crowd64",
            "64 agents on a 0.6 m grid before a training-size U, goals on a 1 m grid, 8 x 8",
            _swarm(64, 0.6, 1.0, None),
            movable=True,
        ),
        Row("trap3d_u", "trap", "3-D cup of five boxes, axis along a random coordinate direction", _trap3d, dim=3),
    ]
    for name in scenario_names():
        cfg = get_scenario(name)
        rows.append(
            Row(
                f"scenario:{name}",
                "scenario",
                f"registered scenario ({cfg.dim}-D, {cfg.field})",
                lambda cfg=cfg: (cfg, None),
                dim=cfg.dim,
            )
        )
    return rows


def _name_block(name: str) -> int:
    return zlib.crc32(name.encode()) % 1000


def _with_blocks(rows: list[Row]) -> list[Row]:
    """The rows with disjoint seed blocks: each its name's block, or, if an earlier row holds it, the next free
    one (so adding a row never moves another row's seeds)."""
    taken: set[int] = set()
    out = []
    for row in rows:
        block = _name_block(row.name)
        while block in taken:
            block = (block + 1) % 1000
        taken.add(block)
        out.append(dataclasses.replace(row, block=block))
    return out


ROWS: list[Row] = _with_blocks(_rows())


def row_names() -> list[str]:
    """The suite's row names, in table order."""
    return [r.name for r in ROWS]


def row_named(name: str) -> Row:
    """The suite row called ``name``, or ``ROW@FIELD`` for a movable row on another base field (``on_field``); a
    ValueError listing the rows otherwise (the probes' ``--row``)."""
    if "@" in name:
        base, _, field = name.partition("@")
        return on_field(row_named(base), field)
    for row in ROWS:
        if row.name == name:
            return row
    raise ValueError(f"--row {name!r} is not a suite row; rows are {sorted(row_names())}")


def select_rows(patterns: Sequence[str] | None) -> list[Row]:
    """The rows matching any of the shell ``patterns`` (all rows for None); an unmatched pattern raises."""
    if not patterns:
        return list(ROWS)
    out = []
    for p in patterns:
        hit = [r for r in ROWS if fnmatch.fnmatch(r.name, p)]
        if not hit:
            raise ValueError(f"--rows pattern {p!r} matches no row; rows are {row_names()}")
        out += [r for r in hit if r not in out]
    return out
