"""The command line shared by the probes of one policy on one suite row (``training.rescue``, ``training.opening``):
the arguments, the checks, the policy, the timing and the report."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from swarm_env.fileio import check_output_folder
from training.suite import EPISODES, make_policy, parse_policies
from training.suite_report import command_meta, write_report


def probe_parser(prog: str, description: str, row_help: str, stem: str) -> argparse.ArgumentParser:
    """The arguments every probe takes: ``--row``, ``--policy``, ``--out`` (``stem.md``, ``stem.json``),
    ``--episodes``, ``--skip`` and ``--overwrite``; a probe adds its own."""
    p = argparse.ArgumentParser(prog=prog, description=description)
    p.add_argument("--row", required=True, help=row_help)
    p.add_argument("--policy", required=True, help="the policy: [LABEL=]PATH of a model, or a scripted baseline")
    p.add_argument("--out", required=True, help=f"output folder ({stem}.md, {stem}.json)")
    p.add_argument("--episodes", type=int, default=EPISODES, help=f"episodes (default {EPISODES})")
    p.add_argument("--skip", type=int, default=0, help="leave out the row's first K seeds (default 0)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty output folder")
    return p


def run_probe(module: str, stem: str, args: argparse.Namespace, argv: Sequence[str] | None,
              probe: Callable[[Any], dict[str, Any]],
              render: Callable[[dict[str, Any], dict[str, Any]], str]) -> dict[str, Any] | None:  # fmt: skip
    """Check ``args``, run ``probe(policy)`` and write its report into ``args.out``; the result, or None after
    printing the error of bad input (the command then exits 2)."""
    try:
        out = Path(args.out)
        check_output_folder(out, args.overwrite)
        if args.episodes < 1 or args.skip < 0:
            raise ValueError(f"--episodes must be >= 1 and --skip >= 0, got {args.episodes} and {args.skip}")
        ((label, spec),) = parse_policies([args.policy]).items()
        t0 = time.perf_counter()
        res = {**probe(make_policy(spec)), "policy": label, "policy_path": spec}
        meta = command_meta(module, argv, t0)
        write_report(out, stem, res, meta, render(res, meta))
    except ValueError as err:
        print(f"{module}: error: {err}", file=sys.stderr)
        return None
    return res
