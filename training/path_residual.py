"""The residual that moves an agent along a path direction: the shortest-path teacher's control rule.

Given a unit direction ``s`` to travel, the agent wants the speed ``v = min(speed_cap, 0.8 d / dt)`` along it.
On the field's own force F (the inter-agent repulsion is left to act) the residual is
``u = clip(max(v - F.s, 0) s - c F_perp, -u_max, u_max)``: it makes up the speed along ``s`` that the field
does not give and cancels the field across ``s``, where ``c`` falls from 1 to 0 as the field's cosine to ``s``
rises past ``agree`` (there the field already heads along the path and its sideways part is left alone).
Where that clipped drift would not advance along ``s``, the residual is a push by the box (``push``):
``parallel``, the teacher's, the largest push parallel to ``s`` (``u_max s / max|s_k|``); ``corner``, the box's
corner ``u_max sign(s)``, which advances farthest along ``s`` against any field (it maximises ``(F + u).s``);
``freeing``, the corner only where it advances (by ``HELD u_max``) and the parallel push would not, else parallel.
Against an attraction above ``u_max``, as in the pocket of an L, the parallel push only holds the agent still.

The teacher (``training.shortest_path``) takes ``s`` from its distance maps; a student with
``observer.action = "path"`` (``training.observation``, in the goal frame) or, on the env's own observation,
``env.action = "path"`` (in the world frame: the 3-D residual) learns ``s`` and acts by the same rule
(``direction_residual``), so it never holds itself against the field: whatever direction it picks, it moves
along it as fast as the box allows.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm_env.fields.swarm import agent_repulsion_force

Array = NDArray[np.float64]

#: The field's cosine to the path above which its sideways part is left alone (about 30 degrees).
AGREE = 0.85
#: What a policy's outputs are: ``residual``, the residual u itself; ``path``, a direction of travel (module doc).
ACTIONS = ("residual", "path")
#: The pushes where the drift would not advance (module doc); the teacher's is the first.
PUSHES = ("parallel", "corner", "freeing")
#: ``freeing``: the advance along the path, as a fraction of ``u_max``, below which a push holds the agent.
HELD = 0.05


def path_residual(sim: Any, s: Array, agree: float = AGREE, parked_push: bool = False, push: str = "parallel") -> Array:
    """Residuals ``(B, N, dim)`` (m/s, within ``+-u_max``) that move the agents of ``sim`` along the unit
    directions ``s`` ``(B, N, dim)`` (module doc); ``parked_push``: the push of agents parked at point goals
    counts as the field's own (a teacher that plans round them); ``push``: one of ``PUSHES``."""
    if push not in PUSHES:
        raise ValueError(f"push must be one of {PUSHES}, got {push!r}")
    cfg, pos, goal = sim.config, sim.pos, sim.goal
    dist = np.linalg.norm(goal - pos, axis=-1)
    speed = np.minimum(cfg.speed_cap, 0.8 * dist / cfg.dt)
    v = s * speed[..., None]
    force = sim.force
    # The field's own part and the push of parked agents (stationary obstacles like the walls); the repulsion
    # between moving agents is left to act.
    own = force
    if sim.N > 1 and cfg.agent_repulsion > 0:
        own = sim.field.force(pos, goal, geometry=sim._geometry())  # the step's one obstacle evaluation
        parked = sim.arrived & cfg.arrived_repel
        if parked_push and cfg.target_area is None and parked.any():
            own = own + agent_repulsion_force(
                pos, parked, cfg.agent_repulsion, cfg.agent_influence, cfg.agent_radius, sim._agent_pairs()
            )
    along = np.sum(own * s, axis=-1)
    across = own - along[..., None] * s
    # Never brake a field that already pushes along the path; where it heads along the path (cosine above
    # ``agree``), its sideways part is left alone (phased in over 0.1 of cosine): cancelling it there only
    # bends paths the field would finish by itself.
    cos = along / np.maximum(np.linalg.norm(own, axis=-1), 1e-9)
    cancel = 1.0 - np.clip((cos - agree) / 0.1, 0.0, 1.0)[..., None]
    u = np.clip(np.maximum(speed - along, 0.0)[..., None] * s - cancel * across, -cfg.u_max, cfg.u_max)
    slow = 0.25 * np.linalg.norm(v, axis=-1)
    parallel = cfg.u_max * s / np.maximum(np.max(np.abs(s), axis=-1, keepdims=True), 1e-12)
    fallback = parallel
    if push != "parallel":
        fallback = corner = cfg.u_max * np.sign(s)
        if push == "freeing":  # the corner only where it moves an agent that the parallel push would hold
            held = HELD * cfg.u_max
            frees = (np.sum((force + parallel) * s, axis=-1) < held) & (np.sum((force + corner) * s, axis=-1) >= held)
            fallback = np.where(frees[..., None], corner, parallel)
    stuck = np.sum((force + u) * s, axis=-1) < slow
    return np.where(stuck[..., None], fallback, u)


def direction_residual(
    sim: Any, a: Array, agree: float = AGREE, push: str = "parallel", zero: Array | None = None
) -> Array:
    """Residuals ``(B, N, dim)`` by the path rule on the directions of the world-frame outputs ``a`` ``(B, N, dim)``
    of a path-action policy (normalised; an output shorter than 1e-6 means ``zero``'s direction, by default the
    goal's)."""
    norm = np.sqrt(np.sum(a * a, axis=-1, keepdims=True))
    if zero is None:
        to_goal = sim.goal - sim.pos
        zero = to_goal / np.maximum(np.linalg.norm(to_goal, axis=-1, keepdims=True), 1e-9)
    s = np.where(norm > 1e-6, a / np.maximum(norm, 1e-6), zero)
    return path_residual(sim, s, agree, push=push)
