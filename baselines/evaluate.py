"""``swarm-eval``: run policies on named scenarios and write a report with tables, CSV/JSON and figures.

    swarm-eval --out reports/default                       # the default main job
    swarm-eval --scenario apf_vs_nf_a --field tapf --field navigation:k=1 --seeds 3 --out reports/a
    swarm-eval --scenario hpf_rect_corners --set sigma=0.01 --set field_params.gamma=2 --out reports/hpf
    swarm-eval --list                                      # scenarios, fields, policies
    swarm-eval --rerun reports/default/results.csv --episode 3
    swarm-eval --ray --out reports/default                 # every episode a Ray task (baselines.ray_runner)

Output folder: ``report.md``, ``results.csv`` and ``results.json`` (one entry per episode with its full
config, seed and policy), ``figures/*.png`` and, with ``--gif``, ``gifs/*.gif``. An existing non-empty
folder is refused unless ``--overwrite`` is given. Every file is written atomically.

This module runs the jobs and holds the command line; the jobs and their overrides are ``baselines.jobs``, the
records and their files ``baselines.records``, the animations ``baselines.animation``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from baselines import suite
from baselines.animation import VIDEO_FORMATS, require_video_format, write_gifs, write_videos
from baselines.jobs import Job, build_jobs, parse_assignment, parse_field_spec, plan_episodes
from baselines.metrics import MetricParams
from baselines.policies import SCRIPTED, load_policy
from baselines.records import Results, load_records, machine_info, metrics_match, results_csv
from baselines.runner import episode_record, rerun_record, run_episode
from swarm_env.fields import FIELD_MODULES
from swarm_env.fileio import atomic_write_text, check_output_folder
from swarm_env.scenarios import get_scenario, scenario_names


def run_jobs(
    jobs: list[Job],
    policies: Sequence[str],
    n_seeds: int,
    seed_start: int,
    params: MetricParams,
    progress: bool = True,
) -> Results:
    """Every runnable job x policy x seed, with a progress bar; policy load failures raise ValueError."""
    from tqdm import tqdm

    loaded = {spec: load_policy(spec) for spec in policies}
    plan = plan_episodes(jobs, policies, n_seeds, seed_start)
    res = Results(jobs=list(jobs), policies=list(policies))
    t0 = time.perf_counter()
    bar = tqdm(plan, desc="episodes", unit="ep", disable=not progress, file=sys.stderr, dynamic_ncols=True)
    for job, spec, seed in bar:
        bar.set_postfix_str(f"{job.scenario} {job.label} {spec}", refresh=False)
        try:
            ep = run_episode(job.config, loaded[spec], seed, policy_spec=spec)
        except ValueError as err:  # e.g. a trained policy's action outside the action space
            res.failures.append({"scenario": job.scenario, "field_label": job.label, "policy": spec, "error": str(err)})
            continue
        record = episode_record(
            ep, params, episode=len(res.records), scenario=job.scenario, field_label=job.label, field=job.config.field
        )
        res.records.append(record)
        res.episodes.setdefault((job.scenario, job.label, spec), ep)
    res.seconds = time.perf_counter() - t0
    return res


def write_outputs(
    out: Path,
    res: Results,
    meta: dict[str, Any],
    figures: bool = True,
    gif: bool = False,
    started: float | None = None,
    video: str | None = None,
) -> Path:
    """Write results.json, results.csv, the figures, optional GIFs and videos and report.md into ``out``; the
    report's path. ``started`` (a ``time.perf_counter()`` value) puts the total wall time into the report and
    the JSON."""
    from baselines import report

    out.mkdir(parents=True, exist_ok=True)
    skipped = [{"scenario": j.scenario, "field_label": j.label, "error": j.error} for j in res.jobs if j.error]

    def write_json() -> None:
        payload = {
            "meta": meta,
            "episodes": res.records,
            "skipped": skipped,
            "failures": res.failures,
            "findings": res.findings,
        }
        atomic_write_text(out / "results.json", json.dumps(payload, indent=1, allow_nan=False) + "\n", out)

    write_json()  # the data first, so that a failing figure never loses a run
    atomic_write_text(out / "results.csv", results_csv(res.records), out)
    figs: dict[str, Any] = {}
    if figures and res.records:
        from baselines import figures as fig
        from baselines.quadrotor_report import write_quadrotor_figures

        figs = fig.write_figures(out, res)
        configs: dict[str, Any] = {}
        for (scenario, _, _), ep in res.episodes.items():
            configs.setdefault(scenario, ep.config)
        figs["quadrotor"] = write_quadrotor_figures(out, configs)
    gifs = write_gifs(out, res) if gif and res.records else []
    if video and res.records:
        gifs += write_videos(out, res, video)
    if started is not None:
        meta["total_seconds"] = round(time.perf_counter() - started, 2)
        write_json()
    path = out / "report.md"
    atomic_write_text(path, report.render(res, meta, figs, gifs), out)
    return path


# -- CLI -----------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="swarm-eval",
        description="Evaluate policies (scripted baselines or a trained model) on named scenarios and write a "
        "report (report.md, results.csv, results.json, figures).",
    )
    p.add_argument("--out", default="reports/default", help="output folder (default: %(default)s)")
    p.add_argument("--overwrite", action="store_true", help="write into an existing non-empty output folder")
    p.add_argument(
        "--scenario",
        action="append",
        default=[],
        metavar="NAME|PATH",
        help="scenario name or TOML path, repeatable (default: the seeds' scenarios; see --list)",
    )
    p.add_argument(
        "--field",
        action="append",
        default=[],
        metavar="NAME[:k=v,...]",
        help="field to run on every scenario, repeatable, e.g. tapf or navigation:k=2 (default: each scenario's "
        "own field and the one its seed compares it with)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        dest="sets",
        metavar="KEY=VALUE",
        help="override a scenario field (TOML value), repeatable: sigma=0.01, field_params.k_att=1, "
        "target_path.speed=0.2",
    )
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="|".join([*SCRIPTED, "PATH"]),
        help=f"policy, repeatable (default: {' '.join(suite.DEFAULT_POLICIES)}); a PATH is a model zip this project "
        "wrote, read as code-free data (nothing in it is unpickled or run; other archives are refused)",
    )
    p.add_argument("--seeds", type=int, default=suite.DEFAULT_SEEDS, help="seeds per stochastic setting (%(default)s)")
    p.add_argument("--seed-start", type=int, default=0, help="first seed (%(default)s)")
    p.add_argument("--track-range", type=float, default=MetricParams.track_range, help="tracking range, m")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--gif", action="store_true", help="also write a GIF of one episode per scenario (imageio)")
    p.add_argument(
        "--video",
        choices=VIDEO_FORMATS,
        help="also write a video of one episode per scenario: mp4 (imageio-ffmpeg) or webp",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--ray",
        action="store_true",
        help="run each episode as a Ray task (the cluster in RAY_ADDRESS, else a local Ray); same results",
    )
    p.add_argument("--list", action="store_true", help="list scenarios, fields and policies, then exit")
    p.add_argument(
        "--rerun",
        metavar="RESULTS",
        help="re-run episodes of a results.csv/json and compare metrics (models named there are read as code-free "
        "data, as with --policy)",
    )
    p.add_argument("--episode", type=int, action="append", default=[], help="with --rerun: episode id(s)")
    return p


def _list() -> str:
    lines = ["scenarios:"]
    for name in scenario_names():
        cfg = get_scenario(name)
        first = cfg.description.split(". ")[0].rstrip(".")
        lines.append(f"  {name:28s} {cfg.n_agents:3d} agent(s)  field {cfg.field:10s} {first}")
    lines.append("fields: " + " ".join(sorted(FIELD_MODULES)))
    lines.append("policies: " + " ".join(SCRIPTED) + " PATH (a trained model, loaded by training.policy.load)")
    lines.append("default job: " + " ".join(suite.default_scenarios(scenario_names())))
    return "\n".join(lines)


def _rerun(path: str, episodes: Sequence[int]) -> int:
    records = load_records(path)
    chosen = [r for r in records if not episodes or r["episode"] in episodes]
    if not chosen:
        raise ValueError(f"--episode {list(episodes)} matches no episode of {path}")
    failed = 0
    for r in chosen:
        new = rerun_record(r)
        bad = metrics_match(r["metrics"], new["metrics"])
        status = "reproduced" if not bad else f"DIFFERS in {bad}"
        print(
            f"episode {r['episode']} ({r['scenario']}, {r['field_label']}, {r['policy']}, seed {r['seed']}): {status}"
        )
        failed += bool(bad)
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """The ``swarm-eval`` entry point; returns the exit status (2 for bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.list:
            print(_list())
            return 0
        if args.rerun:
            return _rerun(args.rerun, args.episode)
        if args.seeds <= 0:
            raise ValueError(f"--seeds must be a positive integer, got {args.seeds}")
        if args.video:
            require_video_format(args.video)
        params = MetricParams(track_range=args.track_range)
        out = Path(args.out)
        check_output_folder(out, args.overwrite)
        names = args.scenario or suite.default_scenarios(scenario_names())
        fields = [parse_field_spec(f) for f in args.field]
        sets = [parse_assignment(s, "--set") for s in args.sets]
        policies = args.policy or list(suite.DEFAULT_POLICIES)
        t0 = time.perf_counter()
        jobs = build_jobs(names, fields, sets)
        if args.ray:
            from baselines.ray_runner import run_jobs_ray as runner
        else:
            runner = run_jobs
        res = runner(jobs, policies, args.seeds, args.seed_start, params, progress=not args.no_progress)
        findings_seconds = None
        if not args.scenario and not args.field and not args.sets:  # the default job: the seeds' sweeps too
            from baselines import findings

            t_find = time.perf_counter()
            res.findings = findings.run_all()
            findings_seconds = round(time.perf_counter() - t_find, 2)
        meta = {
            "command": "swarm-eval " + " ".join(argv if argv is not None else sys.argv[1:]),
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "scenarios": list(names),
            "expected_missing": [n for n in suite.EXPECTED if n not in scenario_names()] if not args.scenario else [],
            "policies": policies,
            "seeds": args.seeds,
            "seed_start": args.seed_start,
            "metric_params": params.__dict__,
            "machine": machine_info(),
            "episode_seconds": round(res.seconds, 2),
            "findings_seconds": findings_seconds,
        }
        path = write_outputs(out, res, meta, figures=not args.no_figures, gif=args.gif, started=t0, video=args.video)
        total = time.perf_counter() - t0
    except ValueError as err:
        print(f"swarm-eval: error: {err}", file=sys.stderr)
        return 2
    for j in res.jobs:
        if j.error:
            print(f"skipped {j.scenario} / {j.label}: {j.error}", file=sys.stderr)
    for f in res.failures:
        print(f"failed {f['scenario']} / {f['field_label']} / {f['policy']}: {f['error']}", file=sys.stderr)
    print(f"{len(res.records)} episodes in {total:.1f} s; report: {path}")
    if not res.records:
        print("swarm-eval: error: no episode ran (see above)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
