"""How much of the teacher's first side an agent's observation at rest holds: a classifier fitted to it.

``python -m training.side_probe --row trap_l --policy LABEL=PATH --fit 16000 --out DIR`` draws ``--fit`` starts
of the row's own generator from seeds the suite never runs (``FIT_SKIP`` past the row's first), observes each
agent at rest with the policy's residual observer (no motion, no history: what the policy sees at its first
step) and takes the shortest-path teacher's first drift. Where that drift turns more than ``TURNED`` degrees off
the goal's direction it has a side, and a small classifier (``HIDDEN``, tanh, cross-entropy) learns the side from
the observation. On the row's held-out seeds (``--episodes``, ``--skip``) ``side_probe.md`` and
``side_probe.json`` give how often the classifier's side is the teacher's, beside how often the policy's own
first drift is (``training.opening.first_side``), with Wilson 95 % intervals. The classifier fits the row's own
layouts, so its rate is near what the observation holds; a policy far below it has not learned what it sees.
``--family trap_L`` also counts the policy's first side on that training family's starts (its seeds from
``--skip``, below the training range, so never drawn in training) with the row's field and ``u_max``: where the
policy learned the side at rest on its own layouts but not on the row's, the gap is one of generalisation.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from training.families import family_dim, family_names, make_family
from training.opening import TURNED, first_side, first_turns, same_side
from training.row_probe import probe_parser, run_probe
from training.suite import EPISODES, as_sim_policy
from training.suite_report import count_cell, count_rate
from training.suite_rows import BLOCK_SEEDS, row_named

#: The fitted starts' seeds begin this far into the row's block: past every offset the suite and probes run.
FIT_SKIP = 10_000
#: The classifier's hidden layers.
HIDDEN = (128, 128)
#: Full-batch Adam steps of the fit, and its learning rate.
FIT_STEPS, FIT_LR = 600, 1e-3


class FamilyStarts:
    """A training family's layouts as a probe row (``build``): the family's generator, with ``row``'s field, field
    parameters and ``u_max``, so that only the layouts differ from the row's."""

    def __init__(self, family: str, row: Any) -> None:
        if family not in family_names() or family_dim(family) != 2:
            raise ValueError(f"--family must be a 2-D training family ({', '.join(family_names())}), got {family!r}")
        self.name, self.row = family, row

    def build(self) -> tuple[Any, Any]:
        cfg, _ = self.row.build()
        return make_family(self.name, field=cfg.field, field_params=cfg.field_params, u_max=cfg.u_max)


def at_rest(row: Any, seeds: list[int], policy: Any) -> tuple[NDArray[np.float32], NDArray[np.float64],
                                                               NDArray[np.float64]]:  # fmt: skip
    """Each world's first agent at its start ``(E,)``: the policy's observation ``(E, obs_dim)``, and the turn (deg,
    positive to the left) of the policy's first drift and of the teacher's."""
    actor = getattr(policy, "actor", None)
    if actor is None or not hasattr(actor, "features"):
        raise ValueError(f"the side probe reads a residual-observer model's observation, got {type(policy).__name__}")
    sim, own, its = first_turns(row, seeds, policy)
    # No step since: the state the policy has just acted on, observed as it saw it.
    x = actor.observer.features(sim)
    if actor.blank:
        x = actor.observer.blank(x, actor.blank)
    return x.reshape(sim.B, sim.N, -1)[:, 0].copy(), own, its


def fit_side(x: NDArray[np.float32], left: NDArray[np.bool_], seed: int = 0) -> Any:
    """A classifier of the side ``left`` ``(M,)`` from observations ``x`` ``(M, obs_dim)``: a function of
    observations ``(K, obs_dim)`` to whether each turns left ``(K,)``."""
    import torch as th

    th.manual_seed(seed)
    xt = th.as_tensor(x, dtype=th.float32)
    mean, std = xt.mean(0), xt.std(0) + 1e-6
    layers: list[Any] = []
    width = x.shape[1]
    for h in HIDDEN:
        layers += [th.nn.Linear(width, h), th.nn.Tanh()]
        width = h
    net = th.nn.Sequential(*layers, th.nn.Linear(width, 1))
    optim = th.optim.Adam(net.parameters(), FIT_LR, weight_decay=1e-4)
    y = th.as_tensor(left, dtype=th.float32)
    for _ in range(FIT_STEPS):
        optim.zero_grad()
        th.nn.functional.binary_cross_entropy_with_logits(net((xt - mean) / std)[:, 0], y).backward()
        optim.step()

    def predict(obs: NDArray[np.float32]) -> NDArray[np.bool_]:
        with th.no_grad():
            return (net((th.as_tensor(obs, dtype=th.float32) - mean) / std)[:, 0] > 0).numpy()

    return predict


def side_probe(row_name: str, policy: Any, fit: int, episodes: int = EPISODES, skip: int = 0,
               family: str | None = None) -> dict[str, Any]:  # fmt: skip
    """The classifier's and the policy's agreement with the teacher's first side on ``row_name``, and the policy's
    on the training ``family``'s starts (module doc)."""
    row = row_named(row_name)
    if row.dim != 2:
        raise ValueError(f"row {row_name!r} is {row.dim}-D; the side probe runs 2-D rows")
    starts = None if family is None else FamilyStarts(family, row)
    if not isinstance(fit, int) or fit < 10 or FIT_SKIP + fit > BLOCK_SEEDS:
        raise ValueError(f"--fit must be an integer from 10 to {BLOCK_SEEDS - FIT_SKIP}, got {fit!r}")
    if skip + episodes > FIT_SKIP:
        raise ValueError(
            f"--skip + --episodes must stay within the fitted seeds' offset {FIT_SKIP}, got {skip + episodes}"
        )
    sim_policy = as_sim_policy(policy)
    x_fit, _, its_fit = at_rest(row, row.seeds(fit, FIT_SKIP), sim_policy)
    seeds = row.seeds(episodes, skip)
    x, own, its = at_rest(row, seeds, sim_policy)
    sided_fit, sided = np.abs(its_fit) > TURNED, np.abs(its) > TURNED
    if len(set((its_fit[sided_fit] > 0).tolist())) < 2:
        raise ValueError(f"the {fit} fitted starts of {row_name!r} turn to fewer than two sides: raise --fit")
    predict = fit_side(x_fit[sided_fit], its_fit[sided_fit] > 0)
    teacher_left = its[sided] > 0
    extra: dict[str, Any] = {}
    if starts is not None:
        extra = {"family": family, "family_seeds": [skip, skip + episodes - 1],
                 "family_side": first_side(starts, list(range(skip, skip + episodes)), sim_policy)}  # fmt: skip
    return {
        "row": row_name,
        "episodes": len(seeds),
        "seeds": [seeds[0], seeds[-1]],
        "fit": fit,
        "fit_seeds": [FIT_SKIP, FIT_SKIP + fit - 1],
        "fit_sided": int(sided_fit.sum()),
        "classifier": count_rate(int(np.sum(predict(x[sided]) == teacher_left)), int(sided.sum())),
        "policy_side": same_side(own, its),
        **extra,
    }


def render_markdown(res: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = [
        f"# Side probe: `{res['policy']}` on `{res['row']}`, the teacher's first side at rest",
        "",
        f"Command: `{meta['command']}`; created {meta['created']}; {meta['total_seconds']} s; held-out seeds "
        f"{res['seeds'][0]}-{res['seeds'][1]}; the classifier fitted on {res['fit']} starts (offsets "
        f"{res['fit_seeds'][0]}-{res['fit_seeds'][1]} of the row's block), {res['fit_sided']} of them turned.",
        "",
        f"Of the held-out starts where the teacher's first drift turns more than {TURNED:g} degrees off the goal's "
        "direction, how often the side is the teacher's:",
        "",
        "| from the observation at rest | same side as the teacher: count, % [Wilson 95 % interval] |",
        "| --- | --- |",
        f"| a classifier fitted to the row's own starts | {count_cell(res['classifier'])} |",
        f"| the policy's first drift | {count_cell(res['policy_side'])} |",
    ]
    if "family" in res:
        lines.append(
            f"| the policy's first drift on the training family `{res['family']}`'s starts (seeds "
            f"{res['family_seeds'][0]}-{res['family_seeds'][1]}) | {count_cell(res['family_side'])} |"
        )
    lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """The side probe's entry point; returns the exit status (2 for bad input)."""
    p = probe_parser("python -m training.side_probe", __doc__.split("\n\n")[0],
                     "a 2-D suite row (python -m training.suite --list)", "side_probe")  # fmt: skip
    p.add_argument("--fit", type=int, default=16_000, help="starts the classifier is fitted on (default 16000)")
    p.add_argument("--family", default=None, help="also the policy's side on this 2-D training family's starts")
    args = p.parse_args(argv)
    res = run_probe("training.side_probe", "side_probe", args, argv,
                    lambda policy: side_probe(args.row, policy, args.fit, args.episodes, args.skip, args.family),
                    render_markdown)  # fmt: skip
    if res is None:
        return 2
    c, s = res["classifier"], res["policy_side"]
    fam = "" if args.family is None else f", on {args.family} {res['family_side']['k']} / {res['family_side']['n']}"
    print(f"the teacher's side from the observation at rest: classifier {c['k']} / {c['n']}, policy {s['k']} / "
          f"{s['n']}{fam}; report: {Path(args.out) / 'side_probe.md'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
