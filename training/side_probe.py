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
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from training.opening import TURNED, first_turns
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


def side_probe(row_name: str, policy: Any, fit: int, episodes: int = EPISODES, skip: int = 0) -> dict[str, Any]:
    """The classifier's and the policy's agreement with the teacher's first side on ``row_name`` (module doc)."""
    row = row_named(row_name)
    if row.dim != 2:
        raise ValueError(f"row {row_name!r} is {row.dim}-D; the side probe runs 2-D rows")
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
    return {
        "row": row_name,
        "episodes": len(seeds),
        "seeds": [seeds[0], seeds[-1]],
        "fit": fit,
        "fit_seeds": [FIT_SKIP, FIT_SKIP + fit - 1],
        "fit_sided": int(sided_fit.sum()),
        "classifier": count_rate(int(np.sum(predict(x[sided]) == teacher_left)), int(sided.sum())),
        "policy_side": count_rate(int(np.sum(np.sign(own[sided]) == np.sign(its[sided]))), int(sided.sum())),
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
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """The side probe's entry point; returns the exit status (2 for bad input)."""
    p = probe_parser("python -m training.side_probe", __doc__.split("\n\n")[0],
                     "a 2-D suite row (python -m training.suite --list)", "side_probe")  # fmt: skip
    p.add_argument("--fit", type=int, default=16_000, help="starts the classifier is fitted on (default 16000)")
    args = p.parse_args(argv)
    res = run_probe("training.side_probe", "side_probe", args, argv,
                    lambda policy: side_probe(args.row, policy, args.fit, args.episodes, args.skip),
                    render_markdown)  # fmt: skip
    if res is None:
        return 2
    c, s = res["classifier"], res["policy_side"]
    print(f"the teacher's side from the observation at rest: classifier {c['k']} / {c['n']}, policy {s['k']} / "
          f"{s['n']}; report: {Path(args.out) / 'side_probe.md'}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
