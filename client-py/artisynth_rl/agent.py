"""The agent network of PPO (and of every policy file): separate actor and critic, a diagonal
Gaussian with a learnable, state-independent log-std (CleanRL's ``ppo_continuous_action.py``).

Training (:mod:`artisynth_rl.ppo`, :mod:`artisynth_rl.train_sb3`, :mod:`artisynth_rl.imitate`)
builds one; :class:`artisynth_rl.policy.Policy` rebuilds one from a policy file's
``architecture`` and weights.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.distributions.normal import Normal

__all__ = ["Agent", "layer_init", "mlp"]


def layer_init(layer: nn.Linear, std: float = math.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    """Orthogonal weights, constant bias (CleanRL's initialization)."""
    nn.init.orthogonal_(layer.weight, std)
    nn.init.constant_(layer.bias, bias_const)
    return layer


def mlp(sizes: Sequence[int], out: int, out_std: float) -> nn.Sequential:
    """tanh hidden layers of ``sizes[1:]`` after input ``sizes[0]``, then a linear output layer."""
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [layer_init(nn.Linear(a, b)), nn.Tanh()]
    layers.append(layer_init(nn.Linear(sizes[-1], out), std=out_std))
    return nn.Sequential(*layers)


class Agent(nn.Module):
    """Separate actor and critic; a diagonal Gaussian policy with a learnable, state-independent log-std.

    Args:
        obs_dim: Observation size.
        act_dim: Action size.
        actor_hidden: Actor's tanh layers (paper: 32, 64, 128, 256), then a linear mean layer.
        critic_hidden: Critic's tanh layers (paper: 64, 64), then a linear value layer.
        log_std_init: Initial log-std (paper: -1).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        actor_hidden: Sequence[int] = (32, 64, 128, 256),
        critic_hidden: Sequence[int] = (64, 64),
        log_std_init: float = -1.0,
    ) -> None:
        super().__init__()
        self.critic = mlp([obs_dim, *critic_hidden], 1, out_std=1.0)
        self.actor_mean = mlp([obs_dim, *actor_hidden], act_dim, out_std=0.01)
        self.actor_logstd = nn.Parameter(torch.full((1, act_dim), float(log_std_init)))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        """V(x), shape ``(N, 1)``."""
        v: torch.Tensor = self.critic(x)
        return v

    def get_action_and_value(
        self, x: torch.Tensor, action: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """A sampled (or the given) action, its log-probability, the entropy and V(x)."""
        action_mean = self.actor_mean(x)
        action_std = torch.exp(self.actor_logstd.expand_as(action_mean))
        probs = Normal(action_mean, action_std)
        if action is None:
            action = probs.sample()  # type: ignore[no-untyped-call]
        logprob = probs.log_prob(action).sum(1)  # type: ignore[no-untyped-call]
        entropy = probs.entropy().sum(1)  # type: ignore[no-untyped-call]
        return action, logprob, entropy, self.critic(x)
