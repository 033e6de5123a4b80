"""``python -m training.opening``: the teacher's first steps, then the policy, on a suite row."""

from __future__ import annotations

import json

import pytest

from training import opening
from training.suite import make_policy

SHIPPED = "training/models/mix_dagger_path_cancel"


@pytest.mark.parametrize("skip", [13, 26])
def test_the_shipped_students_first_step_loses_l_traps_that_the_teachers_first_step_wins(skip):
    """Two of the ``trap_l`` seeds the shipped student loses (of the 10 that one step of the teacher's wins, among
    the row's first 200): given the teacher's first step alone, it arrives. The field alone fails with either
    opening (the L traps it: one step of the teacher's frees nothing by itself)."""
    res = opening.opening("trap_l", make_policy(SHIPPED), [0, 1], episodes=1, skip=skip)
    assert res["teacher_steps"][0]["k"] == 0 and res["teacher_steps"][1]["k"] == 1, res
    assert res["teacher_success"]["k"] == 1
    if skip == 26:  # the teacher's first drift turns 36 degrees left, the student's 20 degrees right
        assert res["first_side"] == {**res["first_side"], "k": 0, "n": 1}
    zero = opening.opening("trap_l", make_policy("zero"), [0, 1], episodes=1, skip=skip)
    assert zero["teacher_steps"][0]["k"] == zero["teacher_steps"][1]["k"] == 0, zero


def test_the_command_writes_its_report_and_refuses_bad_input_by_name(tmp_path, capsys):
    out = tmp_path / "o"
    args = ["--row", "inside_u", "--policy", "zero", "--episodes", "3", "--teacher-steps", "0,300", "--out", str(out)]
    assert opening.main(args) == 0
    res = json.loads((out / "opening.json").read_text())
    # The teacher throughout (K = the horizon) frees every start inside the U where the field alone frees none.
    assert res["teacher_steps"] == {
        "0": {**res["teacher_steps"]["0"], "k": 0},
        "300": {**res["teacher_steps"]["300"], "k": 3},
    }
    assert "| 300 | 3 / 3: 100.0 %" in (out / "opening.md").read_text()
    for argv, message in ((["--row", "nope", "--policy", "zero", "--out", str(tmp_path / "a")], "'nope' is not a"),
                          (["--row", "trap3d_u", "--policy", "zero", "--out", str(tmp_path / "b")], "is 3-D"),
                          (["--row", "inside_u", "--policy", "zero", "--episodes", "0", "--out", str(tmp_path / "c")],
                           "--episodes must be >= 1")):  # fmt: skip
        assert opening.main(argv) == 2
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        opening.main(["--row", "inside_u", "--policy", "zero", "--teacher-steps", "1,x", "--out", str(tmp_path / "d")])
    assert "--teacher-steps must be integers" in capsys.readouterr().err
    assert not any((tmp_path / name).exists() for name in "abcd")
