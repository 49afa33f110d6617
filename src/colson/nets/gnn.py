"""Attention graph encoder of the crowd (Relational Graph Learning, Chen et al., IROS 2020).

Dimensions and structure follow RGL's `crowd_nav/policy/graph_model.py` (ChanganVR/RelationalGraphLearning):

    X = [w_r(s^r); w_h(s^1); ...; w_h(s^N)]                (B, 1 + N, E), w_r: 5->64->32, w_h: 4->64->32, ReLU
    A = row-softmax(X W_a X^T), padded pedestrians masked  (B, 1 + N, 1 + N), embedded Gaussian, computed once
    H_0 = X,  H_{l+1} = ReLU(A H_l W_l) + H_l             l = 0, 1
    c = H_L[:, 0]                                           robot-node readout, (B, E)

Differences from RGL: the inputs are colson's world-aligned robot-centred features (robot 5, human 4) instead of
the 9/5-dim raw tuples, and W_a, W_l are initialised at a fan-in scale instead of unit-variance randn (which
saturates the softmax). Padded pedestrian slots get logit -inf in every row, and their features are zeroed, so a
batch padded with masked slots gives the same readout as the unpadded one: a model trained with N = 5 runs
unchanged on N = 20.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class GNNConfig:
    """Encoder widths (RGL defaults)."""

    hidden: int = 64
    """Hidden width of the robot and human node MLPs."""
    embed: int = 32
    """Node embedding width E, also the readout width."""
    layers: int = 2
    """Graph-convolution layers."""

    def __post_init__(self) -> None:
        for name in ("hidden", "embed", "layers"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1; got {v!r}")


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.ReLU()]
    return nn.Sequential(*layers)


class CrowdGNN(nn.Module):
    """(robot (B, 5), humans (B, N, 4), mask (B, N)) -> (B, E) robot-node embedding."""

    def __init__(self, cfg: GNNConfig, robot_dim: int = 5, human_dim: int = 4):
        super().__init__()
        self.cfg = cfg
        e = cfg.embed
        self.w_r = _mlp([robot_dim, cfg.hidden, e])
        self.w_h = _mlp([human_dim, cfg.hidden, e])
        # Scaled so that X W_a X^T has O(1) logits for O(1)-norm embeddings.
        self.w_a = nn.Parameter(torch.randn(e, e) / e)
        self.w_gcn = nn.ParameterList([nn.Parameter(torch.empty(e, e)) for _ in range(cfg.layers)])
        for w in self.w_gcn:
            nn.init.xavier_uniform_(w)

    @property
    def out_dim(self) -> int:
        return self.cfg.embed

    def forward(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """Encode a batch of crowd states.

        Args:
            robot: (B, 5) robot features.
            humans: (B, N, 4) pedestrian features; padded slots may hold anything (even NaN).
            mask: (B, N) bool, True for real pedestrians.

        Returns:
            (B, E) robot-node embedding.
        """
        b, n, _ = humans.shape
        mask = mask.to(torch.bool)
        humans = torch.where(mask.unsqueeze(-1), humans, humans.new_zeros(()))  # (B, N, 4)
        x_r = self.w_r(robot).unsqueeze(1)  # (B, 1, E)
        x_h = self.w_h(humans) * mask.unsqueeze(-1)  # (B, N, E)
        x = torch.cat([x_r, x_h], dim=1)  # (B, 1+N, E)
        logits = torch.einsum("bie,ef,bjf->bij", x, self.w_a, x)  # (B, 1+N, 1+N)
        valid = torch.cat([mask.new_ones(b, 1), mask], dim=1)  # (B, 1+N)
        logits = logits.masked_fill(~valid.unsqueeze(1), -math.inf)
        attn = torch.softmax(logits, dim=-1)  # (B, 1+N, 1+N); column 0 (robot) is always valid
        h = x
        for w in self.w_gcn:
            h = torch.relu(attn @ h @ w) + h  # (B, 1+N, E)
        return h[:, 0]  # (B, E)
