"""``python -m training.side_probe``: the teacher's first side, read from the observation at rest."""

from __future__ import annotations

import json

import numpy as np

from training import opening, side_probe
from training.suite import as_sim_policy, make_policy
from training.suite_rows import row_named

SHIPPED = "training/models/mix_dagger_path_cancel"


def test_the_classifier_learns_a_side_the_observation_holds_and_not_one_it_hides():
    """A column that is the side: the fit finds it on new observations; a side drawn at random beside noise: the
    fit is near chance on new ones (it cannot read what the observation does not hold)."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 6)).astype(np.float32)
    left = rng.random(2000) < 0.5
    shown = x.copy()
    shown[:, 3] = np.where(left, 1.0, -1.0)
    predict = side_probe.fit_side(shown[:1000], left[:1000])
    assert np.mean(predict(shown[1000:]) == left[1000:]) > 0.99
    hidden = side_probe.fit_side(x[:1000], left[:1000])
    assert abs(np.mean(hidden(x[1000:]) == left[1000:]) - 0.5) < 0.06


def test_the_probe_reads_what_the_shipped_student_sees_and_its_side_is_the_opening_probes(tmp_path, capsys):
    """On ``trap_l``: the policy's side is the one ``training.opening`` counts on the same seeds; the classifier
    fitted to 1500 starts of the row's own generator (seeds the suite never runs) agrees with the teacher more
    often than the shipped student's first drift (README, "The first step decides"). With ``--family trap_L`` the
    policy's side is counted on that training family's starts too, in the row's field and box. Bad input is refused
    by name and writes nothing."""
    out = tmp_path / "p"
    args = ["--row", "trap_l", "--policy", SHIPPED, "--fit", "1500", "--episodes", "200", "--family", "trap_L",
            "--out", str(out)]  # fmt: skip
    assert side_probe.main(args) == 0
    res = json.loads((out / "side_probe.json").read_text())
    row = row_named("trap_l")
    same = opening.first_side(row, row.seeds(200), as_sim_policy(make_policy(SHIPPED)))
    assert res["policy_side"] == same and same["n"] == 90, res
    assert res["classifier"]["n"] == 90 and res["classifier"]["k"] > same["k"] + 5, res
    assert res["fit_seeds"][0] == side_probe.FIT_SKIP and 500 < res["fit_sided"] < 1000
    assert "| the policy's first drift | " in (out / "side_probe.md").read_text()
    starts = side_probe.FamilyStarts("trap_L", row)
    fam_cfg, row_cfg = starts.build()[0], row.build()[0]
    assert fam_cfg.name == "trap_L" and fam_cfg.obstacles != row_cfg.obstacles
    assert (fam_cfg.field, fam_cfg.field_params, fam_cfg.u_max) == (row_cfg.field, row_cfg.field_params, row_cfg.u_max)
    on_family = opening.first_side(starts, list(range(200)), as_sim_policy(make_policy(SHIPPED)))
    assert res["family_side"] == on_family and on_family["n"] > 50 and res["family_seeds"] == [0, 199], res
    assert "training family `trap_L`" in (out / "side_probe.md").read_text()
    for argv, message in ((["--row", "trap_l", "--policy", "zero", "--out", str(tmp_path / "a")], "residual-observer"),
                          (["--row", "trap3d_u", "--policy", SHIPPED, "--out", str(tmp_path / "b")], "is 3-D"),
                          (["--row", "trap_l", "--policy", SHIPPED, "--fit", "5", "--out", str(tmp_path / "c")],
                           "--fit must be an integer from 10"),
                          (["--row", "trap_l", "--policy", SHIPPED, "--skip", "9900", "--out", str(tmp_path / "d")],
                           "--skip + --episodes must stay within"),
                          (["--row", "trap_l", "--policy", SHIPPED, "--family", "cup3d", "--out", str(tmp_path / "e")],
                           "--family must be a 2-D training family")):  # fmt: skip
        assert side_probe.main(argv) == 2
        assert message in capsys.readouterr().err
    assert not any((tmp_path / name).exists() for name in "abcde")
