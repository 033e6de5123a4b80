"""The sweep: a suite row's generator with one range cut into bands, run on the row's own seeds."""

from __future__ import annotations

import json
import re

import pytest

from training import suite, sweep
from training.heldout import TrapLayout


def test_a_band_spanning_the_rows_own_range_reproduces_the_suites_row():
    """Cut to one band equal to the row's range, the sweep draws the row's layouts on the row's seeds: the same
    successes and paths as the suite's row, policy by policy."""
    row = next(r for r in suite.ROWS if r.name == "trap_l")
    ours = sweep.run_sweep("trap_l", "behind", [1.0, 3.0], {}, episodes=12, baselines=("zero", "escape"))
    theirs = suite.run_suite({}, [row], episodes=12, baselines=("zero", "escape"))["rows"][0]["results"]
    assert ours["range"] == [1.0, 3.0] and len(ours["bands"]) == 1
    for label in ("zero", "escape"):
        mine = ours["bands"][0]["results"][label]
        assert mine["success"] == theirs[label]["success"]
        assert mine["path"] == theirs[label]["path"]
    assert theirs["escape"]["success"] > 0  # a comparison that can fail


def test_bands_draw_layouts_within_the_band():
    """In the band of goals 2.5-3 m behind the closed side, every drawn goal lies 2.5-3 m past it."""
    _, sampler = sweep._row("trap_u")
    band = sweep.banded(sampler, "behind", 2.5, 3.0)
    assert isinstance(band, TrapLayout) and band.behind == (2.5, 3.0) and band.width == sampler.width
    assert sweep.range_params(sampler) == ["width", "depth", "wall", "approach", "behind"]


def test_bad_input_names_the_flag_and_the_value(tmp_path, capsys):
    base = ["--row", "trap_l", "--param", "behind", "--edges", "1,2", "--episodes", "2"]
    cases = [
        (["--row", "nope", "--param", "behind", "--edges", "1,2"], "--row 'nope' is not a suite row"),
        (["--row", "scenario:single_robot", "--param", "behind", "--edges", "1,2"], "no layout generator"),
        (["--row", "trap_l", "--param", "lateral", "--edges", "1,2"], "--param 'lateral' is not a range"),
        (["--row", "trap_l", "--param", "behind", "--edges", "2,1"], "strictly increasing"),
        (["--row", "trap_l", "--param", "behind", "--edges", "1,x"], "comma-separated numbers"),
        (["--row", "trap_l", "--param", "width", "--edges=-1,2"], r"width = \(-1.0, 2.0\)"),
        (base + ["--baselines", "zero,oracle"], "baselines must be among"),
        (base + ["--policy", "zero=training/models/mix"], "clash with baseline names"),
        (base, "--out is required"),
        (base + ["--skip", "-1"], "--skip must be a non-negative integer, got -1"),
    ]
    for argv, message in cases:
        out = [] if "--out" in argv or message == "--out is required" else ["--out", str(tmp_path / "o")]
        assert sweep.main(argv + out) == 2, argv
        err = capsys.readouterr().err
        assert re.search(message, err), (argv, err)
    kept = tmp_path / "kept"
    kept.mkdir()
    (kept / "mine.txt").write_text("keep")
    assert sweep.main(base + ["--out", str(kept)]) == 2
    assert "not empty" in capsys.readouterr().err and (kept / "mine.txt").read_text() == "keep"


def test_cli_writes_the_table_and_the_json(tmp_path, capsys):
    out = tmp_path / "sweep"
    argv = ["--row", "trap_u", "--param", "approach", "--edges", "2,5,10", "--episodes", "3", "--out", str(out)]
    assert sweep.main(argv) == 0
    res = json.loads((out / "sweep.json").read_text())
    assert [(b["low"], b["high"]) for b in res["bands"]] == [(2.0, 5.0), (5.0, 10.0)]
    md = (out / "sweep.md").read_text()
    assert "| 2-5 | 0.0 [" in md and "| 5-10 | 0.0 [" in md  # the field alone stalls in every U
    assert sweep.main(["--params", "trap_u"]) == 0 and "behind" in capsys.readouterr().out


def test_the_api_checks_its_arguments_as_the_suite_does():
    with pytest.raises(ValueError, match="skip must be a non-negative integer, got -1"):
        sweep.run_sweep("trap_l", "behind", [1.0, 3.0], {}, episodes=2, skip=-1)
    with pytest.raises(ValueError, match="episodes must be a positive integer, got True"):
        sweep.run_sweep("trap_l", "behind", [1.0, 3.0], {}, episodes=True)


@pytest.mark.parametrize("edges", ["1", "1,1", "1,inf"])
def test_edges_are_checked(edges):
    with pytest.raises(ValueError, match="--edges"):
        sweep.parse_edges(edges)
