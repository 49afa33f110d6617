"""CAWR (provisional): critic-advantage weighted regression with a Gaussian policy (a COLSON baseline).

The paper cites CAWR to W. Zhang, N. Liu, Y. Zhang, "Learn to Navigate Maplessly with Varied LiDAR
Configurations: A Support Point-Based Approach", IEEE RA-L 6(2), 2021, without stating its update; no code
or equations for it could be found. This is therefore colson's
construction, labelled provisional: the AWR family's clipped exponential weights, with the advantage taken
from the shared twin critics (a Q-based AWR, as the name reads) instead of AWR's V network and returns.

Objects: AWAC's (`colson.algos.awac`): Gaussian actor (own GNN, tanh mean, state-independent std), twin
critics with Polyak targets. One `train_step` on a replay batch (s, a, r, s', m):

    (1) a' ~ pi(s'), clipped to the action box
    (2) y = r + gamma^(dt v_pref) m min_i Q'_i(s', a')
    (3) L_critic = mean_B (Q_1(s, a) - y)^2 + mean_B (Q_2(s, a) - y)^2
    (4) A(s, a) = min_i Q_i(s, a) - (1/K) sum_k min_i Q_i(s, a~_k),  a~_k ~ pi(s),  with the critics just updated
    (5) A^ = (A - mean A) / (std A + 1e-5),   w = min(exp(A^ / beta), w_max)           AWR's weights
    (6) L_pi = -mean_B w log pi(a | s)                                                the replay action a
    (7) Q'_i <- (1 - tau) Q'_i + tau Q_i

Steps (1)-(3), (6) and (7) are AWAC's code; CAWR replaces AWAC's softmax weights, Eqs. (4)-(5)
(`CAWR.weights`). Acting
samples pi (clipped); validation and evaluation take the tanh mean.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from colson.algos.awac import AWAC, AWACConfig
from colson.algos.common import LearnerConfig, ObsSpec, ObsTensors
from colson.nets.gaussian import GaussianConfig


@dataclass(frozen=True)
class CAWRConfig:
    """CAWR's own hyperparameters (AWR's weights, AWAC's policy and optimiser). Critic, encoder shape, critic
    learning rate, batch size and tau come from the shared `learner` section of the training config (the
    discount from `sim`)."""

    actor: GaussianConfig = field(default_factory=GaussianConfig)
    """Policy MLP (AWAC's)."""
    baseline_samples: int = 4
    """K: policy draws whose mean Q is the baseline of (4)."""
    beta: float = 1.0
    """Temperature of the weights (5) (AWR's)."""
    max_weight: float = 20.0
    """w_max of (5) (AWR's)."""
    actor_lr: float = 3e-4
    """AdamW learning rate of the policy."""
    weight_decay: float = 1e-4
    """AdamW weight decay of the policy."""

    def __post_init__(self) -> None:
        for name in ("beta", "max_weight", "actor_lr"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(f"cawr.{name} must be a number > 0; got {v!r}")
        if not self.weight_decay >= 0:
            raise ValueError(f"cawr.weight_decay must be >= 0; got {self.weight_decay!r}")
        k = self.baseline_samples
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise ValueError(f"cawr.baseline_samples must be an integer >= 1; got {k!r}")


class CAWR(AWAC):
    """CAWR learner: AWAC's networks and steps with the weights of Eqs. (4)-(5)."""

    def __init__(self, cfg: LearnerConfig, cawr: CAWRConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        super().__init__(cfg, AWACConfig(actor=cawr.actor, actor_lr=cawr.actor_lr, weight_decay=cawr.weight_decay),
                         obs_spec, seed, device)
        self.cawr = cawr

    @torch.no_grad()
    def advantage(self, s: ObsTensors, a: torch.Tensor, mean: torch.Tensor) -> torch.Tensor:
        """Eq. (4): (B,) advantages of replay actions `a` (B, A) over K draws around the policy means `mean`."""
        k = self.cawr.baseline_samples
        c1 = self.critic.q1.encode(s.robot, s.humans, s.mask)
        c2 = self.critic.q2.encode(s.robot, s.humans, s.mask)
        draws = self.actor.sample(mean.repeat_interleave(k, dim=0), self.generator)  # (B K, A)
        baseline = self._min_q(c1.repeat_interleave(k, dim=0), c2.repeat_interleave(k, dim=0), draws)
        return self._min_q(c1, c2, a) - baseline.reshape(-1, k).mean(dim=1)

    @torch.no_grad()
    def weights(self, s: ObsTensors, a: torch.Tensor, mean: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Eqs. (4)-(5), in place of AWAC's; `AWAC.actor_update` takes the step (6)."""
        adv = self.advantage(s, a, mean)  # (B,), Eq. (4)
        adv_n = (adv - adv.mean()) / (adv.std() + 1e-5)
        return torch.clamp(torch.exp(adv_n / self.cawr.beta), max=self.cawr.max_weight), adv  # Eq. (5)
