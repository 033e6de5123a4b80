"""DAgger from a privileged teacher: the residual policy learns to imitate the shortest-path follower.

PPO from scratch on the layout mixture finds an early sidestep, not a residual that frees a trap it has
never seen (``training/models/mix``: 45-71 % on the held-out trap shapes). The shortest-path follower
(``training.shortest_path``) frees 90-100 % of them, but it reads the whole world; the residual sees only
its own sensors (``training.observation``). DAgger (Ross, Gordon and Bagnell 2011) distils the one into the
other: roll out a mixture of teacher and student (teacher share ``beta_decay ** i`` in iteration i), label
every visited state with the teacher's residual in the goal frame, aggregate, and regress the policy's mean
action on all labels so far. The student so learns from the states it reaches itself, stalls included.

Labels are in the policy's action frame: the goal frame with the residual observer, the world without it
(which is how a 3-D residual learns: the observer is 2-D only); with path actions they are the teacher's unit
directions of travel instead of its residuals. The network is the PPO model's own actor
(features, actor MLP, action head), so PPO continues from it (``train.total_steps > 0``) or the imitated
policy is the model (``train.total_steps = 0``); ``value_rounds`` then fits PPO's critic to the imitated
policy's returns. Only static goals (point goals or a target area's centre) can be taught: the teacher
refuses the rest.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.neighbors import k_nearest
from swarm_env.validation import require_choice, require_cosine, require_fraction, require_int, require_positive
from training.fastest_path import FOLLOWERS
from training.observation import OPENINGS, VELOCITY_COLUMNS
from training.symmetry import SYMMETRIES, Turns, symmetry_turns
from training.vec_env import SwarmVecEnv

log = logging.getLogger("training.train")

#: ``shortest``: the geodesic follower (``training.shortest_path``); ``fastest``: the minimum-time follower under
#: the field and the action box (``training.fastest_path``, 2-D only).
TEACHERS = ("", "shortest", "fastest")
#: Regression losses of the student's mean on the teacher's labels.
LOSSES = ("mse", "l1", "mode")
#: Along what the shortfall is measured: the teacher's label, or its direction of travel (field + label).
SHORTFALL_AXES = ("label", "travel")


@dataclass(frozen=True)
class ImitationSection:
    """DAgger before PPO (module doc); ``teacher = ""`` switches it off."""

    teacher: str = ""
    iterations: int = 12
    #: Vector-env steps per iteration (each step labels every moving slot of every world).
    steps_per_iteration: int = 300
    epochs: int = 4
    batch_size: int = 4096
    learning_rate: float = 1e-3
    #: The learning rate falls linearly over the iterations to this fraction of ``learning_rate`` (1: constant).
    final_lr_fraction: float = 1.0
    #: The teacher's share of the actions in iteration i is ``beta_decay ** i`` (all of them in the first).
    beta_decay: float = 0.5
    #: The aggregated dataset keeps the newest ``max_samples`` labels.
    max_samples: int = 1_500_000
    #: The teacher's clearance from the obstacles beyond the agent radius, m.
    margin: float = 0.4
    #: The teacher's replanning round agents parked at their point goals (``ShortestPathFollower``): at most
    #: every this many steps; 0: never (the second version's teacher, which the shipped model learned from).
    replan_every: int = 10
    #: The teacher plans each world on the box round its obstacles, goals and agents grown by this many m, not on
    #: the whole domain (``training.geodesic.GeodesicMaps``); 0: the whole domain. A 3-D world fills a fraction of
    #: its cube, and its maps were most of a 3-D DAgger's time.
    crop: float = 0.0
    #: Rounds of fitting PPO's value net to the imitated policy's returns afterwards (``steps_per_iteration``
    #: steps each), so that PPO's first advantages are not those of a random critic; 0: none.
    value_rounds: int = 2
    #: ``mse`` fits the labels' conditional mean, ``l1`` their median (per action component). Where the student
    #: cannot tell two labels apart (which side of a trap, sidestep now or later), the mean is a weaker push than
    #: either, and the field then carries the agent in; the median keeps the push of the majority (measured no
    #: better: README, "Why the student pushes too weakly").
    #: ``mode`` (for directions: ``observer.action`` or ``env.action = "path"``): ``1 - exp(mode_kappa (cos - 1))``
    #: of the angle between the output and the label, plus a tenth of the output's squared distance from unit
    #: length. Its minimiser is the labels' dominant direction (a kernel density's mode), not their mean: where
    #: labels split between the two ways round a trap, the mean is "back against the field", the mode one of the ways.
    loss: str = "mse"
    #: Concentration of the ``mode`` loss's kernel: about 1 / kappa rad^2 of angular spread (4: some 30 degrees).
    mode_kappa: float = 4.0
    #: Spread of a slowly varying disturbance added to every executed action during the rollouts (the labels stay
    #: the teacher's), as a fraction of the action bound; 0: none. A student that sees its own displacement
    #: history can learn to repeat its last push (the teacher's pushes change slowly); under the disturbance the
    #: past displacement no longer tells the present label, so the student must read it from the world.
    action_noise: float = 0.0
    #: Correlation time of that disturbance, steps (an Ornstein-Uhlenbeck process sampled every step).
    noise_steps: int = 10
    #: Weight (>= 1) of the squared shortfall of the student's push along its label's direction, over the
    #: squared error's 1: an expectile, not a mean, of the labels' push. Where the student cannot tell whether the
    #: teacher sidesteps now, a push too weak lets the field carry the agent into the trap, while one too strong
    #: costs a detour; 1: plain squared error.
    shortfall_weight: float = 1.0
    #: ``label``: the shortfall along the label itself. ``travel``: along the direction the teacher moves, the
    #: field's force plus its label; the student's drift (force plus push) must not fall short of the teacher's
    #: there. Where the labels split between two sides of an obstacle, the label axis adds up the braking both
    #: share and the student stalls in front of it; the travel axis adds up the progress both make instead
    #: (measured: it frees such stalls but fewer traps; README, "Why the student pushes too weakly").
    shortfall_axis: str = "label"
    #: Weight (>= 1) of the labels of stalled agents, over the others' 1, in the whole loss. Where the field works,
    #: the student's failures are stalls in which its push holds the agent against the field; weighing the labels
    #: there (how to leave) more was measured no better (README, "Stalls weighing more"). Needs the residual
    #: observer (its history tells the stall); 1: every label alike.
    stall_weight: float = 1.0
    #: An agent is stalled when it moved less than this many m over the observer's longest lag.
    stall_distance: float = 0.5
    #: Only stalls with no other agent within this many m weigh ``stall_weight`` (0: every stall). The teacher
    #: leaves the agents to their repulsion, so where a crowd holds an agent its label is no way out.
    stall_clear: float = 0.0
    #: Labels whose teacher would stand, its drift (the field's force plus its label) slower than this many m/s,
    #: are left out of the regression (0: none). There the field is stronger than ``u_max`` and the label is the
    #: box's edge pushed against it, the push a stalled student holds itself in place with; leaving them out was
    #: measured no better (README, "The labels of a standing teacher left out").
    still_speed: float = 0.0
    #: ``cube``: each fitted batch turns every sample by a random signed permutation of the axes (observation
    #: and label alike, ``training.symmetry``), so a label learned in one orientation teaches all of them; for
    #: the env's own world-frame observation in a cube-shaped domain (the 3-D residual). ``mirror``: the same with
    #: the mirror across the goal direction, for the residual observer's goal frame (2-D). ``""``: none.
    symmetry: str = ""
    #: Torch threads of the actor's regression on the labels (the rollouts keep the run's ``train.threads``,
    #: whose forward passes a second thread changed and slowed); 0: the run's. 2 gave the weights of 1 bit for
    #: bit on this machine (tests/test_imitation.py); the shipped config's fits took 394 s against 644 s.
    fit_threads: int = 0
    #: With path actions (``observer.action`` or ``env.action = "path"``): the path rule's cosine (``path_agree``)
    #: by which the rollouts turn the executed directions, teacher's and student's, into residuals; the model is
    #: saved with its own. Unset: its own. Only the states the rollouts visit depend on it, and so the weights;
    #: the labels are directions either way. The shipped model rolls out by the teacher's 0.85 and acts by 1
    #: (README, "The fifth version").
    rollout_path_agree: float | None = None
    #: With the residual observer: what picks the rollouts' first directions (``observer.opening``); the model is
    #: saved with its own. Unset: its own. As with ``rollout_path_agree``, only the states visited depend on it;
    #: ``policy`` rolls out a model that opens by TangentBug's rule as one that does not, so on the same weights.
    rollout_opening: str | None = None
    #: With the residual observer and path actions: the rollouts' sight gate (``observer.sight_margin``, m; 0 off);
    #: the model is saved with its own. Unset: its own. As with ``rollout_opening``, only the states visited
    #: depend on it: 0 rolls out a model that leaves the field alone where the goal is in clear sight as one that
    #: does not, so on the same weights (``mix_dagger_sight.toml``; README, "The sixth version").
    rollout_sight_margin: float | None = None
    #: With the residual observer: the rollouts' stand escape (``observer.stand_escape``, m; 0 off); the model is
    #: saved with its own. Unset: its own. As with ``rollout_sight_margin``, only the states visited depend on it: 0
    #: rolls out a model that pushes a standing agent along the nearest obstacle as one that does not, so on the
    #: same weights (``mix_dagger_stand.toml``, the seventh version: the sixth's weights).
    rollout_stand_escape: float | None = None
    #: With the residual observer: the rollouts' field check (``observer.field_check``, steps; 0 off); the model is
    #: saved with its own. Unset: its own. As with ``rollout_stand_escape``, only the states visited depend on it:
    #: 0 rolls out a model that leaves the agents the field alone brings home to the field as one that does not, so
    #: on the same weights (``mix_dagger_field.toml``, the eighth version: the sixth's weights).
    rollout_field_check: int | None = None
    #: The share (0-1) of each fitted batch whose observations show the velocity and history blocks as at an
    #: episode's start (zero: no motion yet, no history lived), their labels kept: the teacher's label depends on
    #: the world, not on the agent's past. A student that leans on its own past motion (the copycat problem,
    #: README) sees an empty history once an episode, and that first step decides much of what it loses (README,
    #: "The first step decides"; measured no better). Needs the residual observer; 0: none.
    fresh_start: float = 0.0
    #: Weight (>= 1) of the labels of an episode's first step, over the others' 1, in the whole loss. That step
    #: picks the side a trap is left by (README, "The first step decides"), yet it is one label of a few hundred
    #: in an episode; 1: every label alike.
    start_weight: float = 1.0
    #: After each iteration's rollouts, a second env of the same make (components, gains, observer) is drawn
    #: afresh this many times and every agent labelled at rest, where its observation shows no motion and no
    #: history: first steps for the fit beside the rollouts' own few (one per episode). Where the rollouts'
    #: first steps and their weight do not teach the side a trap is left by (README, "The first step decides"),
    #: these add distinct worlds, not weight. Needs ``imitate``'s ``opening`` env; 0: none.
    opening_resets: int = 0

    @property
    def shortfall_on_travel(self) -> bool:
        """Whether the regression needs the field's force beside each label (a shortfall along the travel)."""
        return self.shortfall_weight != 1.0 and self.shortfall_axis == "travel"

    def __post_init__(self) -> None:
        require_choice("imitation.teacher", self.teacher, TEACHERS)
        require_choice("imitation.loss", self.loss, LOSSES)
        require_positive("imitation.mode_kappa", self.mode_kappa)
        if self.loss == "mode" and self.shortfall_weight != 1.0:
            raise ValueError(
                f"imitation.loss = 'mode' fits directions, where a shortfall has no meaning: shortfall_weight "
                f"must be 1, got {self.shortfall_weight!r}"
            )
        require_choice("imitation.shortfall_axis", self.shortfall_axis, SHORTFALL_AXES)
        require_choice("imitation.symmetry", self.symmetry, SYMMETRIES)
        for name in ("iterations", "steps_per_iteration", "epochs", "batch_size", "max_samples"):
            require_int(f"imitation.{name}", getattr(self, name))
        require_int("imitation.value_rounds", self.value_rounds, minimum=0)
        require_int("imitation.opening_resets", self.opening_resets, minimum=0)
        require_int("imitation.fit_threads", self.fit_threads, minimum=0)
        if self.rollout_path_agree is not None:
            require_cosine("imitation.rollout_path_agree", self.rollout_path_agree)
            object.__setattr__(self, "rollout_path_agree", float(self.rollout_path_agree))
        if self.rollout_opening is not None:
            require_choice("imitation.rollout_opening", self.rollout_opening, OPENINGS)
        if self.rollout_sight_margin is not None:
            require_positive("imitation.rollout_sight_margin", self.rollout_sight_margin, allow_zero=True)
            object.__setattr__(self, "rollout_sight_margin", float(self.rollout_sight_margin))
        if self.rollout_stand_escape is not None:
            require_positive("imitation.rollout_stand_escape", self.rollout_stand_escape, allow_zero=True)
            object.__setattr__(self, "rollout_stand_escape", float(self.rollout_stand_escape))
        if self.rollout_field_check is not None:
            require_int("imitation.rollout_field_check", self.rollout_field_check, minimum=0)
        require_int("imitation.replan_every", self.replan_every, minimum=0)
        require_positive("imitation.crop", self.crop, allow_zero=True)
        require_positive("imitation.action_noise", self.action_noise, allow_zero=True)
        for name in ("shortfall_weight", "stall_weight", "start_weight"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"imitation.{name} must be a number >= 1, got {value!r}")
        require_positive("imitation.stall_distance", self.stall_distance)
        require_positive("imitation.stall_clear", self.stall_clear, allow_zero=True)
        require_positive("imitation.still_speed", self.still_speed, allow_zero=True)
        require_fraction("imitation.fresh_start", self.fresh_start)
        object.__setattr__(self, "fresh_start", float(self.fresh_start))
        require_int("imitation.noise_steps", self.noise_steps)
        require_positive("imitation.learning_rate", self.learning_rate)
        if not 0 < self.final_lr_fraction <= 1:
            raise ValueError(f"imitation.final_lr_fraction must be in (0, 1], got {self.final_lr_fraction!r}")
        require_positive("imitation.margin", self.margin, allow_zero=True)
        require_fraction("imitation.beta_decay", self.beta_decay)


def sub_envs(venv: Any) -> list[SwarmVecEnv]:
    """The ``SwarmVecEnv`` parts of a training VecEnv (a mixture's components, or the env itself)."""
    return list(getattr(venv, "envs", [venv]))


class Teacher:
    """The path follower (``kind``: one of ``TEACHERS``) of every world of one ``SwarmVecEnv``, its maps kept
    current at resets."""

    def __init__(
        self, env: SwarmVecEnv, margin: float, replan_every: int = 10, kind: str = "shortest", crop: float = 0.0
    ) -> None:
        self.env = env
        self.follower = FOLLOWERS[kind](margin=margin, replan_every=replan_every, crop=crop)
        self.follower.reset_sim(env.sim)
        self.hook: Callable[[NDArray[np.intp]], None] = self._update
        env.reset_hooks.append(self.hook)

    def _update(self, worlds: NDArray[np.intp]) -> None:
        self.follower.update_maps(self.env.sim, worlds)

    def _action_frame(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        """World vectors ``(B, N, dim)`` in the policy's action frame: the goal frame with the residual observer
        (``training.observation``), else the world's."""
        observer = self.env.observer
        return v if observer is None else observer.to_goal_frame(self.env.sim, v)

    def labels(self) -> NDArray[np.float32]:
        """The teacher's residual of every slot ``(B N, dim)`` as the policy's action, within the action box; with
        path actions (the observer's or the env's ``action = "path"``), its unit direction of travel."""
        sim = self.env.sim
        if self.env.path_action:
            a = self._action_frame(self.follower.direction(sim))
        else:
            a = self._action_frame(self.follower.act_sim(sim))
        bound = float(self.env.action_space.high[0])
        return np.clip(a, -bound, bound).reshape(-1, self.env.sim.dim).astype(np.float32)

    def forces(self) -> NDArray[np.float32]:
        """The field's force on every slot ``(B N, dim)``, m/s, in the frame of ``labels``."""
        return np.asarray(self._action_frame(self.env.sim.force)).reshape(-1, self.env.sim.dim).astype(np.float32)

    def stalled(self, distance: float, clear: float = 0.0) -> NDArray[np.bool_]:
        """Slots ``(B N,)`` whose agent moved less than ``distance`` m over the observer's longest lag, and (with
        ``clear`` > 0) has no other agent within ``clear`` m."""
        observer, sim = self.env.observer, self.env.sim
        if observer is None:
            raise ValueError("imitation.stall_weight needs the residual observer: its history tells a stall")
        stalled = observer.stalled(sim, distance)
        if clear > 0:
            stalled &= ~k_nearest(sim.pos, 1, clear)[2][..., 0]  # no neighbour within ``clear``
        return stalled.reshape(-1)

    def close(self) -> None:
        self.env.reset_hooks.remove(self.hook)


def disturbance_step(noise: NDArray[np.float64], keep: float, spread: float,
                     rng: np.random.Generator) -> NDArray[np.float64]:  # fmt: skip
    """One step of the Ornstein-Uhlenbeck disturbance ``(M, dim)``: correlation ``keep`` to the last step, stationary
    standard deviation ``spread`` (action units)."""
    return keep * noise + np.sqrt(1.0 - keep * keep) * rng.normal(0.0, spread, noise.shape)


@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Torch's intra-op threads set to ``threads`` inside the block (0: unchanged), restored after it."""
    import torch as th

    before = th.get_num_threads()
    if threads:
        th.set_num_threads(threads)
    try:
        yield
    finally:
        th.set_num_threads(before)


def policy_mean(policy: Any, obs: Any) -> Any:
    """The SB3 actor-critic policy's mean action for an observation batch (a torch tensor)."""
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


#: The opening env's seed is the run's plus this, so that its worlds are not the rollouts' own.
OPENING_SEED = 500_000_000


def imitate(
    model: Any, venv: Any, cfg: ImitationSection, seed: int, opening: Any | None = None
) -> list[dict[str, Any]]:
    """Train ``model.policy``'s actor by DAgger on ``venv`` (module doc); returns one row per iteration.
    ``opening``: an env of ``venv``'s make whose fresh starts ``cfg.opening_resets`` labels each iteration."""
    import torch as th

    policy = model.policy
    rng = np.random.default_rng(seed)
    th.manual_seed(seed)
    venv.seed(seed)
    obs = venv.reset()
    envs = sub_envs(venv)
    turns = symmetry_turns(cfg.symmetry, envs)
    path_action = all(env.path_action for env in envs)
    if cfg.loss == "mode" and not path_action:
        raise ValueError(
            "imitation.loss = 'mode' fits directions: it needs the observer's action = 'path' or env.action = 'path'"
        )
    if cfg.rollout_path_agree is not None and not path_action:
        raise ValueError(
            "imitation.rollout_path_agree sets the path rule: it needs the observer's action = 'path' or env.action = "
            "'path'"
        )
    if cfg.rollout_opening is not None and not all(env.observer is not None for env in envs):
        raise ValueError("imitation.rollout_opening sets the observer's opening: it needs the residual observer")
    if cfg.rollout_sight_margin is not None and not (path_action and all(env.observer is not None for env in envs)):
        raise ValueError(
            "imitation.rollout_sight_margin sets the observer's sight gate: it needs the residual observer with "
            "action = 'path'"
        )
    for name, what in (("rollout_stand_escape", "stand escape"), ("rollout_field_check", "field check")):
        if getattr(cfg, name) is not None and not all(env.observer is not None for env in envs):
            raise ValueError(f"imitation.{name} sets the observer's {what}: it needs the residual observer")
    fresh = fresh_columns(envs) if cfg.fresh_start > 0 else None
    teachers = [Teacher(env, cfg.margin, cfg.replan_every, cfg.teacher, cfg.crop) for env in envs]
    openers: list[Teacher] = []
    if cfg.opening_resets:
        if opening is None or opening.observation_space.shape != venv.observation_space.shape:
            raise ValueError("imitation.opening_resets needs an opening env of the rollouts' make (training.train)")
        opening.seed(seed + OPENING_SEED)
        openers = [Teacher(env, cfg.margin, cfg.replan_every, cfg.teacher, cfg.crop) for env in sub_envs(opening)]
    params = [*policy.features_extractor.parameters(), *policy.mlp_extractor.policy_net.parameters()]
    params += list(policy.action_net.parameters())
    optim = th.optim.Adam(params, lr=cfg.learning_rate)
    bound = float(venv.action_space.high[0])
    data_x = np.zeros((cfg.max_samples, obs.shape[1]), np.float32)
    data_y = np.zeros((cfg.max_samples, int(venv.action_space.shape[0])), np.float32)
    # The field's force beside each label, for a shortfall along the teacher's travel.
    data_f = np.zeros_like(data_y) if cfg.shortfall_on_travel else None
    weighted = cfg.stall_weight != 1.0 or cfg.start_weight != 1.0
    data_w = np.ones(cfg.max_samples, np.float32) if weighted else None
    filled, head = 0, 0

    def store(x: NDArray[np.float32], y: NDArray[np.float32], f: Any = None, w: Any = 1.0) -> None:
        """Keep labels ``y`` of observations ``x`` (``f``: their forces, ``w``: their weights) in the ring."""
        nonlocal head, filled
        n = len(x)
        idx = (head + np.arange(n)) % cfg.max_samples
        data_x[idx], data_y[idx] = x, y
        if data_f is not None:
            data_f[idx] = f
        if data_w is not None:
            data_w[idx] = w
        head, filled = (head + n) % cfg.max_samples, min(filled + n, cfg.max_samples)

    keep = float(np.exp(-1.0 / cfg.noise_steps))  # the disturbance's step-to-step correlation
    # Drawn only when on, so that a run without it keeps the random stream (and the weights) of earlier versions.
    noise = rng.normal(0.0, cfg.action_noise * bound, (len(obs), data_y.shape[1])) if cfg.action_noise else 0.0
    rows: list[dict[str, Any]] = []
    # The rollouts' own path rule, opening, sight gate, stand escape and field check; each setter gives back the
    # env's, to restore.
    restores: list[Callable[[], Any]] = []
    rollout_settings = (
        ("set_path_agree", cfg.rollout_path_agree),
        ("set_opening", cfg.rollout_opening),
        ("set_sight_margin", cfg.rollout_sight_margin),
        ("set_stand_escape", cfg.rollout_stand_escape),
        ("set_field_check", cfg.rollout_field_check),
    )
    for setter, value in rollout_settings:
        if value is not None:
            restores += [partial(getattr(env, setter), getattr(env, setter)(value)) for env in envs]
    try:
        for it in range(cfg.iterations):
            t0 = time.perf_counter()
            beta = cfg.beta_decay**it
            successes = episodes = stalls = stills = starts = openings = labelled = 0
            for _ in range(cfg.steps_per_iteration):
                labels = np.concatenate([t.labels() for t in teachers])
                moving = np.concatenate([~env.sim.arrived.reshape(-1) for env in envs])
                with th.no_grad():
                    student = policy_mean(policy, th.as_tensor(obs)).numpy()
                take = rng.random(len(obs)) < beta
                actions = np.where(take[:, None], labels, student)
                if cfg.action_noise:
                    noise = disturbance_step(noise, keep, cfg.action_noise * bound, rng)
                    actions = actions + noise
                actions = np.clip(actions, -bound, bound)
                labelled += int(moving.sum())
                need_force = data_f is not None or cfg.still_speed > 0
                forces = np.concatenate([t.forces() for t in teachers]) if need_force else None
                if cfg.still_speed > 0:  # left out: labels where the teacher itself would stand
                    still = moving & (np.linalg.norm(labels + forces, axis=-1) < cfg.still_speed)
                    stills += int(still.sum())
                    moving = moving & ~still
                weight: Any = 1.0
                if data_w is not None:
                    stalled = first = np.zeros(int(moving.sum()), bool)
                    if cfg.stall_weight != 1.0:
                        stalled = np.concatenate([t.stalled(cfg.stall_distance, cfg.stall_clear) for t in teachers])
                        stalled = stalled[moving]
                    if cfg.start_weight != 1.0:  # sim.t counts each world's steps since its reset
                        first = np.concatenate([np.repeat(env.sim.t == 0, env.sim.N) for env in envs])[moving]
                    weight = np.where(stalled, cfg.stall_weight, 1.0) * np.where(first, cfg.start_weight, 1.0)
                    stalls, starts = stalls + int(stalled.sum()), starts + int(first.sum())
                store(obs[moving], labels[moving], None if data_f is None else forces[moving], weight)
                obs, _, _, infos = venv.step(actions)
                for info in infos:
                    if "is_success" in info:
                        episodes += 1
                        successes += info["is_success"]
            for _ in range(cfg.opening_resets):  # every agent at rest in a fresh world: nothing has arrived
                x0 = opening.reset()
                forces0 = None if data_f is None else np.concatenate([t.forces() for t in openers])
                store(x0, np.concatenate([t.labels() for t in openers]), forces0, cfg.start_weight)
                openings += len(x0)
            t1 = time.perf_counter()
            # A constant step leaves the last fit as noisy as the first; the decay lets the labels of all
            # iterations settle into one policy.
            fraction = 1.0 - (1.0 - cfg.final_lr_fraction) * it / max(cfg.iterations - 1, 1)
            for group in optim.param_groups:
                group["lr"] = cfg.learning_rate * fraction
            if it == 0 and getattr(policy.features_extractor, "input_norm", False):
                mean, std = input_statistics(data_x[:filled], turns)
                # SB3 shares one extractor between actor and critic by default; set each distinct one.
                extractors = (policy.features_extractor, policy.pi_features_extractor, policy.vf_features_extractor)
                for extractor in {id(e): e for e in extractors}.values():
                    extractor.set_statistics(th.as_tensor(mean), th.as_tensor(std))
            force = None if data_f is None else data_f[:filled]
            weight = None if data_w is None else data_w[:filled]
            with torch_threads(cfg.fit_threads):
                loss = _regress(policy, optim, data_x[:filled], data_y[:filled], cfg, rng, force, weight, turns, fresh)
            rows.append(
                {
                    "iteration": it,
                    "beta": beta,
                    "samples": filled,
                    "episodes": episodes,
                    "success": successes / max(episodes, 1),
                    "loss": loss,
                    "learning_rate": cfg.learning_rate * fraction,
                    "collect_s": t1 - t0,
                    "fit_s": time.perf_counter() - t1,
                }
            )
            if cfg.stall_weight != 1.0:  # the share of this iteration's labels given the stall weight
                rows[-1]["stalled"] = stalls / max(labelled, 1)
            if cfg.start_weight != 1.0:  # the labels given the start weight
                rows[-1]["starts"] = starts
            if cfg.opening_resets:  # the labels of agents at rest in the opening env's fresh worlds
                rows[-1]["openings"] = openings
            if cfg.still_speed > 0:  # the share left out, the teacher standing
                rows[-1]["still"] = stills / max(labelled, 1)
            log.info(
                "imitation %d/%d: beta %.3f, %d episodes, success %.3f, %d labels, loss %.4f (%.0f + %.0f s)",
                it + 1, cfg.iterations, beta, episodes, rows[-1]["success"], filled, loss,
                rows[-1]["collect_s"], rows[-1]["fit_s"],
            )  # fmt: skip
    finally:
        for t in teachers + openers:
            t.close()
        for restore in restores:  # PPO and the saved model act by the env's own
            restore()
    for r in range(cfg.value_rounds):
        t0 = time.perf_counter()
        obs, loss = _fit_value(model, venv, obs, cfg, rng)
        rows.append({"value_round": r, "value_loss": loss, "fit_s": time.perf_counter() - t0})
        log.info("value warm-up %d/%d: loss %.4f (%.0f s)", r + 1, cfg.value_rounds, loss, rows[-1]["fit_s"])
    return rows


def input_statistics(x: NDArray[np.float32], turns: Turns | None = None) -> tuple[NDArray[Any], NDArray[Any]]:
    """Each column's mean and standard deviation ``(obs_dim,)`` over observations ``x`` ``(M, obs_dim)``, taken
    over every turn of ``turns`` too, so that the standardisation commutes with the symmetry the fit uses."""
    mean, square = x.mean(0, dtype=np.float64), np.square(x, dtype=np.float64).mean(0)
    if turns is not None:  # turned column j is sign * x[:, index[g, j]]: the sign squares away in the second moment
        mean = (turns.obs_sign * mean[turns.obs_index]).mean(0)
        square = square[turns.obs_index].mean(0)
    return mean, np.sqrt(np.maximum(square - mean**2, 0.0))


def fresh_columns(envs: list[SwarmVecEnv]) -> NDArray[np.intp]:
    """The observation's columns an agent at an episode's start sees as zero: its velocity and history blocks
    (``training.observation``), the same in every component of the mixture."""
    configs = [None if env.observer is None else env.observer.config for env in envs]
    if configs[0] is None or any(c != configs[0] for c in configs):
        raise ValueError("imitation.fresh_start needs the residual observer, the same in every mixture component")
    config = envs[0].observer.config
    cols = list(range(VELOCITY_COLUMNS.start, VELOCITY_COLUMNS.stop)) if config.velocity else []
    history = config.blocks().get("history")
    cols += [] if history is None else list(range(history.start, history.stop))
    if not cols:
        raise ValueError("imitation.fresh_start needs the observer's velocity or history block")
    return np.asarray(cols, np.intp)


def _fit_value(model: Any, venv: Any, obs: NDArray[np.float32], cfg: ImitationSection,
               rng: np.random.Generator) -> tuple[NDArray[np.float32], float]:  # fmt: skip
    """Roll the imitated policy out for ``steps_per_iteration`` steps and regress PPO's value net on the
    discounted returns (bootstrapped from the value net at truncations and at the rollout's end)."""
    import torch as th

    policy, gamma = model.policy, float(model.gamma)
    bound = float(venv.action_space.high[0])
    T = cfg.steps_per_iteration
    xs = np.zeros((T, *obs.shape), np.float32)
    rew, boot, cont = np.zeros((3, T, len(obs)))
    with th.no_grad():
        for t in range(T):
            xs[t] = obs
            obs, r, done, infos = venv.step(np.clip(policy_mean(policy, th.as_tensor(obs)).numpy(), -bound, bound))
            rew[t], cont[t] = r, ~done
            cut = [k for k in np.flatnonzero(done) if infos[k].get("TimeLimit.truncated")]
            if cut:  # one batched critic call for every slot the horizon cut this step
                term = th.as_tensor(np.stack([infos[k]["terminal_observation"] for k in cut]))
                boot[t, cut] = policy.predict_values(term).numpy()[:, 0]
        ret = policy.predict_values(th.as_tensor(obs)).numpy()[:, 0].astype(float)
    returns = np.zeros((T, len(obs)))
    for t in range(T - 1, -1, -1):
        ret = rew[t] + gamma * (cont[t] * ret + boot[t])
        returns[t] = ret
    x, y = th.as_tensor(xs.reshape(T * len(obs), -1)), th.as_tensor(returns.reshape(-1, 1), dtype=th.float32)
    params = [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters()]
    optim = th.optim.Adam(params, lr=cfg.learning_rate)
    total = 0.0
    for _ in range(cfg.epochs):
        order = th.as_tensor(rng.permutation(len(x)))
        total, count = 0.0, 0
        for start in range(0, len(x), cfg.batch_size):
            batch = order[start : start + cfg.batch_size]
            loss = th.mean((policy.predict_values(x[batch]) - y[batch]) ** 2)
            optim.zero_grad()
            loss.backward()
            optim.step()
            total, count = total + float(loss.detach()) * len(batch), count + len(batch)
        total /= max(count, 1)
    return obs, total


def _regress(policy: Any, optim: Any, x: NDArray[np.float32], y: NDArray[np.float32], cfg: ImitationSection,
             rng: np.random.Generator, force: NDArray[np.float32] | None = None,
             weight: NDArray[np.float32] | None = None, turns: Turns | None = None,
             fresh: NDArray[np.intp] | None = None) -> float:  # fmt: skip
    """``cfg.epochs`` passes of regression (``cfg.loss``: squared or absolute error) of the policy's mean on ``y``
    (``force``: the field's force beside each label, ``(M, dim)`` m/s, for ``shortfall_axis = "travel"``;
    ``weight``: each label's weight ``(M,)`` in the loss, default 1; ``turns``: each batch's samples turned by
    random elements of that symmetry group; ``fresh``: the columns zeroed in a share ``cfg.fresh_start`` of each
    batch, ``fresh_columns``); the last pass's mean loss."""
    import torch as th

    xt, yt = th.as_tensor(x), th.as_tensor(y)
    wt = None if weight is None else th.as_tensor(weight)
    if wt is not None and wt.shape != (len(x),):
        raise ValueError(f"imitation weights must be one per label, shape ({len(x)},), got {tuple(wt.shape)}")
    axis_t = yt
    if cfg.shortfall_on_travel:
        if force is None or force.shape != y.shape:
            raise ValueError("shortfall_axis = 'travel' needs the field's force beside every label")
        axis_t = yt + th.as_tensor(force)
    maps = None if turns is None else turns.torch()
    fresh_t = None if fresh is None else th.as_tensor(fresh)[None, :]
    policy.set_training_mode(True)
    loss_sum, count = 0.0, 0
    for _ in range(cfg.epochs):
        order = th.as_tensor(rng.permutation(len(x)))
        loss_sum, count = 0.0, 0
        for start in range(0, len(x), cfg.batch_size):
            batch = order[start : start + cfg.batch_size]
            xb, yb = xt[batch], yt[batch]
            axis = axis_t[batch] if cfg.shortfall_weight != 1.0 else None
            if maps is not None:  # one turn per sample, the same for its observation, label and axis
                g = th.as_tensor(rng.integers(len(turns), size=len(batch)))
                xb = th.gather(xb, 1, maps["obs_index"][g]) * maps["obs_sign"][g]
                yb = th.gather(yb, 1, maps["act_index"][g]) * maps["act_sign"][g]
                if axis is not None:
                    axis = th.gather(axis, 1, maps["act_index"][g]) * maps["act_sign"][g]
            if fresh_t is not None:  # drawn only when on, so that the default keeps the weights of earlier versions
                start = th.as_tensor(rng.random(len(batch)) < cfg.fresh_start)
                xb[start.nonzero()[:, :1], fresh_t] = 0.0
            pred = policy_mean(policy, xb)
            err = pred - yb
            if cfg.loss == "mode":
                each = _mode_loss(pred, yb, cfg.mode_kappa)
                loss = th.mean(each) if wt is None else th.mean(wt[batch] * each)
            elif wt is None:
                loss = _batch_loss(err, cfg, axis)
            else:
                loss = th.mean(wt[batch] * _label_loss(err, cfg, axis))
            optim.zero_grad()
            loss.backward()
            optim.step()
            loss_sum += float(loss.detach()) * len(batch)
            count += len(batch)
    policy.set_training_mode(False)
    return loss_sum / max(count, 1)


def _mode_loss(pred: Any, label: Any, kappa: float) -> Any:
    """Each label's ``mode`` loss ``(M,)`` (``ImitationSection.loss``) for outputs and unit labels ``(M, dim)``."""
    import torch as th

    norm = th.linalg.norm(pred, dim=-1)
    cos = th.sum(pred * label, dim=-1) / norm.clamp_min(1e-6)
    return 1.0 - th.exp(kappa * (cos - 1.0)) + 0.1 * (norm - 1.0) ** 2


def _shortfall(err: Any, axis: Any) -> Any:
    """How far each push ``(M,)`` falls short of its label along ``axis`` ``(M, dim)`` (0 for a zero axis)."""
    import torch as th

    norm = th.linalg.norm(axis, dim=-1, keepdim=True)
    return th.relu(-th.sum(err * axis / norm.clamp_min(1e-6), dim=-1))


def _batch_loss(err: Any, cfg: ImitationSection, axis: Any) -> Any:
    """The batch's loss with every label weighing 1: one mean over labels and components, plus the shortfall's
    (summed in this order, as the shipped models were fitted)."""
    import torch as th

    loss = th.mean(err * err) if cfg.loss == "mse" else th.mean(th.abs(err))
    if axis is not None:
        short = _shortfall(err, axis)
        loss = loss + (cfg.shortfall_weight - 1.0) * th.mean(short * short) / err.shape[-1]
    return loss


def _label_loss(err: Any, cfg: ImitationSection, axis: Any) -> Any:
    """Each label's loss ``(M,)``: its mean over the action's components plus its shortfall's share; the mean of
    these is ``_batch_loss``."""
    import torch as th

    each = th.mean(err * err if cfg.loss == "mse" else th.abs(err), dim=-1)
    if axis is not None:
        short = _shortfall(err, axis)
        each = each + (cfg.shortfall_weight - 1.0) * short * short / err.shape[-1]
    return each
