"""Gaussian policy on the crowd GNN, for the Gaussian-policy baselines (AWAC, BC, AWR).

As in AWAC's reference code (rlkit, `std_architecture='values'`): a ReLU MLP on the actor's own GNN encoding, a
tanh on the mean only (the distribution itself is not squashed), and a state-independent standard deviation
log sigma = -6 + 6 sigmoid(phi), so log sigma in [-6, 0], phi starting at 0 (sigma = e^-3). AWR's policy is the
other variant (`tanh_mean=False`, `fixed_std`): a linear mean, kept in the box by a penalty in AWR's loss, and
a fixed sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from colson.nets.gnn import CrowdGNN, GNNConfig

LOG_STD_MIN, LOG_STD_MAX = -6.0, 0.0


@dataclass(frozen=True)
class GaussianConfig:
    """Policy MLP widths (AWAC: 4 x 256)."""

    hidden: tuple[int, ...] = (256, 256, 256, 256)
    tanh_mean: bool = True
    """Squash the mean into the box (AWAC); False leaves it linear (AWR)."""
    fixed_std: float = 0.0
    """A fixed sigma (AWR: 0.4); 0 learns a state-independent one (AWAC)."""

    def __post_init__(self) -> None:
        if not self.hidden or any((not isinstance(h, int)) or h < 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty list of positive integers; got {self.hidden!r}")
        if not isinstance(self.tanh_mean, bool):
            raise ValueError(f"tanh_mean must be true or false; got {self.tanh_mean!r}")
        if not (isinstance(self.fixed_std, (int, float)) and 0 <= self.fixed_std <= 1):
            raise ValueError(f"fixed_std must be a number in [0, 1] (0: learned); got {self.fixed_std!r}")


class GaussianActor(nn.Module):
    """pi(a | s) = N(tanh(mu(c(s))), diag sigma^2), actions in the normalised box [-1, 1]^A."""

    def __init__(self, cfg: GaussianConfig, gnn_cfg: GNNConfig, robot_dim: int = 5, human_dim: int = 4,
                 action_dim: int = 2):
        super().__init__()
        self.cfg = cfg
        self.action_dim = action_dim
        self.encoder = CrowdGNN(gnn_cfg, robot_dim, human_dim)
        sizes = [self.encoder.out_dim, *cfg.hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        self.body = nn.Sequential(*layers)
        self.mean_head = nn.Linear(sizes[-1], action_dim)
        nn.init.uniform_(self.mean_head.weight, -1e-3, 1e-3)
        nn.init.uniform_(self.mean_head.bias, -1e-3, 1e-3)
        self.log_std_logits = nn.Parameter(torch.zeros(action_dim))

    def log_std(self) -> torch.Tensor:
        """(A,) log sigma, in [LOG_STD_MIN, LOG_STD_MAX] (constant with `fixed_std`)."""
        if self.cfg.fixed_std > 0:
            return torch.full((self.action_dim,), math.log(self.cfg.fixed_std))
        return LOG_STD_MIN + (LOG_STD_MAX - LOG_STD_MIN) * torch.sigmoid(self.log_std_logits)

    def mean(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """(B, 5), (B, N, 4), (B, N) -> (B, A) mean, the evaluation action (tanh-squashed unless `tanh_mean`
        is off; the environment clips what leaves the box)."""
        mean = self.mean_head(self.body(self.encoder(robot, humans, mask)))
        return torch.tanh(mean) if self.cfg.tanh_mean else mean

    def log_prob(self, mean: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(B, A) means and actions -> (B,) log-densities under the diagonal Gaussian."""
        log_std = self.log_std()
        z = (action - mean) * torch.exp(-log_std)
        return (-0.5 * z.square() - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    def sample(self, mean: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, A) draws around `mean`, clipped to the action box (as the environment would clip them)."""
        noise = torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return (mean + torch.exp(self.log_std()) * noise).clamp(-1.0, 1.0)
