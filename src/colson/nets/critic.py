"""Q networks: each critic owns its GNN encoder and maps [c_Q(s), a] to a scalar through a Mish MLP; and AWR's
state-value network V(s).

Mish rather than ReLU because QSM trains the actor on grad_a Q (algos/qsm.py, Eq. 6): a
ReLU critic has a piecewise-constant action gradient, a Mish one a smooth gradient field.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from colson.nets.denoiser import Mish
from colson.nets.gnn import CrowdGNN, GNNConfig


@dataclass(frozen=True)
class CriticConfig:
    """Q-head widths."""

    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the Q MLP after the encoder."""

    def __post_init__(self) -> None:
        if not self.hidden or any((not isinstance(h, int)) or h < 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty list of positive integers; got {self.hidden!r}")


class Critic(nn.Module):
    """Q(s, a) with its own encoder."""

    def __init__(self, cfg: CriticConfig, gnn_cfg: GNNConfig, robot_dim: int = 5, human_dim: int = 4,
                 action_dim: int = 2):
        super().__init__()
        self.encoder = CrowdGNN(gnn_cfg, robot_dim, human_dim)
        sizes = [self.encoder.out_dim + action_dim, *cfg.hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), Mish()]
        layers.append(nn.Linear(sizes[-1], 1))
        self.head = nn.Sequential(*layers)

    def encode(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return self.encoder(robot, humans, mask)

    def q_from_embedding(self, c: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """(B, E), (B, A) -> (B,). Lets grad_a Q reuse one encoding."""
        return self.head(torch.cat([c, action], dim=-1)).squeeze(-1)

    def forward(self, robot, humans, mask, action) -> torch.Tensor:
        """Q values.

        Args:
            robot: (B, 5); humans: (B, N, 4); mask: (B, N) bool; action: (B, A) in [-1, 1].

        Returns:
            (B,) Q(s, a).
        """
        return self.q_from_embedding(self.encode(robot, humans, mask), action)


class TwinCritic(nn.Module):
    """Two independent critics (separate encoders and heads) for the clipped double-Q target."""

    def __init__(self, cfg: CriticConfig, gnn_cfg: GNNConfig, robot_dim: int = 5, human_dim: int = 4,
                 action_dim: int = 2):
        super().__init__()
        self.q1 = Critic(cfg, gnn_cfg, robot_dim, human_dim, action_dim)
        self.q2 = Critic(cfg, gnn_cfg, robot_dim, human_dim, action_dim)

    def forward(self, robot, humans, mask, action) -> tuple[torch.Tensor, torch.Tensor]:
        return self.q1(robot, humans, mask, action), self.q2(robot, humans, mask, action)


class ValueNet(nn.Module):
    """V(s) with its own encoder and a ReLU MLP (AWR's state-value critic)."""

    def __init__(self, cfg: CriticConfig, gnn_cfg: GNNConfig, robot_dim: int = 5, human_dim: int = 4):
        super().__init__()
        self.encoder = CrowdGNN(gnn_cfg, robot_dim, human_dim)
        sizes = [self.encoder.out_dim, *cfg.hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        layers.append(nn.Linear(sizes[-1], 1))
        self.head = nn.Sequential(*layers)

    def forward(self, robot, humans, mask) -> torch.Tensor:
        """(B, 5), (B, N, 4), (B, N) -> (B,) V(s)."""
        return self.head(self.encoder(robot, humans, mask)).squeeze(-1)
