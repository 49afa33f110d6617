"""AWAC: advantage-weighted actor-critic with a Gaussian policy (a COLSON baseline).

Paper: A. Nair, A. Gupta, M. Dalal, S. Levine, "AWAC: Accelerating Online Reinforcement Learning with Offline
Datasets", 2020 (arXiv 2006.09359). Reference code read, not copied: rlkit's `awac_trainer.py` and its MuJoCo
example, whose values AWACConfig takes.

Objects: a Gaussian actor pi (own GNN, tanh mean, state-independent std; `colson.nets.gaussian`), twin critics
with Polyak targets (the same critics as QSM's). One `train_step` on a replay batch (s, a, r, s', m):

    (1) a' ~ pi(s'), clipped to the action box                                  one sample, no entropy term
    (2) y = r + gamma^(dt v_pref) m min_i Q'_i(s', a')
    (3) L_critic = mean_B (Q_1(s, a) - y)^2 + mean_B (Q_2(s, a) - y)^2
    (4) A(s, a) = min_i Q_i(s, a) - min_i Q_i(s, a~),  a~ ~ pi(s),  with the critics just updated
    (5) w = B softmax_B(A / beta)                                               normalised over the batch
    (6) L_pi = -mean_B w log pi(a | s)            the replay action a; AdamW with weight decay on the policy
    (7) Q'_i <- (1 - tau) Q'_i + tau Q_i

Acting samples pi (clipped); validation and evaluation take the tanh mean. Choices for colson: the critic is
updated before the advantage is taken (as jaxrl; rlkit uses the critics from before the step), the CrowdNav
discount, the same pre-fill and critic warm start as QSM, and the actor warm start is maximum likelihood on
the ORCA actions (behaviour cloning), standing in for AWAC's offline pre-training on prior data.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch

from colson.algos.common import (Batch, GaussianLearner, LearnerConfig, ObsSpec, ObsTensors, ReplayBuffer, fit_critics,
                                 polyak, regress_critics)
from colson.nets.critic import TwinCritic
from colson.nets.gaussian import GaussianActor, GaussianConfig


@dataclass(frozen=True)
class AWACConfig:
    """AWAC's own hyperparameters (rlkit MuJoCo values). Critic, encoder shape, critic learning rate, batch
    size and tau come from the shared `learner` section of the training config (the discount from `sim`)."""

    actor: GaussianConfig = field(default_factory=GaussianConfig)
    """Policy MLP."""
    beta: float = 2.0
    """Temperature of the advantage weights (5)."""
    actor_lr: float = 3e-4
    """AdamW learning rate of the policy."""
    weight_decay: float = 1e-4
    """AdamW weight decay of the policy."""

    def __post_init__(self) -> None:
        for name in ("beta", "actor_lr"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) > 0):
                raise ValueError(f"awac.{name} must be a number > 0; got {getattr(self, name)!r}")
        if not self.weight_decay >= 0:
            raise ValueError(f"awac.weight_decay must be >= 0; got {self.weight_decay!r}")


class AWAC(GaussianLearner):
    """AWAC learner: Gaussian actor, twin critics and the step of Eqs. (1)-(7)."""

    STATE = ("actor", "critic", "critic_targ", "actor_opt", "critic_opt")
    """Modules and optimisers in the checkpoint (`LearnerBase.state_dict`)."""

    def __init__(self, cfg: LearnerConfig, awac: AWACConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        dims = self._setup(cfg, obs_spec, seed, device)
        self.awac = awac
        self.actor = GaussianActor(awac.actor, cfg.gnn, *dims).to(self.device)
        self.critic = TwinCritic(cfg.critic, cfg.gnn, *dims).to(self.device)
        self.critic_targ = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.AdamW(self.actor.parameters(), lr=awac.actor_lr, weight_decay=awac.weight_decay)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, foreach=True)

    # ----------------------------------------------------------------------------------------------------------
    def train_step(self, replay: ReplayBuffer, rng: np.random.Generator) -> dict[str, float]:
        """Eqs. (1)-(7) on one uniform minibatch of `replay`; returns metrics."""
        cfg = self.cfg
        batch = replay.sample(cfg.batch_size, rng)
        s, a, r, s2, m = batch.obs, batch.action, batch.reward, batch.next_obs, batch.not_done

        # Eqs. (1)-(2).
        with torch.no_grad():
            a2 = self.actor.sample(self.actor.mean(s2.robot, s2.humans, s2.mask), self.generator)
            q1_targ, q2_targ = self.critic_targ(s2.robot, s2.humans, s2.mask, a2)
            target_q = r + self.discount * m * torch.minimum(q1_targ, q2_targ)  # (B,)

        # Eq. (3).
        critic_loss, q1 = fit_critics(self.critic, self.critic_opt, s, a, target_q)

        # Eqs. (4)-(6).
        metrics = self.actor_update(s, a)

        # Eq. (7).
        polyak(self.critic_targ, self.critic, cfg.tau)
        self.num_updates += 1
        metrics.update(critic_loss=float(critic_loss), q1=float(q1.mean()),
                       target_q=float(target_q.mean()))
        return metrics

    def actor_update(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """Eqs. (4)-(6) on states `s` and replay actions `a` (B, A), using `self.critic` as it stands."""
        mean = self.actor.mean(s.robot, s.humans, s.mask)  # (B, A)
        weights, adv = self.weights(s, a, mean)
        actor_loss = -(weights * self.actor.log_prob(mean, a)).mean()  # Eq. (6)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        return {"score_loss": float(actor_loss.detach()), "advantage_std": float(adv.std()),
                "max_weight": float(weights.max())}

    @torch.no_grad()
    def weights(self, s: ObsTensors, a: torch.Tensor, mean: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Eqs. (4)-(5): (B,) weights and (B,) advantages of replay actions `a` at policy means `mean`."""
        a_pi = self.actor.sample(mean, self.generator)
        c1 = self.critic.q1.encode(s.robot, s.humans, s.mask)
        c2 = self.critic.q2.encode(s.robot, s.humans, s.mask)
        adv = self._min_q(c1, c2, a) - self._min_q(c1, c2, a_pi)  # (B,), Eq. (4)
        return adv.shape[0] * torch.softmax(adv / self.awac.beta, dim=0), adv  # mean 1, Eq. (5)

    def _min_q(self, c1: torch.Tensor, c2: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """min_i Q_i(s, a) from the critics' encodings c1, c2 of s."""
        return torch.minimum(self.critic.q1.q_from_embedding(c1, action), self.critic.q2.q_from_embedding(c2, action))

    def critic_warm_start(self, batch: Batch, returns: torch.Tensor) -> float:
        """One critic regression step onto demonstration returns, as QSM's."""
        return regress_critics(self.critic, self.critic_targ, self.critic_opt, batch, returns)
