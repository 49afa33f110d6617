"""BC: behaviour cloning of the ORCA demonstrations with a Gaussian policy (a COLSON baseline).

The paper's BC row learns from "the 2000-episode ORCA dataset" alone, with no reward and no interaction.
Its details are not published; the choices below are colson's. One `train_step` on a minibatch (s, a) of the
demonstrations:

    (1) L_pi = -mean_B log pi(a | s),    pi(a | s) = N(tanh(mu(s)), diag sigma^2)       maximum likelihood

With the state-independent sigma of `colson.nets.gaussian` this is a weighted mean-squared error on the tanh
mean plus a log sigma term; sigma shrinks toward the spread of ORCA's actions around the fitted mean.

Offline: the training loop stores none of the episodes this learner plays (`OFFLINE`), so the replay holds the
pre-fill only and every minibatch is a demonstration. The episodes it plays are its learning curve and nothing
else. Validation and evaluation take the tanh mean.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from colson.algos.common import Batch, GaussianLearner, LearnerConfig, ObsSpec, ObsTensors, ReplayBuffer
from colson.nets.gaussian import GaussianActor, GaussianConfig


@dataclass(frozen=True)
class BCConfig:
    """BC's own hyperparameters. Encoder shape and batch size come from the shared `learner` section."""

    actor: GaussianConfig = field(default_factory=GaussianConfig)
    """Policy MLP (the AWAC policy's shape, so that the two Gaussian baselines differ only in their loss)."""
    lr: float = 1e-3
    """Adam learning rate (CrowdNav's imitation-learning value)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.lr, (int, float)) and self.lr > 0):
            raise ValueError(f"bc.lr must be a number > 0; got {self.lr!r}")


class BC(GaussianLearner):
    """Behaviour cloning learner: a Gaussian actor fitted by Eq. (1) to the replay's demonstrations."""

    STATE = ("actor", "actor_opt")
    """Modules and optimisers in the checkpoint (`LearnerBase.state_dict`)."""
    OFFLINE = True
    """The loop does not store this learner's own transitions: it learns from the pre-fill only."""

    def __init__(self, cfg: LearnerConfig, bc: BCConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        dims = self._setup(cfg, obs_spec, seed, device)
        self.bc = bc
        self.actor = GaussianActor(bc.actor, cfg.gnn, *dims).to(self.device)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=bc.lr)

    def train_step(self, replay: ReplayBuffer, rng: np.random.Generator) -> dict[str, float]:
        """Eq. (1) on one uniform minibatch of the demonstrations; returns metrics."""
        batch = replay.sample(self.cfg.batch_size, rng)
        metrics = self.actor_warm_start(batch.obs, batch.action)
        self.num_updates += 1
        return metrics

    def actor_warm_start(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """One maximum-likelihood step, Eq. (1), on states `s` and demonstrated actions `a` (B, A)."""
        mean = self.actor.mean(s.robot, s.humans, s.mask)
        loss = -self.actor.log_prob(mean, a).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        with torch.no_grad():
            mse = (mean - a).square().sum(-1).mean()
        return {"score_loss": float(loss.detach()), "action_mse": float(mse),
                "sigma": float(torch.exp(self.actor.log_std()).mean().detach())}

    def critic_warm_start(self, batch: Batch, returns: torch.Tensor) -> float:
        raise ValueError("BC has no critic: set critic_warm_start_updates to 0 for algo bc")
