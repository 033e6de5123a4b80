"""``python -m training.rescue``: whether a policy's failures on a suite row are still recoverable by the teacher."""

from __future__ import annotations

import json

from training import rescue
from training.suite import make_policy


def test_the_teacher_frees_the_field_s_stalls_inside_a_u_only_where_the_attraction_is_below_u_max():
    """The field alone stalls inside every U (``inside_u``, ``inside_u_cap2``: the same layouts). With the
    attraction capped at 1 m/s, below ``u_max`` = 1.5, the teacher started at each stall leaves the U and
    arrives; with the cap at 2 m/s no stall is left, and the teacher fails from the starts too."""
    below = rescue.rescue("inside_u", make_policy("zero"), 8)
    above = rescue.rescue("inside_u_cap2", make_policy("zero"), 8)
    for res in (below, above):
        assert res["policy_success"]["k"] == 0 and res["failures"] == 8 and res["still"]["k"] == 8, res
    assert below["freed"]["k"] == 8 and below["teacher_success"]["k"] == 8, below
    assert above["freed"]["k"] == 0 and above["teacher_success"]["k"] == 0, above


def test_the_command_writes_its_report_and_refuses_bad_input_by_name(tmp_path, capsys):
    out = tmp_path / "r"
    assert rescue.main(["--row", "inside_u", "--policy", "zero", "--episodes", "4", "--out", str(out)]) == 0
    res = json.loads((out / "rescue.json").read_text())
    assert res["row"] == "inside_u" and res["episodes"] == 4 and res["freed"] == {**res["freed"], "k": 4, "n": 4}
    assert "| its failures the teacher frees from where they end | 4 / 4: 100.0 %" in (out / "rescue.md").read_text()
    for args, message in ((["--row", "inside_u", "--policy", "zero", "--out", str(out)], "is not empty"),
                          (["--row", "nope", "--policy", "zero", "--out", str(tmp_path / "a")], "'nope' is not a"),
                          (["--row", "swarm8_u", "--policy", "zero", "--out", str(tmp_path / "b")], "has 8 agents"),
                          (["--row", "inside_u", "--policy", "zero", "--episodes", "0", "--out", str(tmp_path / "c")],
                           "--episodes must be >= 1"),
                          (["--row", "inside_u", "--policy", "no/such/model", "--out", str(tmp_path / "d")],
                           "neither one of")):  # fmt: skip
        assert rescue.main(args) == 2
        assert message in capsys.readouterr().err
    assert not any((tmp_path / name).exists() for name in "abcd")


def test_a_three_d_row_of_one_agent_is_probed_too():
    """The 3-D cup: the field alone stalls in both episodes, and the teacher (3-D maps) runs from there."""
    res = rescue.rescue("trap3d_u", make_policy("zero"), 2)
    assert res["failures"] == 2 and res["still"] == {**res["still"], "k": 2, "n": 2}
    assert res["freed"]["n"] == 2 and len(res["failed_freed"]) == 2
