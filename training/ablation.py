"""``python -m training.ablation``: which observation blocks carry a trained residual's success.

    python -m training.ablation --policy training/models/mix --rows 'trap_*' --rows swarm8_u --episodes 50 --out DIR

The policy runs the evaluation suite's rows (``training.suite``) as trained, then with each block of its
goal-frame observation (``training.observation``: ``rays``, ``history``, ``neighbors``, ``heading``) shown
as an empty world would show it (free rays, no motion, no neighbours, the goal along x), and with rays that
pass parked agents (``parked``, for an observer with ``observer.parked``), on the same held-out seeds, beside
the zero residual. Writes ``ablation.md`` and ``ablation.json`` into ``--out`` (atomically).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarm_env.fileio import atomic_write_text

VARIANTS = ("full", "rays", "history", "neighbors", "heading", "parked")


def run(policy_path: str, rows: Sequence[str], episodes: int) -> dict[str, Any]:
    """The suite's result for the full policy and one variant per blanked block."""
    from training import suite
    from training.policy import load

    base = load(policy_path)
    blocks = base.actor.config.blank_names() if getattr(base, "actor", None) is not None else []
    if not blocks:
        raise ValueError(f"{policy_path}: not a model trained with the residual observer")
    policies: dict[str, Any] = {"full": base}
    for name in VARIANTS[1:]:
        if name in blocks:
            policies[f"no_{name}"] = load(f"{policy_path}#blank={name}")
    return suite.run_suite(policies, rows=suite.select_rows(list(rows)), episodes=episodes, baselines=("zero",))


def success_table(res: dict[str, Any]) -> list[str]:
    """A suite result as a Markdown table: per row, each policy's success % [Wilson 95 %] and agents arrived."""
    labels = [k for k in res["rows"][0]["results"]] if res["rows"] else []
    lines = ["| row | " + " | ".join(labels) + " |", "| --- |" + " --- |" * len(labels)]
    for row in res["rows"]:
        cells = []
        for label in labels:
            r = row["results"].get(label, {})
            if "success" not in r:
                cells.append("refused")
                continue
            lo, hi = r["success_ci"]
            cell = f"{100 * r['success']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"
            if r.get("arrived") is not None and r["arrived"] < 1:
                cell += f" ({100 * r['arrived']:.0f} % arrived)"
            cells.append(cell)
        lines.append(f"| `{row['row']}` | " + " | ".join(cells) + " |")
    return lines


def markdown(res: dict[str, Any], policy_path: str, episodes: int) -> str:
    """One line per suite row: success (and agents arrived) of zero, full and each blanked variant."""
    lines = [f"# Input ablation of `{policy_path}` ({episodes} episodes per row, the suite's held-out seeds)", ""]
    lines += success_table(res)
    lines += ["", "`no_X`: the same trained policy with block X of its observation shown empty."]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m training.ablation", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", required=True, help="a model trained with the residual observer")
    p.add_argument("--rows", action="append", default=[], help="suite row patterns (repeatable; default trap_*)")
    p.add_argument("--episodes", type=int, default=50, help="episodes per row (default 50)")
    p.add_argument("--out", type=Path, required=True, help="folder for ablation.md and ablation.json")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    try:
        res = run(args.policy, args.rows or ["trap_*"], args.episodes)
    except ValueError as err:
        print(f"ablation: error: {err}", file=sys.stderr)
        return 2
    res.pop("records", None)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "ablation.json", json.dumps(res, indent=1, default=str))
    atomic_write_text(args.out / "ablation.md", markdown(res, args.policy, args.episodes))
    print((args.out / "ablation.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
