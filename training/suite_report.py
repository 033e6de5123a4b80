"""The held-out suite's outputs: ``suite.md`` (tables and verdicts), ``suite.csv`` and ``suite.json``."""

from __future__ import annotations

import csv
import io
import json
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from baselines.metrics import wilson_interval
from swarm_env.fileio import atomic_write_text


# -- reports -------------------------------------------------------------------------------------------
def pct(r: dict[str, Any] | None) -> str:
    if r is None:
        return "-"
    if "refused" in r:
        return "refused"
    return f"{100 * r['success']:.1f}"


def success_cell(r: dict[str, Any] | None) -> str:
    """A table cell: success % [Wilson 95 % interval], or "refused" or "-"."""
    if r is None:
        return "-"
    if "refused" in r:
        return "refused"
    lo, hi = r["success_ci"]
    return f"{100 * r['success']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def _num(x: float | None, fmt: str = "{:.3f}") -> str:
    return "-" if x is None else fmt.format(x)


def render_markdown(res: dict[str, Any], meta: dict[str, Any]) -> str:
    """``suite.md``: the success table (every policy), then per learned policy its metrics and verdicts."""
    pols = list(res["policies"])
    cols = res["baselines"] + pols
    lines = [
        "# Evaluation suite",
        "",
        f"Command: `{meta.get('command', '')}`; created {meta.get('created', '')}; "
        f"{meta.get('total_seconds', '?')} s on {meta.get('machine', {}).get('cpus', '?')} CPUs.",
        "",
        "Success rate, % [Wilson 95 % interval] (all agents of an episode arrive before the horizon)"
        + (f"; each row's seeds after its first {res['skip']}." if res.get("skip") else "."),
        "",
        "| row | kind | episodes | " + " | ".join(cols) + "".join(f" | {p}: bars" for p in pols) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in cols) + " | ---" * len(pols) + " |",
    ]
    for row in res["rows"]:
        n = next((r["episodes"] for r in row["results"].values() if "episodes" in r), 0)
        cells = [success_cell(row["results"].get(c)) for c in cols] + [row["verdicts"][p]["verdict"] for p in pols]
        lines.append(f"| `{row['row']}` | {row['kind']} | {n} | " + " | ".join(cells) + " |")
    lines += ["", "Rows:", ""] + [f"- `{r['row']}`: {r['description']}" for r in res["rows"]]
    for p in pols:
        summary = verdict_counts(res, p)
        lines += [
            "",
            f"## `{p}`: {summary}",
            "",
            "Agents arrived (fraction), path length over zero's on episodes both succeed (paired episodes), "
            "contacts per agent and episode (zero's in brackets), and the bars a learned residual must meet.",
            "",
            "| row | success % | agents arrived | path / zero (paired) | contacts per agent (zero) | verdict "
            "| failed bars |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for row in res["rows"]:
            r, z, v = row["results"].get(p), row["results"].get("zero"), row["verdicts"][p]
            failed = "; ".join(
                f"{c['bar']}: {_num(c['value'])} {c['op']} {_num(c['bound'])}" for c in v["checks"] if not c["pass"]
            )
            if r is None or "refused" in r:
                why = "-" if r is None else r["refused"].replace("|", "/")
                lines.append(f"| `{row['row']}` | refused | - | - | - | {v['verdict']} | {why} |")
                continue
            zc = _num(z["contacts"]) if z and "refused" not in z else "-"
            lines.append(
                f"| `{row['row']}` | {success_cell(r)} | {_num(r['arrived'])} | "
                f"{_num(r['path_ratio'])} ({r['paired']}) | {_num(r['contacts'])} ({zc}) | {v['verdict']} | {failed} |"
            )
    spread = [p for p in res.get("spread") or pols if p in pols]
    if len(spread) > 1:
        lines += ["", *spread_table(res, spread)]
    lines += [
        "",
        "Bars (`training.suite.BARS`): trap rows: success >= 90 %, >= zero + 50 points, >= wallfollow; "
        "rows where zero >= 95 %: success >= zero - 1 point, path ratio <= 1.05, contacts per agent <= zero's; "
        "`crowd8`: success >= 80 %; `crowd64`: agents arrived >= 70 %, contacts per agent <= zero's; "
        "scenarios: success >= zero's.",
        "",
    ]
    return "\n".join(lines)


def spread_table(res: dict[str, Any], pols: list[str]) -> list[str]:
    """The learned policies side by side (e.g. training seeds of one config): each one's success % (agents
    arrived on ``crowd64`` rows, their bar), ``F`` where its bar fails, mean (min-max) and how many meet it."""
    lines = [
        "## Learned policies together: success %, mean and range over " + ", ".join(pols),
        "",
        "`F`: that policy fails the row's bars; `crowd64` rows show the fraction of agents that arrive.",
        "",
        "| row | " + " | ".join(pols) + " | mean (min-max) | bars met by |",
        "| --- | " + " | ".join("---" for _ in pols) + " | --- | --- |",
    ]
    for row in res["rows"]:
        key = "arrived" if row["kind"] == "crowd64" else "success"
        cells, vals = [], []
        for p in pols:
            r, v = row["results"].get(p), row["verdicts"][p]["verdict"]
            if r is None or "refused" in r:
                cells.append("refused")
                continue
            vals.append(100 * r[key])
            cells.append(f"{vals[-1]:.1f}" + (" F" if v == "FAIL" else ""))
        verdicts = [row["verdicts"][p]["verdict"] for p in pols]
        met = "-" if all(v == "-" for v in verdicts) else f"{verdicts.count('PASS')} of {len(pols)}"
        spread = f"{np.mean(vals):.1f} ({min(vals):.1f}-{max(vals):.1f})" if vals else "-"
        lines.append(f"| `{row['row']}` | " + " | ".join(cells) + f" | {spread} | {met} |")
    return lines


def verdict_counts(res: dict[str, Any], policy: str) -> str:
    vs = [r["verdicts"][policy]["verdict"] for r in res["rows"]]
    return f"{vs.count('PASS')} PASS, {vs.count('FAIL')} FAIL, {vs.count('-')} without bars"


CSV_KEYS = ("row", "policy", "seed", "success", "arrived", "path", "contacts", "time")


def render_csv(res: dict[str, Any]) -> str:
    """``suite.csv``: one line per (row, policy, episode)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_KEYS, lineterminator="\n")
    w.writeheader()
    for r in res["records"]:
        w.writerow({k: (int(r[k]) if k == "seed" else r[k]) for k in CSV_KEYS})
    return buf.getvalue()


def write_outputs(out: Path, res: dict[str, Any], meta: dict[str, Any]) -> None:
    """``suite.json``, ``suite.csv`` and ``suite.md`` into ``out``, each written atomically."""
    payload = {"meta": meta, **{k: v for k, v in res.items() if k != "records"}}
    atomic_write_text(out / "suite.json", json.dumps(payload, indent=1, allow_nan=False) + "\n")
    atomic_write_text(out / "suite.csv", render_csv(res))
    atomic_write_text(out / "suite.md", render_markdown(res, meta))


def count_rate(k: int, n: int) -> dict[str, Any]:
    """``k`` of ``n`` with the rate and its Wilson 95 % interval (None where ``n`` is 0)."""
    if not n:
        return {"k": 0, "n": 0, "rate": None, "low": None, "high": None}
    rate, low, high = wilson_interval(int(k), int(n))
    return {"k": int(k), "n": int(n), "rate": float(rate), "low": float(low), "high": float(high)}


def count_cell(r: dict[str, Any], empty: str = "0 / 0") -> str:
    """A ``count_rate`` as a report's cell: ``k / n: rate % [low, high]`` (``empty`` where ``n`` is 0)."""
    if not r["n"]:
        return empty
    return f"{r['k']} / {r['n']}: {100 * r['rate']:.1f} % [{100 * r['low']:.1f}, {100 * r['high']:.1f}]"


def command_meta(module: str, argv: Sequence[str] | None, started: float) -> dict[str, Any]:
    """A report's provenance: the command line of ``python -m module`` (``argv``, or the process's), when it
    was written and the seconds since ``started`` (a ``time.perf_counter()``)."""
    return {
        "command": f"python -m {module} " + " ".join(argv if argv is not None else sys.argv[1:]),
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "total_seconds": round(time.perf_counter() - started, 1),
    }


def write_report(out: Path, stem: str, res: dict[str, Any], meta: dict[str, Any], markdown: str) -> None:
    """``stem.json`` (``res`` with ``meta``) and ``stem.md`` into ``out`` (created), each written atomically."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / f"{stem}.json", json.dumps({**res, "meta": meta}, indent=1, allow_nan=False) + "\n")
    atomic_write_text(out / f"{stem}.md", markdown)
