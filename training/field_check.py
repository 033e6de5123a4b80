"""Whether the field alone still brings each agent home: the world imagined forward without the residual.

``field_arrivals(sim)`` steps a copy of a ``SwarmSim`` from its current state with every residual zero, no noise
and each goal held where it is now, to the horizon, and returns the agents that arrive in it without a contact.
The copy reads what the field itself is computed from (the obstacle map, every agent's position, the goals), and
the other agents are imagined under the field too: a centralised model check, as the shortest-path teacher's
is. The residual observer's field check (``observer.field_check``) leaves the agents it finds arriving to the
field.
"""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
from numpy.typing import NDArray

from swarm_env.config import TargetPath
from swarm_env.sim import SwarmSim
from swarm_env.targets import TargetMotion

#: Steps between two looks at whether the imagined agents still move: a world whose agents all arrived or
#: settled ends its imagination early.
SETTLE_STEPS = 20
#: An imagined agent that moved less than this (m) over ``SETTLE_STEPS`` steps has settled (at a local minimum
#: or held by a wall); without noise it stays there.
SETTLE_DISTANCE = 0.05


def imagined(sim: SwarmSim) -> SwarmSim:
    """A copy of ``sim`` that can be stepped without touching it: its state arrays its own, no noise, the
    targets held where they are now (the obstacle map and the field shared: stepping never changes them)."""
    im = copy.copy(sim)
    im.config = dataclasses.replace(sim.config, sigma=0.0)
    im.arrived, im.t = sim.arrived.copy(), sim.t.copy()
    im.escape = copy.deepcopy(sim.escape)
    im.motion = TargetMotion(TargetPath(), sim.dim)  # the goal where it is: its future is not known
    if sim.quad is not None:
        im.quad = copy.deepcopy(sim.quad)
    return im


def field_arrivals(sim: SwarmSim) -> NDArray[np.bool_]:
    """Agents ``(B, N)`` that arrive before their world's horizon, touching no obstacle and no other agent on the
    way, when every agent from the current state moves by the field alone, without noise (arrived ones
    included)."""
    im = imagined(sim)
    zero = np.zeros((sim.B, sim.N, sim.dim))
    left = sim.config.horizon - sim.t  # (B,) steps each world has left
    reached = im.arrived.copy()
    touched = (sim.in_contact_obstacle | sim.in_contact_agent) & ~reached
    mark = im.pos.copy()
    for s in range(1, int(left.max(initial=0)) + 1):
        im.step(zero)
        # A way home through a contact is no way (a field of point obstacles passes through the shape they stand
        # for): an agent that touches an obstacle or another agent before it arrives is not left to the field.
        touched |= (im.in_contact_obstacle | im.in_contact_agent) & ~reached
        reached |= im.arrived & (s <= left)[:, None] & ~touched
        if s % SETTLE_STEPS == 0:
            settled = np.sqrt(np.sum((im.pos - mark) ** 2, axis=-1)) < SETTLE_DISTANCE
            if np.all(im.arrived | settled | (s >= left)[:, None]):
                break
            mark = im.pos.copy()
    return reached
