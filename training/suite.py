"""The held-out evaluation suite: one layout family or scenario per row, baselines and learned policies in one table.

``python -m training.suite --policy PATH --out DIR`` runs every row (200 episodes each by default) for the
baselines and each ``--policy``, and writes ``suite.md`` (the tables and a PASS/FAIL verdict per row and
learned policy), ``suite.json`` (everything, with the verdicts' checks) and ``suite.csv`` (one line per
episode). ``--short`` runs a few episodes per row; ``--skip K`` leaves out each row's first K seeds (fresh
seeds after a choice made on the first ones); ``--field hpf`` runs the generated 2-D rows' layouts on the other
base field of the training mixture (``training.suite_rows.on_field``: the same seeds, rows named ``ROW@hpf``;
the registered scenarios, the 3-D row and the rows built on tapf's attraction cap are left out); ``--render DIR``
writes ``suite.md`` again from ``DIR/suite.json``. CI runs a short form through ``tests/test_suite.py``.

Rows (``ROWS``; ``--list`` prints them): held-out trap families drawn by ``training.heldout`` (a generator
apart from ``training.families``), the training ``cup`` family stretched past its ranges, open layouts
where the field alone arrives, swarms of 8 and 64 agents before a cup, a 3-D cup, and every registered
scenario. Layout and noise seeds lie in ``[SUITE_SEED_LOW, TRAIN_SEED_LOW)``: never drawn in training
(``training.vec_env`` draws at or above ``TRAIN_SEED_LOW``) and apart from the training run's own test and
validation seeds.

Baselines (``BASELINES``): ``zero`` (the field alone), ``escape`` (``baselines.policies.EscapeResidual``),
``wallfollow`` (``baselines.wall_follow``, Kim et al. 2024's rule-based switch) and ``shortest``
(``training.shortest_path``, the geodesic follower: an upper bound that knows the map); ``fastest``
(``training.fastest_path``, the minimum-time follower under the field and the action box) on request.

Per row and policy: ``success`` (all agents arrived before the horizon; Wilson 95 % interval), ``arrived``
(fraction of agents), ``path_ratio`` (mean over episodes where this policy and ``zero`` both succeed of the
path length over zero's), ``contacts`` (new agent-obstacle plus agent-agent contacts per agent and
episode). The bars a learned residual must meet are checked by :func:`verdict` (``BARS``).

Any policy plugs in: a :class:`baselines.policies.SimPolicy` (``reset_sim(sim)`` / ``act_sim(sim)`` on the
batched core, for policies with their own features), an object with ``act_batch(obs)`` (``training.policy``),
or any ``baselines.policies.Policy`` (``reset(env, seed)`` / ``act(observations)``, driven through a view
of all B worlds as one env).

The rows and their seeds are ``training.suite_rows``; the outputs (``suite.md``, ``suite.csv``, ``suite.json``)
``training.suite_report``; this module runs the policies and judges them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray

from baselines.metrics import mean_ci, wilson_interval
from baselines.policies import SimPolicy, load_policy
from baselines.records import machine_info
from swarm_env.config import ScenarioConfig
from swarm_env.fileio import atomic_write_text, check_output_folder
from swarm_env.sim import LayoutSampler, SwarmSim
from swarm_env.validation import require_choice
from training import evaluation
from training.fastest_path import FOLLOWERS
from training.suite_report import command_meta, pct, render_markdown, verdict_counts, write_outputs
from training.suite_rows import ROW_FIELDS, ROWS, SUITE_SEED_LOW, Row, on_field, select_rows

Array = NDArray[np.float64]

BASELINES = ("zero", "escape", "wallfollow", "shortest", "fastest")
#: The baselines a suite runs unless told otherwise (``fastest`` is asked for by name).
DEFAULT_BASELINES = ("zero", "escape", "wallfollow", "shortest")
EPISODES = 200
SHORT_EPISODES = 8

#: The bars a learned residual must meet, per row kind; ``easy`` applies to every row where ``zero`` reaches
#: ``easy_zero``.
BARS: dict[str, float] = {
    "trap_success": 0.90,  # learned success on a trap family
    "trap_gain": 0.50,  # over zero's, as a fraction
    "easy_zero": 0.95,  # zero's success from which a row counts as easy
    "easy_drop": 0.01,  # learned may be at most this far below zero's on an easy row
    "easy_path": 1.05,  # paired path-length ratio on an easy row
    "crowd8_success": 0.80,  # episodes where all 8 agents arrive
    "crowd64_arrived": 0.70,  # fraction of the 64 agents that arrive
}


# -- policies ------------------------------------------------------------------------------------------
def make_policy(spec: str) -> Any:
    """A policy from its spec: a baseline of ``BASELINES``, the path of a trained model, or ``PATH,PATH``: one
    trained model per world dimension (``ByDimension``)."""
    if spec in FOLLOWERS:
        return FOLLOWERS[spec]()
    if "," in spec:
        return ByDimension([load_policy(part) for part in spec.split(",")], spec)
    return load_policy(spec)


class ByDimension:
    """Trained models of different world dimensions as one policy (a ``SimPolicy``): each world runs the one of
    its dimension, e.g. a 2-D and a 3-D residual shipped together; a world of another dimension is refused."""

    def __init__(self, parts: Sequence[Any], name: str) -> None:
        dims = [int(getattr(p, "dim", 0)) for p in parts]
        if 0 in dims or len(set(dims)) < len(dims):
            raise ValueError(f"{name!r}: give one trained model per world dimension, got dimensions {dims}")
        self.name = name
        self.parts = {d: as_sim_policy(p) for d, p in zip(dims, parts, strict=True)}
        self.active: SimPolicy | None = None

    def reset_sim(self, sim: SwarmSim) -> None:
        if sim.dim not in self.parts:
            have = sorted(self.parts)
            raise ValueError(f"{self.name!r} has no model for {sim.dim}-D worlds, only for dimensions {have}")
        self.active = self.parts[sim.dim]
        self.active.reset_sim(sim)

    def act_sim(self, sim: SwarmSim) -> Array:
        if self.active is None:
            raise ValueError("ByDimension.act_sim called before reset_sim")
        return self.active.act_sim(sim)


class _WorldsAsEnv:
    """All B worlds of a ``SwarmSim`` seen as one env of ``B N`` agents, for policies with the env interface."""

    def __init__(self, sim: SwarmSim) -> None:
        self.sim, self.config = sim, sim.config
        self.possible_agents = [f"w{b}_drone_{i}" for b in range(sim.B) for i in range(sim.N)]
        self._obs = gymnasium.spaces.Box(-np.inf, np.inf, (sim.obs_dim,), np.float32)
        self._act = gymnasium.spaces.Box(-sim.config.u_max, sim.config.u_max, (sim.dim,), np.float32)

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._obs

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        return self._act


class _EnvPolicyOnSim:
    """A ``reset(env, seed)`` / ``act(...)`` policy driven on the batched core (``SimPolicy``)."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy

    def reset_sim(self, sim: SwarmSim) -> None:
        self.view = _WorldsAsEnv(sim)
        self.policy.reset(self.view, None)

    def act_sim(self, sim: SwarmSim) -> Array:
        obs = sim.observe().reshape(sim.B * sim.N, -1)
        if hasattr(self.policy, "act_batch"):
            return np.asarray(self.policy.act_batch(obs), float).reshape(sim.B, sim.N, sim.dim)
        live = np.flatnonzero(~sim.arrived.reshape(-1))
        names = self.view.possible_agents
        acts = self.policy.act({names[k]: obs[k] for k in live})
        u = np.zeros((sim.B * sim.N, sim.dim))
        if live.size:
            u[live] = np.stack([np.asarray(acts[names[k]], float) for k in live])
        return u.reshape(sim.B, sim.N, sim.dim)


def as_sim_policy(policy: Any) -> SimPolicy:
    """``policy`` on the batched core: itself if it is a ``SimPolicy``, else wrapped (module doc)."""
    if isinstance(policy, SimPolicy):
        return policy
    if not (hasattr(policy, "reset") and (hasattr(policy, "act") or hasattr(policy, "act_batch"))):
        raise ValueError(f"{type(policy).__name__} has neither reset_sim/act_sim nor reset/act")
    return _EnvPolicyOnSim(policy)


# -- running -------------------------------------------------------------------------------------------
def rollout(
    config: ScenarioConfig, sampler: LayoutSampler | None, seeds: Sequence[int], policy: Any
) -> dict[str, Array]:
    """One episode per seed, all worlds stepped together; per-episode metrics ``(E,)`` (``path`` ``(E, N)``)."""
    pol = as_sim_policy(policy)
    ep = evaluation.rollout(config, seeds, pol, sampler)  # the one rollout loop, shared with training's evaluation
    return {
        "seed": np.asarray(seeds, float),
        "success": ep["success"],
        "arrived": ep["arrived"],
        "path": ep["path_length"],
        "contacts": ep["collisions"] / config.n_agents,  # a layout family keeps the scenario's agent count
        "time": ep["time"],
    }


def _nan_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 6)


def summarize(ep: dict[str, Array], zero: dict[str, Array] | None) -> dict[str, Any]:
    """Row metrics of one policy from its episodes ``ep``, paired with zero's episodes on the same seeds."""
    n = len(ep["success"])
    k = float(ep["success"].sum())
    lo, hi = wilson_interval(int(k), n)[1:]
    out: dict[str, Any] = {
        "episodes": n,
        "success": k / n,
        "success_ci": [lo, hi],
        "arrived": float(ep["arrived"].mean()),
        "arrived_ci": list(mean_ci(ep["arrived"])[1:]),
        "contacts": float(ep["contacts"].mean()),
        "path": _nan_none(mean_ci(ep["path"][ep["success"] > 0])[0]),
        "path_ratio": None,
        "path_ratio_ci": [None, None],
        "paired": 0,
    }
    if zero is not None:
        both = (ep["success"] > 0) & (zero["success"] > 0)
        if both.any():
            m, a, b = mean_ci(ep["path"][both] / np.maximum(zero["path"][both], 1e-12))
            out.update(path_ratio=_nan_none(m), path_ratio_ci=[_nan_none(a), _nan_none(b)], paired=int(both.sum()))
    return out


def verdict(row: Row, results: dict[str, dict[str, Any]], policy: str) -> dict[str, Any]:
    """The bars for ``policy`` on ``row``: ``{"verdict": "PASS" | "FAIL" | "-", "checks": [...]}``.

    ``results`` maps policy labels (``zero``, ``wallfollow``, ``policy``) to their ``summarize`` output or
    ``{"refused": why}``; a refused policy fails every bar that applies, a bar needing a missing baseline
    is left out.
    """
    zero, wf, me = results.get("zero"), results.get("wallfollow"), results.get(policy)
    ok = lambda r: r is not None and "refused" not in r  # noqa: E731
    checks: list[dict[str, Any]] = []

    def check(name: str, value: float | None, op: str, bound: float | None) -> None:
        if bound is None:
            return
        passed = value is not None and (value >= bound - 1e-12 if op == ">=" else value <= bound + 1e-12)
        checks.append({"bar": name, "value": value, "op": op, "bound": round(bound, 6), "pass": bool(passed)})

    def val(key: str) -> Any:
        return me[key] if ok(me) else None

    def z(key: str) -> Any:
        return zero[key] if ok(zero) else None

    if row.kind == "trap":
        check("success", val("success"), ">=", BARS["trap_success"])
        gain = None if z("success") is None else z("success") + BARS["trap_gain"]
        check("success vs zero + 50 pts", val("success"), ">=", gain)
        check("success vs wallfollow", val("success"), ">=", wf["success"] if ok(wf) else None)
    elif row.kind == "crowd8":
        check("success", val("success"), ">=", BARS["crowd8_success"])
    elif row.kind == "crowd64":
        check("agents arrived", val("arrived"), ">=", BARS["crowd64_arrived"])
        check("contacts per agent vs zero", val("contacts"), "<=", z("contacts"))
    elif row.kind == "scenario":
        check("success vs zero", val("success"), ">=", z("success"))
    if z("success") is not None and z("success") >= BARS["easy_zero"]:
        check("easy: success vs zero - 1 pt", val("success"), ">=", z("success") - BARS["easy_drop"])
        if ok(me) and me["paired"]:
            check("easy: path ratio", me["path_ratio"], "<=", BARS["easy_path"])
        check("easy: contacts per agent vs zero", val("contacts"), "<=", z("contacts"))
    status = "-" if not checks else ("PASS" if all(c["pass"] for c in checks) else "FAIL")
    return {"verdict": status, "checks": checks}


def run_order(policies: dict[str, Any], episodes: int, baselines: Sequence[str], skip: int = 0) -> list[str]:
    """The labels a run steps, baselines first (``zero`` always); ValueError for bad episodes, skip, baselines
    or a policy label that is a baseline's name."""
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    if not isinstance(skip, int) or isinstance(skip, bool) or skip < 0:
        raise ValueError(f"skip must be a non-negative integer, got {skip!r}")
    unknown = [b for b in baselines if b not in BASELINES]
    if unknown:
        raise ValueError(f"baselines must be among {BASELINES}, got {unknown}")
    clash = [k for k in policies if k in BASELINES]
    if clash:
        raise ValueError(f"policy labels {clash} clash with baseline names; pass another label")
    return [b for b in BASELINES if b in baselines or b == "zero"] + list(policies)


def run_suite(
    policies: dict[str, Any],
    rows: Sequence[Row] | None = None,
    episodes: int = EPISODES,
    baselines: Sequence[str] = DEFAULT_BASELINES,
    progress: Callable[[str], None] | None = None,
    skip: int = 0,
) -> dict[str, Any]:
    """Run ``rows`` (all by default) for the ``baselines`` and the learned ``policies`` (label -> policy or
    spec), each row on its seeds after the first ``skip``; the JSON-ready result: per row its metrics per
    policy, the verdict per learned policy, and the per-episode records."""
    order = run_order(policies, episodes, baselines, skip)
    out_rows, records = [], []
    for row in rows or ROWS:
        cfg, sampler = row.build()
        seeds = row.seeds(max(1, episodes // 4) if row.kind == "crowd64" and episodes < EPISODES else episodes, skip)
        results: dict[str, dict[str, Any]] = {}
        zero_ep = None
        seconds: dict[str, float] = {}
        for label in order:
            spec = policies.get(label, label)
            t0 = time.perf_counter()
            try:
                policy = make_policy(spec) if isinstance(spec, str) else spec
                ep = rollout(cfg, sampler, seeds, policy)
            except ValueError as err:
                results[label] = {"refused": str(err)}
                continue
            finally:
                seconds[label] = round(time.perf_counter() - t0, 2)
            if label == "zero":
                zero_ep = ep
            results[label] = summarize(ep, zero_ep)
            for e in range(len(seeds)):
                records.append({"row": row.name, "policy": label, **{k: _nan_none(float(v[e])) for k, v in ep.items()}})
        verdicts = {label: verdict(row, results, label) for label in policies}
        out_rows.append(
            {
                "row": row.name,
                "kind": row.kind,
                "description": row.description,
                "dim": row.dim,
                "n_agents": cfg.n_agents,
                "field": cfg.field,
                "u_max": cfg.u_max,
                "horizon": cfg.horizon,
                "seeds": [seeds[0], seeds[-1]],
                "results": results,
                "verdicts": verdicts,
                "seconds": seconds,
            }
        )
        if progress:
            shown = ", ".join(f"{k} {pct(v)}" for k, v in results.items())
            progress(f"{row.name}: {shown}")
    return {
        "policies": {k: (v if isinstance(v, str) else type(v).__name__) for k, v in policies.items()},
        "baselines": [b for b in order if b not in policies],
        "episodes": episodes,
        "skip": skip,
        "bars": BARS,
        "rows": out_rows,
        "records": records,
    }


# -- CLI -----------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m training.suite", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="[LABEL=]PATH",
        help="a learned policy to judge (repeatable): a model path, or PATH,PATH (one model per world dimension), "
        "optionally labelled",
    )
    p.add_argument("--out", help="output folder (suite.md, suite.json, suite.csv)")
    p.add_argument("--episodes", type=int, default=None, help=f"episodes per row (default {EPISODES})")
    p.add_argument(
        "--skip",
        type=int,
        default=0,
        metavar="K",
        help="leave out each row's first K seeds: seeds K to K + episodes - 1 of its block (default 0)",
    )
    p.add_argument("--short", action="store_true", help=f"the CI form: {SHORT_EPISODES} episodes per row")
    p.add_argument("--rows", action="append", default=[], metavar="PATTERN", help="only rows matching (repeatable)")
    p.add_argument(
        "--field",
        default="tapf",
        help=f"the base field of the generated 2-D rows, one of {', '.join(ROW_FIELDS)} (default tapf, their own); "
        "the rows that cannot move are left out",
    )
    p.add_argument(
        "--baselines",
        default=",".join(DEFAULT_BASELINES),
        help=f"comma-separated baselines among {','.join(BASELINES)} (zero always runs)",
    )
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty output folder")
    p.add_argument("--list", action="store_true", help="list the rows and exit")
    p.add_argument("--render", metavar="DIR", help="write DIR/suite.md again from DIR/suite.json, and exit")
    p.add_argument("--threads", type=int, default=1, help="torch threads for learned policies (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no line per row on stderr")
    p.add_argument(
        "--spread",
        default="",
        metavar="LABEL,LABEL,...",
        help="the learned policies the joint table spans, e.g. the training seeds of one config (default: all)",
    )
    return p


def parse_policies(specs: Sequence[str]) -> dict[str, str]:
    """``[LABEL=]PATH`` specs as label -> path (the label defaults to the file name; ``PATH,PATH``: one model per
    world dimension, ``make_policy``); a repeated label raises."""
    out: dict[str, str] = {}
    for s in specs:
        head, eq, rest = s.partition("=")
        # An "=" after a "#" belongs to a model option (``PATH#path_agree=1``), not to a label.
        label, path = (head, rest) if eq and "#" not in head else ("", s)
        label = label or Path(path.rstrip("/")).name.removesuffix(".zip") or path
        if label in out:
            raise ValueError(f"--policy label {label!r} given twice; label them as LABEL=PATH")
        out[label] = path
    return out


def rows_on_field(rows: Sequence[Row], field: str, say: Callable[[str], None] | None = None) -> list[Row]:
    """The selected ``rows`` on the base ``field`` (``on_field``): those that cannot move are left out (and named
    to ``say``); none left raises."""
    require_choice("--field", field, ROW_FIELDS)
    if field == "tapf":
        return list(rows)
    moved = [on_field(r, field) for r in rows if r.movable]
    if not moved:
        raise ValueError(f"--field {field}: none of the selected rows can run on it; the generated 2-D rows can")
    left = [r.name for r in rows if not r.movable]
    if left and say:
        say(f"--field {field}: left out {len(left)} rows that cannot move: {', '.join(left)}")
    return moved


def main(argv: Sequence[str] | None = None) -> int:
    """The suite's entry point; returns the exit status (2 for bad input)."""
    args = build_parser().parse_args(argv)
    try:
        if args.list:
            for r in ROWS:
                print(f"{r.name:32s} {r.kind:9s} {r.description}")
            return 0
        if args.render:
            path = Path(args.render) / "suite.json"
            if not path.is_file():
                raise ValueError(f"--render: no suite.json in {args.render!r}")
            data = json.loads(path.read_text())
            atomic_write_text(path.with_name("suite.md"), render_markdown(data, data.get("meta", {})))
            print(f"report: {path.with_name('suite.md')}")
            return 0
        if not args.out:
            raise ValueError("--out is required")
        out = Path(args.out)
        check_output_folder(out, args.overwrite)
        if args.episodes is not None and args.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
        episodes = args.episodes or (SHORT_EPISODES if args.short else EPISODES)
        if args.skip < 0:
            raise ValueError(f"--skip must be a non-negative integer, got {args.skip}")
        if args.threads < 1:
            raise ValueError(f"--threads must be a positive integer, got {args.threads}")
        specs = parse_policies(args.policy)
        spread = [label for label in args.spread.split(",") if label]
        unknown = [label for label in spread if label not in specs]
        if unknown:
            raise ValueError(f"--spread names {unknown}, which are not --policy labels {sorted(specs)}")
        if specs:
            import torch

            torch.set_num_threads(args.threads)
        policies = {label: make_policy(path) for label, path in specs.items()}  # a bad path fails before any row
        baselines = [b for b in args.baselines.split(",") if b]
        t0 = time.perf_counter()
        say = None if args.no_progress else (lambda s: print(s, file=sys.stderr, flush=True))
        rows = rows_on_field(select_rows(args.rows), args.field, say)
        res = run_suite(policies, rows, episodes, baselines, progress=say, skip=args.skip)
        res["policies"] = dict(specs)
        res["spread"] = spread
        meta = {**command_meta("training.suite", argv, t0), "machine": machine_info(), "seed_low": SUITE_SEED_LOW}
        write_outputs(out, res, meta)
    except ValueError as err:
        print(f"training.suite: error: {err}", file=sys.stderr)
        return 2
    for p in res["policies"]:
        print(f"{p}: {verdict_counts(res, p)}")
    print(f"{len(res['rows'])} rows in {meta['total_seconds']} s; report: {out / 'suite.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
