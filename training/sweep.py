"""Where in a suite row's layouts a policy fails: the row's generator with one of its ranges cut into bands.

``python -m training.sweep --row trap_l --param behind --edges 1,1.5,2,3 --policy LABEL=PATH --out DIR`` runs
the row's layout generator (``training.suite_rows``) with the range ``param`` narrowed to each band
``[edges[k], edges[k + 1]]``, every band on the row's own held-out seeds, for ``zero``, the chosen
baselines and each ``--policy``, and writes ``sweep.md`` (success % with Wilson 95 % intervals, a line per
band) and ``sweep.json``. ``--params ROW`` lists the ranges a row's generator has (``width``, ``depth``,
``behind``, ``approach`` ... for the trap rows).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from collections.abc import Sequence
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.fileio import check_output_folder
from swarm_env.sim import LayoutSampler
from training.suite import EPISODES, make_policy, parse_policies, rollout, run_order, summarize
from training.suite_report import command_meta, success_cell, write_report
from training.suite_rows import Row, row_named


def _row(name: str) -> tuple[Row, Any]:
    """The suite row ``name`` and its layout generator (a dataclass sampler); ValueError otherwise."""
    row = row_named(name)
    _, sampler = row.build()
    if sampler is None or not dataclasses.is_dataclass(sampler):
        raise ValueError(f"row {name!r} has no layout generator with ranges (a fixed scenario)")
    return row, sampler


def range_params(sampler: Any) -> list[str]:
    """The fields of a dataclass ``sampler`` that hold a (low, high) range of numbers."""
    out = []
    for f in dataclasses.fields(sampler):
        v = getattr(sampler, f.name)
        if isinstance(v, tuple) and len(v) == 2 and all(isinstance(x, int | float) for x in v):
            out.append(f.name)
    return out


def banded(sampler: Any, param: str, low: float, high: float) -> LayoutSampler:
    """``sampler`` with its range ``param`` set to ``(low, high)``; the generator checks the new range."""
    names = range_params(sampler)
    if param not in names:
        raise ValueError(f"--param {param!r} is not a range of {type(sampler).__name__}; its ranges are {names}")
    try:
        return dataclasses.replace(sampler, **{param: (float(low), float(high))})
    except ValueError as err:
        raise ValueError(f"{param} = ({low}, {high}): {err}") from None


def parse_edges(text: str) -> list[float]:
    """Band edges from ``"1,1.5,2"``: at least two finite numbers, strictly increasing."""
    try:
        edges = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--edges must be comma-separated numbers, got {text!r}") from None
    if len(edges) < 2 or not all(math.isfinite(x) for x in edges) or any(b <= a for a, b in pairwise(edges)):
        raise ValueError(f"--edges must be at least two finite numbers, strictly increasing, got {text!r}")
    return edges


def run_sweep(
    row_name: str,
    param: str,
    edges: Sequence[float],
    policies: dict[str, Any],
    episodes: int = EPISODES,
    baselines: Sequence[str] = ("zero",),
    skip: int = 0,
) -> dict[str, Any]:
    """Per band of ``param`` (``edges``) the ``summarize`` metrics of each baseline and learned policy (label ->
    policy or spec) on ``episodes`` of the row's seeds after its first ``skip``; JSON-ready."""
    order = run_order(policies, episodes, baselines, skip)
    row, sampler = _row(row_name)
    samplers = [banded(sampler, param, lo, hi) for lo, hi in pairwise(edges)]  # all checked before a run
    seeds = row.seeds(episodes, skip)
    bands = []
    for (lo, hi), band in zip(pairwise(edges), samplers, strict=True):
        cfg = band(np.random.default_rng(0))
        results: dict[str, Any] = {}
        zero_ep = None
        for label in order:
            spec = policies.get(label, label)
            try:
                ep = rollout(cfg, band, seeds, make_policy(spec) if isinstance(spec, str) else spec)
            except ValueError as err:
                results[label] = {"refused": str(err)}
                continue
            zero_ep = ep if label == "zero" else zero_ep
            results[label] = summarize(ep, zero_ep)
        bands.append({"low": lo, "high": hi, "results": results})
    return {
        "row": row.name,
        "param": param,
        "range": list(getattr(sampler, param)),
        "seeds": [seeds[0], seeds[-1]],
        "episodes": episodes,
        "policies": {k: (v if isinstance(v, str) else type(v).__name__) for k, v in policies.items()},
        "order": order,
        "bands": bands,
    }


def render_markdown(res: dict[str, Any], meta: dict[str, Any]) -> str:
    """``sweep.md``: success % [Wilson 95 %] per band (a line) and policy (a column)."""
    order = res["order"]
    lines = [
        f"# Sweep of `{res['row']}` over `{res['param']}`",
        "",
        f"Command: `{meta.get('command', '')}`; created {meta.get('created', '')}; {meta.get('total_seconds', '')} s.",
        "",
        f"The row's own range of `{res['param']}`: {res['range'][0]}-{res['range'][1]}; seeds "
        f"{res['seeds'][0]}-{res['seeds'][1]} ({res['episodes']} episodes a band, the same seeds in every band). "
        "Success rate, % [Wilson 95 % interval].",
        "",
        f"| {res['param']} | " + " | ".join(order) + " |",
        "| --- | " + " | ".join("---" for _ in order) + " |",
    ]
    for band in res["bands"]:
        cells = [success_cell(band["results"].get(label)) for label in order]
        lines.append(f"| {band['low']:g}-{band['high']:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m training.sweep", description=__doc__.split("\n\n")[0])
    p.add_argument("--row", help="a suite row with a layout generator (python -m training.suite --list)")
    p.add_argument("--param", help="the generator's range to cut into bands (--params ROW lists them)")
    p.add_argument("--edges", help="band edges, comma-separated and increasing, e.g. 1,1.5,2,3")
    p.add_argument(
        "--policy", action="append", default=[], metavar="[LABEL=]PATH", help="a learned policy (repeatable)"
    )
    p.add_argument("--baselines", default="zero", help="comma-separated baselines (zero always runs; default zero)")
    p.add_argument("--episodes", type=int, default=EPISODES, help=f"episodes per band (default {EPISODES})")
    p.add_argument("--skip", type=int, default=0, metavar="K", help="leave out the row's first K seeds (default 0)")
    p.add_argument("--out", help="output folder (sweep.md, sweep.json)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty output folder")
    p.add_argument("--params", metavar="ROW", help="list the ranges of ROW's generator and exit")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """The sweep's entry point; returns the exit status (2 for bad input)."""
    args = build_parser().parse_args(argv)
    try:
        if args.params:
            _, sampler = _row(args.params)
            for name in range_params(sampler):
                print(f"{name:12s} {getattr(sampler, name)}")
            return 0
        for flag in ("row", "param", "edges", "out"):
            if not getattr(args, flag):
                raise ValueError(f"--{flag} is required")
        out = Path(args.out)
        check_output_folder(out, args.overwrite)
        if args.skip < 0:
            raise ValueError(f"--skip must be a non-negative integer, got {args.skip}")
        edges = parse_edges(args.edges)
        specs = parse_policies(args.policy)
        policies = {label: make_policy(path) for label, path in specs.items()}  # a bad path fails before any band
        t0 = time.perf_counter()
        baselines = [b for b in args.baselines.split(",") if b]
        res = run_sweep(args.row, args.param, edges, policies, args.episodes, baselines, args.skip)
        res["policies"] = dict(specs)
        meta = command_meta("training.sweep", argv, t0)
        write_report(out, "sweep", res, meta, render_markdown(res, meta))
    except ValueError as err:
        print(f"training.sweep: error: {err}", file=sys.stderr)
        return 2
    print(f"{len(res['bands'])} bands in {meta['total_seconds']} s; report: {out / 'sweep.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
