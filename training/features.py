"""The policy network's input features: the env's observation plus the goal's direction and log distance.

The observation holds the raw vector to the goal (m), whose components shrink to centimetres as the agent
closes in, where the field's attraction (1/2 K_att d for tapf) is weakest too. An MLP fed only those
tiny inputs outputs roughly its bias there, and a deterministic residual of 0.1-0.3 m/s then cancels the
attraction and stalls the agent short of the goal. Appending the unit goal direction and ``log(1 + d)``
gives the network an O(1) handle on "where is the goal" at every distance. This is part of the policy,
not of the env: the observation stays the env's.
"""

from __future__ import annotations

import gymnasium
import torch as th
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from swarm_env.spaces import ObservationLayout


class GoalFeatures(BaseFeaturesExtractor):
    """``[obs, goal / |goal|, log(1 + |goal|)]`` ``(batch, obs_dim + dim + 1)``; the goal vector is the
    ``to_goal`` block of the env's observation (``swarm_env.spaces.ObservationLayout``)."""

    def __init__(self, observation_space: gymnasium.spaces.Box, dim: int = 2) -> None:
        n = int(observation_space.shape[0])
        if not isinstance(dim, int) or dim not in (2, 3) or n < 3 * dim:
            raise ValueError(f"GoalFeatures needs dim 2 or 3 and observations of at least 3 dim, got {dim}, {n}")
        super().__init__(observation_space, features_dim=n + dim + 1)
        self.dim = dim
        self.goal = ObservationLayout(dim, 0, 0).to_goal  # the goal's block does not depend on the slot counts

    def forward(self, observations: th.Tensor) -> th.Tensor:
        goal = observations[:, self.goal]
        dist = th.linalg.vector_norm(goal, dim=-1, keepdim=True)
        return th.cat([observations, goal / th.clamp(dist, min=1e-6), th.log1p(dist)], dim=-1)


#: A column's spread is taken as at least this in ``ObserverFeatures.set_statistics``: one nearly constant in the
#: data it is measured on is scaled at most 100-fold.
MIN_SPREAD = 1e-2


class ObserverFeatures(BaseFeaturesExtractor):
    """The residual observer's goal-frame observation ``(batch, obs_dim)``, passed through unchanged or, with
    ``input_norm``, as ``(obs - shift) * scale``; it carries the observer's settings (``observer``, a mapping of
    ``ObserverConfig``) inside the saved model, so a loaded policy rebuilds the sensors it was trained with."""

    def __init__(
        self, observation_space: gymnasium.spaces.Box, observer: dict | None = None, input_norm: bool = False
    ) -> None:
        n = int(observation_space.shape[0])
        super().__init__(observation_space, features_dim=n)
        self.observer = dict(observer or {})
        self.input_norm = bool(input_norm)
        if self.input_norm:  # buffers: saved with the weights, never trained
            self.register_buffer("shift", th.zeros(n))
            self.register_buffer("scale", th.ones(n))

    def set_statistics(self, mean: th.Tensor, std: th.Tensor) -> None:
        """Fix the standardisation to the columns' ``mean`` and ``std`` ``(obs_dim,)`` (``MIN_SPREAD`` at least)."""
        if not self.input_norm:
            raise ValueError("set_statistics needs an ObserverFeatures built with input_norm = True")
        mean, std = th.as_tensor(mean, dtype=th.float32), th.as_tensor(std, dtype=th.float32)
        if mean.shape != self.shift.shape or std.shape != self.shift.shape or not th.isfinite(mean + std).all():
            raise ValueError(f"input statistics must be finite, shape {tuple(self.shift.shape)}, got "
                             f"{tuple(mean.shape)}, {tuple(std.shape)}")  # fmt: skip
        self.shift.copy_(mean)
        self.scale.copy_(1.0 / th.clamp(std, min=MIN_SPREAD))

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return (observations - self.shift) * self.scale if self.input_norm else observations
