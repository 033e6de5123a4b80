"""The evaluation suite: held-out layouts, the baselines' behaviour, the bars' verdicts and the CLI's files."""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from baselines.policies import SimPolicy, load_policy
from baselines.wall_follow import APF, WF, WallFollower
from swarm_env.geometry import signed_distance
from swarm_env.scenarios import get_scenario
from swarm_env.sim import SwarmSim
from training import suite, suite_report, suite_rows
from training.heldout import TRAP_SHAPES, SwarmTrapLayout, TrapLayout
from training.shortest_path import ShortestPathFollower
from training.vec_env import TRAIN_SEED_LOW

#: Scales the short form of the whole suite (slow); CI runs the default, 1.
SLOW_SCALE = float(os.environ.get("SWARM_SLOW_SCALE", "1"))

MODEL = Path(__file__).resolve().parents[1] / "training" / "models" / "cup_tapf"


def _row(name: str) -> suite.Row:
    return next(r for r in suite.ROWS if r.name == name)


def _run(name: str, policy, episodes: int = 12) -> dict[str, np.ndarray]:
    row = _row(name)
    cfg, sampler = row.build()
    return suite.rollout(cfg, sampler, row.seeds(episodes), policy)


# -- layouts and seeds ---------------------------------------------------------------------------------
def test_every_row_draws_its_own_held_out_seeds():
    blocks = [set(r.seeds(200)) for r in suite.ROWS]
    for r, seeds in zip(suite.ROWS, blocks, strict=True):
        assert all(suite.SUITE_SEED_LOW <= s < TRAIN_SEED_LOW for s in seeds), r.name
    assert len(set().union(*blocks)) == 200 * len(blocks)  # no two rows share a seed
    cfg, sampler = _row("trap_u").build()
    with pytest.raises(ValueError, match="held out"):
        suite.rollout(cfg, sampler, [TRAIN_SEED_LOW], load_policy("zero"))


@pytest.mark.parametrize("shape", TRAP_SHAPES)
def test_trap_layouts_cover_every_orientation_and_keep_start_and_goal_clear(shape):
    base = suite_rows.trap_base()
    sampler = TrapLayout(base, shape, approach=(-2.0, 10.0))
    axes = []
    for seed in range(60):
        cfg = sampler(np.random.default_rng(seed))
        pts = np.asarray([*cfg.starts, *cfg.goals])
        assert np.all(pts > 0) and np.all(pts < 20)
        assert np.all(signed_distance(pts, cfg.obstacle_arrays()) > cfg.agent_radius)
        axes.append(np.subtract(cfg.goals[0], cfg.starts[0]))
    angles = np.arctan2(*np.asarray(axes).T[::-1])
    assert np.histogram(angles, bins=4, range=(-math.pi, math.pi))[0].min() >= 5


def test_layouts_are_drawn_from_the_seed():
    sampler = SwarmTrapLayout(suite_rows.trap_base(), n_agents=8)
    a, b = sampler(np.random.default_rng(7)), sampler(np.random.default_rng(7))
    assert a == b and a != sampler(np.random.default_rng(8))
    assert a.n_agents == 8 and len(a.obstacles) == 3


def test_bad_layout_parameters_name_the_field():
    with pytest.raises(ValueError, match="shape"):
        TrapLayout(suite_rows.trap_base(), "s")
    with pytest.raises(ValueError, match="width"):
        TrapLayout(suite_rows.trap_base(), "u", width=(3.0, 2.0))
    with pytest.raises(ValueError, match="spacing"):
        SwarmTrapLayout(suite_rows.trap_base(), spacing=0.1)


# -- the baselines' behaviour --------------------------------------------------------------------------
@pytest.mark.parametrize("row", ["trap_u", "trap_v", "trap_c", "trap_l", "inside_u"])
def test_held_out_traps_trap_the_field_but_a_way_round_exists(row):
    zero = _run(row, load_policy("zero"))
    best = _run(row, ShortestPathFollower())
    assert zero["success"].mean() == 0.0
    assert best["success"].mean() >= 0.75


def test_open_rows_are_solved_by_the_field_alone():
    for row in ("clutter", "free"):
        assert _run(row, load_policy("zero"))["success"].mean() == 1.0


def test_wall_following_escapes_where_the_field_stalls():
    zero = _run("inside_u", load_policy("zero"), 16)
    wf = _run("inside_u", WallFollower(), 16)
    assert zero["success"].mean() == 0.0 and wf["success"].mean() >= 0.4


def test_wall_follower_switches_on_a_stall_and_back_when_closer_and_free():
    cfg, sampler = _row("inside_u").build()
    sim = SwarmSim(cfg, 4, sampler=sampler)
    sim.reset(_row("inside_u").seeds(4))
    wf = WallFollower()
    wf.reset_sim(sim)
    modes, dist = [], []
    for _ in range(cfg.horizon):
        u = wf.act_sim(sim)
        modes.append(wf.mode.copy())
        dist.append(np.linalg.norm(sim.goal - sim.pos, axis=-1)[:, 0])
        sim.step(np.clip(u, -cfg.u_max, cfg.u_max))
    modes, dist = np.asarray(modes), np.asarray(dist)
    for k in range(4):
        entered = np.flatnonzero((modes[1:, k] == WF) & (modes[:-1, k] == APF)) + 1
        left = np.flatnonzero((modes[1:, k] == APF) & (modes[:-1, k] == WF)) + 1
        assert entered.size, "every agent starts inside a trap: it must stall and switch"
        for t in left:  # leaving: closer to the goal than at the last switch
            start = entered[entered < t].max()
            assert dist[t, k] < dist[start, k]


def test_batched_and_per_agent_faces_give_the_same_run():
    """The vectorised face (act_sim) and the env face (act on an observation dict) drive identical runs."""
    cfg, sampler = _row("swarm8_u").build()
    runs = []
    for policy in (WallFollower(), suite._EnvPolicyOnSim(WallFollower())):
        sim = SwarmSim(cfg, 3, sampler=sampler)
        sim.reset(_row("swarm8_u").seeds(3))
        policy.reset_sim(sim)
        for _ in range(120):
            sim.step(np.clip(policy.act_sim(sim), -cfg.u_max, cfg.u_max))
        runs.append(sim.pos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])


def test_shortest_path_parks_the_seeds_edge_case_round_the_parked_agents():
    """edge_parking (seed 000 case B): each agent's map leads to its own sliding point of the area's edge and
    round the agents parked there; all eight park, the swarm's path within 5 % of the field alone's (which
    parks them all too)."""
    cfg = get_scenario("edge_parking")
    lengths = {}
    for name, policy in (("zero", None), ("shortest", ShortestPathFollower())):
        sim = SwarmSim(cfg, 1)
        sim.reset([0])
        if policy is not None:
            policy.reset_sim(sim)
        length = 0.0
        for _ in range(cfg.horizon):
            before = sim.pos.copy()
            u = np.zeros(sim.pos.shape) if policy is None else policy.act_sim(sim)
            sim.step(np.clip(u, -cfg.u_max, cfg.u_max))
            length += float(np.linalg.norm(sim.pos - before, axis=-1).sum())
        assert sim.arrived.all(), name
        lengths[name] = length
    assert lengths["shortest"] <= 1.05 * lengths["zero"], lengths


def test_shortest_path_refuses_moving_goals_and_works_in_3d():
    with pytest.raises(ValueError, match="static goals"):
        suite.rollout(get_scenario("moving_target"), None, [0], ShortestPathFollower())
    assert _run("trap3d_u", ShortestPathFollower(), 12)["success"].mean() >= 0.75


def test_any_policy_face_plugs_in():
    assert isinstance(ShortestPathFollower(), SimPolicy) and isinstance(WallFollower(), SimPolicy)
    with pytest.raises(ValueError, match="reset"):
        suite.as_sim_policy(object())


def test_a_trained_2d_policy_runs_in_2d_and_is_refused_in_3d():
    res = suite.run_suite({"cup": str(MODEL)}, suite.select_rows(["free", "trap3d_u"]), 4, baselines=("zero",))
    free, three = res["rows"]
    assert free["results"]["cup"]["success"] == 1.0
    assert "refused" in three["results"]["cup"] and three["verdicts"]["cup"]["verdict"] == "FAIL"


def test_one_model_per_dimension_runs_each_row_with_the_model_of_its_dimension():
    three = MODEL.parent / "cup3d_sym_sw9"
    rows = suite.select_rows(["free", "trap3d_u"])
    pair = suite.run_suite({"pair": f"{MODEL},{three}"}, rows, 4, baselines=("zero",))["rows"]
    alone = suite.run_suite({"cup": str(MODEL), "3d": str(three)}, rows, 4, baselines=("zero",))["rows"]
    for both, one, label in zip(pair, alone, ("cup", "3d"), strict=True):
        assert both["results"]["pair"] == one["results"][label], both["row"]
    with pytest.raises(ValueError, match="one trained model per world dimension, got dimensions \\[2, 2\\]"):
        suite.make_policy(f"{MODEL},{MODEL}")
    lone = suite.ByDimension([suite.make_policy(str(MODEL))], "2-D only")
    assert "refused" in suite.run_suite({"lone": lone}, rows[1:], 2, baselines=("zero",))["rows"][0]["results"]["lone"]


def test_a_point_model_3d_policy_flies_the_quadrotor_on_the_point_layout():
    from swarm_env import SwarmEnv
    from swarm_env.spaces import ObservationLayout

    policy = load_policy(str(Path(__file__).resolve().parents[1] / "training" / "models" / "cup3d_sym_sw9"))
    env = SwarmEnv(get_scenario("quadrotor_moving_target"))
    obs, _ = env.reset(seed=0)
    policy.reset(env, 0)
    row = obs[env.agents[0]]
    point = ObservationLayout(3, 4, 4).size
    assert row.shape == (point + 6,) and policy.obs_dim == point  # attitude and body rates appended
    mean, _ = policy.model.predict(row[None, :point], deterministic=True)
    np.testing.assert_allclose(policy.act(obs)[env.agents[0]], np.clip(mean[0], -policy.u_max, policy.u_max))
    with pytest.raises(ValueError, match="k_neighbors, k_obstacles and dim must match"):
        policy.reset(SwarmEnv(get_scenario("quadrotor_moving_target").replace(k_obstacles=2)), 0)


# -- verdicts ------------------------------------------------------------------------------------------
def _r(success: float, arrived: float | None = None, contacts: float = 0.0, ratio: float | None = 1.0) -> dict:
    return {
        "success": success,
        "arrived": success if arrived is None else arrived,
        "contacts": contacts,
        "path_ratio": ratio,
        "paired": 10 if ratio is not None else 0,
    }


def test_trap_bars():
    row = _row("trap_u")
    ok = suite.verdict(row, {"zero": _r(0.0), "wallfollow": _r(0.3), "me": _r(0.92)}, "me")
    assert ok["verdict"] == "PASS" and len(ok["checks"]) == 3
    below_wf = suite.verdict(row, {"zero": _r(0.0), "wallfollow": _r(0.95), "me": _r(0.92)}, "me")
    assert below_wf["verdict"] == "FAIL"
    small_gain = suite.verdict(row, {"zero": _r(0.45), "wallfollow": _r(0.0), "me": _r(0.91)}, "me")
    assert [c["bar"] for c in small_gain["checks"] if not c["pass"]] == ["success vs zero + 50 pts"]
    refused = suite.verdict(row, {"zero": _r(0.0), "me": {"refused": "2-D only"}}, "me")
    assert refused["verdict"] == "FAIL"


def test_easy_crowd_and_scenario_bars():
    easy = _row("clutter")
    assert suite.verdict(easy, {"zero": _r(1.0), "me": _r(0.995, ratio=1.04)}, "me")["verdict"] == "PASS"
    assert suite.verdict(easy, {"zero": _r(1.0), "me": _r(0.985)}, "me")["verdict"] == "FAIL"
    assert suite.verdict(easy, {"zero": _r(1.0), "me": _r(1.0, ratio=1.06)}, "me")["verdict"] == "FAIL"
    assert suite.verdict(easy, {"zero": _r(1.0, contacts=0.1), "me": _r(1.0, contacts=0.2)}, "me")["verdict"] == "FAIL"
    crowd64 = _row("swarm64_u")
    good = {"zero": _r(0.0, 0.1, contacts=0.5), "me": _r(0.0, 0.72, contacts=0.4)}
    assert suite.verdict(crowd64, good, "me")["verdict"] == "PASS"
    assert suite.verdict(crowd64, {**good, "me": _r(0.0, 0.72, contacts=0.6)}, "me")["verdict"] == "FAIL"
    assert suite.verdict(_row("swarm8_u"), {"zero": _r(0.0), "me": _r(0.79)}, "me")["verdict"] == "FAIL"
    scen = _row("scenario:hpf_area")
    assert suite.verdict(scen, {"zero": _r(0.7), "me": _r(0.0)}, "me")["verdict"] == "FAIL"
    assert suite.verdict(_row("inside_u_cap2"), {"zero": _r(0.0), "me": _r(0.0)}, "me")["verdict"] == "-"


# -- CLI -----------------------------------------------------------------------------------------------
def test_cli_writes_the_three_files_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "suite"
    argv = [
        "--rows",
        "free",
        "--rows",
        "cup_train",
        "--episodes",
        "3",
        "--out",
        str(out),
        "--no-progress",
        "--policy",
        f"cup={MODEL}",
    ]
    assert suite.main(argv) == 0
    data = json.loads((out / "suite.json").read_text())
    assert [r["row"] for r in data["rows"]] == ["free", "cup_train"]
    assert set(data["rows"][0]["results"]) == {"zero", "escape", "wallfollow", "shortest", "cup"}
    md = (out / "suite.md").read_text()
    assert "| `cup_train` | trap | 3 |" in md and ("PASS" in md or "FAIL" in md)
    lines = (out / "suite.csv").read_text().splitlines()
    assert lines[0] == ",".join(suite_report.CSV_KEYS) and len(lines) == 1 + 2 * 5 * 3
    assert suite.main(argv) == 2  # not empty, no --overwrite
    assert suite.main(["--rows", "nope*", "--out", str(tmp_path / "x")]) == 2
    assert suite.main(["--episodes", "0", "--out", str(tmp_path / "y")]) == 2
    assert suite.main(["--skip", "-1", "--out", str(tmp_path / "z")]) == 2
    assert "--skip must be a non-negative integer, got -1" in capsys.readouterr().err
    # Seeds past a row's block would be another row's: refused before any row runs.
    assert suite.main(["--rows", "free", "--skip", "999990", "--episodes", "20", "--out", str(tmp_path / "w")]) == 2
    assert "within a row's block of 1000000 seeds, got 999990 + 20" in capsys.readouterr().err


def test_skip_runs_the_seeds_after_the_first_ones(tmp_path):
    """``--skip 2 --episodes 2`` runs each row's third and fourth seeds: the last two episodes of a 4-episode run,
    the same numbers; the report says which seeds."""
    rows = ["free", "cup_train"]
    whole = suite.run_suite({}, suite.select_rows(rows), 4, baselines=("zero", "escape"))
    assert suite.main(["--rows", "free", "--rows", "cup_train", "--episodes", "2", "--skip", "2", "--baselines",
                       "zero,escape", "--no-progress", "--out", str(tmp_path)]) == 0  # fmt: skip
    assert json.loads((tmp_path / "suite.json").read_text())["skip"] == 2
    assert "seeds after its first 2" in (tmp_path / "suite.md").read_text()
    later = suite.run_suite({}, suite.select_rows(rows), 2, baselines=("zero", "escape"), skip=2)
    for policy in ("zero", "escape"):
        for row in rows:
            mine = [r for r in later["records"] if r["row"] == row and r["policy"] == policy]
            ref = [r for r in whole["records"] if r["row"] == row and r["policy"] == policy][2:]
            assert [r["seed"] for r in mine] == [r["seed"] for r in ref] and mine == ref, (row, policy)


@pytest.mark.slow
def test_a_movable_row_runs_its_own_layouts_on_hpf_and_the_others_are_left_out(tmp_path, capsys):
    """``--field hpf`` (``suite_rows.on_field``, and ``ROW@hpf`` as a probe's row): the same seeds, starts, goals
    and obstacles, the field and gains
    of the training mixture's hpf components; a registered scenario, the 3-D row and ``inside_u`` (built on tapf's
    attraction cap) cannot move and are left out, by name; a bad field and a selection with nothing movable are
    refused with exit 2. On the held-out V traps the field alone frees a third at most, the shipped residual
    most (200 seeds: 33.5 % against 97.0 %, ``training/models/suite/hpf/suite.md``)."""
    from training.mixture import default_field_overrides

    row = suite_rows.row_named("trap_v")
    moved = suite_rows.on_field(row, "hpf")
    assert moved.name == "trap_v@hpf" and moved.seeds(5) == row.seeds(5) and moved.kind == "trap"
    assert suite_rows.on_field(row, "tapf") is row
    assert suite_rows.row_named("trap_v@hpf").seeds(5) == row.seeds(5)  # the probes' --row takes it too
    (cfg, sampler), (hcfg, hsampler) = row.build(), moved.build()
    hpf = default_field_overrides("hpf")
    assert (cfg.field, hcfg.field, hcfg.field_params) == ("tapf", "hpf", hpf["field_params"])
    for seed in row.seeds(3):
        a, b = sampler(np.random.default_rng(seed)), hsampler(np.random.default_rng(seed))
        assert (a.starts, a.goals, a.obstacles) == (b.starts, b.goals, b.obstacles)
        assert a.field == "tapf" and b.field == "hpf" and b.field_params == hpf["field_params"]
    for name in ("inside_u", "trap3d_u", "scenario:hpf_point"):
        with pytest.raises(ValueError, match=f"row '{name}' cannot run on another field"):
            suite_rows.row_named(f"{name}@hpf")
    with pytest.raises(ValueError, match="field must be one of"):
        suite_rows.on_field(row, "nf")
    assert suite.main(["--field", "nf", "--rows", "free", "--out", str(tmp_path / "a")]) == 2
    assert "--field must be one of" in capsys.readouterr().err
    assert suite.main(["--field", "hpf", "--rows", "scenario:*", "--out", str(tmp_path / "b")]) == 2
    assert "none of the selected rows can run on it" in capsys.readouterr().err
    shipped = str(MODEL.parent / "mix_dagger_field")
    argv = ["--field", "hpf", "--rows", "trap_v", "--rows", "inside_u", "--policy", f"eighth={shipped}",
            "--baselines", "zero", "--episodes", "16", "--out", str(tmp_path / "c")]  # fmt: skip
    assert suite.main(argv) == 0
    assert "left out 1 rows that cannot move: inside_u" in capsys.readouterr().err
    (only,) = json.loads((tmp_path / "c" / "suite.json").read_text())["rows"]
    assert only["row"] == "trap_v@hpf", only["row"]
    zero, eighth = only["results"]["zero"]["success"], only["results"]["eighth"]["success"]
    assert zero <= 0.5 and eighth >= 0.8, (zero, eighth)


def test_short_form_of_the_whole_suite_judges_every_row():
    """CI's short form of ``python -m training.suite``: every row, the shipped model against zero."""
    import torch

    torch.set_num_threads(1)
    episodes = max(1, round(2 * SLOW_SCALE))
    res = suite.run_suite({"cup": str(MODEL)}, episodes=episodes, baselines=("zero",))
    assert [r["row"] for r in res["rows"]] == suite_rows.row_names()
    for row in res["rows"]:
        assert set(row["results"]) == {"zero", "cup"}, row["row"]
        assert row["verdicts"]["cup"]["verdict"] in ("PASS", "FAIL", "-")
        if row["kind"] == "trap" and row["dim"] == 2:
            assert row["results"]["zero"]["success"] == 0.0, row["row"]  # every trap row traps the field
    three_d = [r for r in res["rows"] if r["dim"] == 3]
    assert three_d and all("refused" in r["results"]["cup"] for r in three_d)  # the shipped model is 2-D only


def test_short_form_of_the_whole_suite_with_the_shipped_residual():
    """The suite's short form (``--short``: 8 episodes a row) on the shipped 2-D residual, the eighth version: it frees
    most of every 2-D trap row where the field alone frees none, arrives wherever the field alone always does,
    never falls below the field on a registered 2-D scenario, and refuses the 3-D rows."""
    import torch

    torch.set_num_threads(1)
    shipped = MODEL.parent / "mix_dagger_field"
    res = suite.run_suite({"eighth": str(shipped)}, episodes=suite.SHORT_EPISODES, baselines=("zero",))
    for row in res["rows"]:
        name, zero, own = row["row"], row["results"]["zero"], row["results"]["eighth"]
        if row["dim"] == 3:
            assert "refused" in own, name
            continue
        if row["kind"] == "trap":
            assert zero["success"] == 0.0 and own["success"] >= 0.75, (name, own["success"])
        if zero["success"] == 1.0:
            assert own["success"] == 1.0, name
        if row["kind"] == "scenario":
            assert own["success"] >= zero["success"], name
        assert own["contacts"] <= zero["contacts"] + 1e-9, name


def test_several_learned_policies_get_a_verdict_each_and_a_joint_table():
    res = suite.run_suite({"a": str(MODEL), "b": str(MODEL)}, suite.select_rows(["free"]), 2, baselines=("zero",))
    row = res["rows"][0]
    assert set(row["verdicts"]) == {"a", "b"} and row["results"]["a"] == row["results"]["b"]
    md = suite.render_markdown(res, {})
    assert "## Learned policies together" in md and re.search(
        r"\| `free` \| 100.0( F)? \| 100.0( F)? \| 100.0 \(100.0-100.0\) \| [02] of 2 \|", md
    )
    with pytest.raises(ValueError, match="clash"):
        suite.run_suite({"zero": str(MODEL)}, suite.select_rows(["free"]), 1)


def test_shortest_path_plans_to_a_target_area_round_parked_agents():
    # hpf_multi: four robots, one area, arrived robots repel. Aimed at the area's centre and cancelling the
    # field's sideways pull everywhere, the teacher parked its first robots in a wall across the last one's
    # way (2 % of episodes all arrived); planned to the area, round the parked robots, leaving the field alone
    # where it already heads along the path, it brings every robot in.
    sim = SwarmSim(get_scenario("hpf_multi"), n_worlds=8)
    sim.reset(seeds=list(range(8)))
    teacher = ShortestPathFollower()
    teacher.reset_sim(sim)
    for _ in range(sim.config.horizon):
        sim.step(teacher.act_sim(sim))
    assert sim.arrived.all()
    assert teacher._parked.sum() == sim.arrived.sum()  # every arrival became an obstacle of the maps


def test_shortest_path_plans_round_an_agent_parked_at_its_goal():
    # Agent 1 parks on its goal, exactly on agent 0's straight line (no noise): pushed along that line, the
    # first version's teacher (replan_every=0) holds agent 0 0.5 m behind it, where the parked agent's
    # repulsion balances the push; planned round the parked agent, agent 0 passes it and arrives.
    from swarm_env.config import ScenarioConfig
    from training.families import TRAP_BASE

    cfg = ScenarioConfig().replace(**TRAP_BASE)
    cfg = cfg.replace(starts=((5.0, 10.0), (8.5, 10.0)), goals=((12.0, 10.0), (8.5, 10.0)), obstacles=(), sigma=0.0)
    outcome = {}
    for replan in (0, 10):
        sim = SwarmSim(cfg)
        sim.reset(seeds=[0])
        teacher = ShortestPathFollower(replan_every=replan)
        teacher.reset_sim(sim)
        gaps = []
        for _ in range(cfg.horizon):
            sim.step(teacher.act_sim(sim))
            gaps.append(np.linalg.norm(sim.pos[0, 0] - sim.pos[0, 1]))
        outcome[replan] = bool(sim.arrived[0, 0]), min(gaps)
    assert outcome[0] == (False, pytest.approx(0.5, abs=0.05))
    assert outcome[10][0] and outcome[10][1] > 2 * cfg.agent_radius
    with pytest.raises(ValueError, match="replan_every"):
        ShortestPathFollower(replan_every=-1)


def test_shortest_path_leaves_a_field_that_heads_along_the_path_alone():
    cfg = get_scenario("single_robot").replace(obstacles=())
    sim = SwarmSim(cfg)
    sim.reset(seeds=[0])
    sim.set_positions(np.array([[[2.0, 2.3]]]))
    # In sight of the goal the path is the straight line, along the field: no residual at all.
    teacher = ShortestPathFollower()
    teacher.reset_sim(sim)
    np.testing.assert_allclose(teacher.act_sim(sim)[0, 0], 0.0, atol=1e-12)
    # The grid map's own descent runs some 20 degrees off the line here (eight neighbour directions): a
    # field within acos(agree) of it keeps its sideways part, a stricter agree cancels it.
    for agree, kept in ((0.5, True), (1.0, False)):
        teacher = ShortestPathFollower(agree=agree)
        teacher.reset_sim(sim)
        teacher._in_sight = lambda sim, dist: np.zeros(dist.shape, bool)
        u = teacher.act_sim(sim)[0, 0]
        assert (np.linalg.norm(u) < 1e-9) == kept
    with pytest.raises(ValueError, match="agree"):
        ShortestPathFollower(agree=1.5)
