"""QVWR (the paper's name for QWR): Q-value weighted regression with a Gaussian policy (a COLSON baseline).

Paper: P. Kozakowski, L. Kaiser, H. Michalewski, A. Mohiuddin, K. Kanska, "Q-Value Weighted Regression:
Reinforcement Learning with Limited Data", IJCNN 2022 (arXiv 2102.06782). Reference code read, not copied:
google/trax `SamplingAWR` (trax/rl/actor_critic.py, advantages.py, configs/light_mujoco.gin), whose values QVWRConfig
takes.

Objects: a Gaussian actor pi (own GNN, linear mean, fixed sigma; `colson.nets.gaussian`), one critic Q (own
GNN, the other learners' Q network) and its target copy Q', hard-synced. The replay keeps each row's behaviour
distribution mu(.|s) = N(m(s), sigma^2): `m` is the mean the acting policy had (the demonstrated action for the
ORCA pre-fill). One `train_step` on a replay batch (s, a, r, s', m_done, m):

    (1) a'_k ~ pi(.|s'), k = 1..n, clipped to the action box
    (2) kappa = mean_{B,k} |Q'(s', a'_k) - mean_{B,k} Q'(s', a'_k)|                 value normalisation
    (3) V'(s') = kappa T log (1/n sum_k exp(Q'(s', a'_k) / (kappa T)))              soft maximum over samples
    (4) y = r + gamma^(dt v_pref) m_done V'(s')
    (5) L_Q = mean_B (Q(s, a) - y)^2,  gradient norm clipped
    (6) a_k ~ mu(.|s) = N(m(s), sigma^2), clipped,   A_k = Q'(s, a_k) - (1/n) sum_j Q'(s, a_j)
    (7) A^ = (A - mean A) / (std A + 1e-5) over the batch and samples,   w_k = min(exp(A^_k / beta), w_max)
    (8) L_pi = -mean_{B,k} w_k log pi(a_k | s)
    (9) Q' <- Q every `target_sync_every` updates

The policy regresses onto actions drawn from the behaviour distribution, weighted by how much better than their
siblings the critic rates them: a sampled-Q baseline in place of AWR's V(s), QWR's core idea. Acting samples pi
(clipped); validation and evaluation take the mean (the environment clips it to the disc).

Choices for colson: one-step targets (4) instead of TD(lambda) over 1 + 3-step slices (the shared replay holds
single transitions; lambda has nothing to weigh); the samples of (1) come from the current policy, because a
row does not hold the behaviour distribution at its next state; no Q(1 - gamma) target scaling (CrowdNav's
returns already lie in [-0.25, 1]); the other learners' Mish Q network and critic learning rate rather than
trax's multiplicative action injection and 1e-3; the shared pre-fill and warm starts (Q onto the demonstrations'
Monte Carlo returns, pi by maximum likelihood on their actions); the loop's budget of updates per episode.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from colson.algos.common import Batch, GaussianLearner, LearnerConfig, ObsSpec, ObsTensors, ReplayBuffer
from colson.nets.critic import Critic
from colson.nets.gaussian import GaussianActor, GaussianConfig

BEHAVIOUR = "behaviour_mean"
"""Replay column: the mean m(s) of the behaviour distribution that chose the row's action."""


@dataclass(frozen=True)
class QVWRConfig:
    """QWR's own hyperparameters (trax light_mujoco values). Encoder and Q-head shapes, the critic's learning
    rate and batch size come from the shared `learner` section of the training config."""

    actor: GaussianConfig = field(default_factory=lambda: GaussianConfig(hidden=(256, 256), tanh_mean=False,
                                                                          fixed_std=0.4))
    """Policy MLP, linear mean, fixed sigma 0.4."""
    samples: int = 4
    """n: actions drawn per state for (1)-(3) and (6)-(8)."""
    temperature: float = 0.3
    """T of the soft maximum (3)."""
    beta: float = 1.0
    """Temperature of the advantage weights (7)."""
    max_weight: float = 20.0
    """w_max of (7)."""
    actor_lr: float = 1e-4
    """Adam learning rate of pi."""
    grad_clip: float = 50.0
    """Gradient-norm clip of (5)."""
    target_sync_every: int = 50
    """Updates between hard syncs (9) (trax: 20 per 1000 value steps)."""

    def __post_init__(self) -> None:
        for name in ("temperature", "beta", "max_weight", "actor_lr", "grad_clip"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
                raise ValueError(f"qvwr.{name} must be a number > 0; got {v!r}")
        for name in ("samples", "target_sync_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"qvwr.{name} must be an integer >= 1; got {v!r}")
        if self.actor.fixed_std <= 0:
            raise ValueError("qvwr.actor.fixed_std must be > 0: QWR's policy has a fixed sigma")


def soft_value(q: torch.Tensor, temperature: float) -> torch.Tensor:
    """Eqs. (2)-(3): (B, n) sampled Q values -> (B,) kappa T log mean_k exp(Q / (kappa T))."""
    kappa = (q - q.mean()).abs().mean().clamp_min(1e-8)  # Eq. (2)
    scale = kappa * temperature
    return scale * (torch.logsumexp(q / scale, dim=-1) - np.log(q.shape[-1]))


class QVWR(GaussianLearner):
    """QWR learner: Gaussian actor, one critic with a hard-synced target, the step of Eqs. (1)-(9)."""

    STATE = ("actor", "critic", "critic_targ", "actor_opt", "critic_opt")
    """Modules and optimisers in the checkpoint (`LearnerBase.state_dict`)."""

    def __init__(self, cfg: LearnerConfig, qvwr: QVWRConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        dims = self._setup(cfg, obs_spec, seed, device)
        self.qvwr = qvwr
        self.actor = GaussianActor(qvwr.actor, cfg.gnn, *dims).to(self.device)
        self.critic = Critic(cfg.critic, cfg.gnn, *dims).to(self.device)
        self.critic_targ = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=qvwr.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self._acted: tuple[np.ndarray, np.ndarray] | None = None  # (action, mean) of the last stochastic act

    # ----------------------------------------------------------------------------------------------------------
    @property
    def replay_columns(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """Extra replay columns: the behaviour mean m(s)."""
        return {BEHAVIOUR: ((self.spec.action_dim,), "float32")}

    def replay_rows(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """m(s) for transitions stored with `action`: the mean of the draw that chose it, or the action itself
        where no draw of this learner did (the ORCA demonstrations)."""
        if self._acted is not None and np.array_equal(self._acted[0], action):
            return {BEHAVIOUR: self._acted[1]}
        return {BEHAVIOUR: np.asarray(action, np.float32)}

    def act(self, obs: ObsTensors, deterministic: bool = False, guidance=None,
            generator: torch.Generator | None = None, noise: torch.Tensor | None = None,
            averaged: bool = False) -> np.ndarray:
        """As `GaussianLearner.act`; a stochastic call also remembers its mean for `replay_rows`."""
        if deterministic or guidance:
            return super().act(obs, deterministic, guidance, generator, noise, averaged)
        with torch.inference_mode():
            mean = self.actor.mean(obs.robot, obs.humans, obs.mask)
            a = self.actor.sample(mean, self.generator if generator is None else generator)
        action = a.numpy().astype(np.float32, copy=False)
        self._acted = (action.copy(), mean.numpy().astype(np.float32))
        return action

    def _draws(self, mean: torch.Tensor) -> torch.Tensor:
        """(B, A) means -> (B, n, A) clipped draws at the policy's sigma."""
        n = self.qvwr.samples
        rep = mean.unsqueeze(1).expand(-1, n, -1).reshape(-1, mean.shape[-1])
        return self.actor.sample(rep, self.generator).reshape(mean.shape[0], n, -1)

    def _q_samples(self, critic: Critic, s: ObsTensors, actions: torch.Tensor) -> torch.Tensor:
        """Q of (B, n, A) actions at their states -> (B, n), one encoding per state."""
        b, n, _ = actions.shape
        c = critic.encode(s.robot, s.humans, s.mask).repeat_interleave(n, dim=0)
        return critic.q_from_embedding(c, actions.reshape(b * n, -1)).reshape(b, n)

    def train_step(self, replay: ReplayBuffer, rng: np.random.Generator) -> dict[str, float]:
        """Eqs. (1)-(9) on one uniform minibatch of `replay`; returns metrics."""
        cfg, q = self.cfg, self.qvwr
        batch = replay.sample(cfg.batch_size, rng)
        s, a, r, s2, m = batch.obs, batch.action, batch.reward, batch.next_obs, batch.not_done

        # Eqs. (1)-(4).
        with torch.no_grad():
            a2 = self._draws(self.actor.mean(s2.robot, s2.humans, s2.mask))  # (B, n, A), Eq. (1)
            v2 = soft_value(self._q_samples(self.critic_targ, s2, a2), q.temperature)  # Eqs. (2)-(3)
            target_q = r + self.discount * m * v2  # Eq. (4)

        # Eq. (5).
        q1 = self.critic(s.robot, s.humans, s.mask, a)
        critic_loss = F.mse_loss(q1, target_q)
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        torch.nn.utils.clip_grad_norm_(self.critic.parameters(), q.grad_clip)
        self.critic_opt.step()

        # Eqs. (6)-(8).
        metrics = self.actor_update(s, batch.extra[BEHAVIOUR])

        # Eq. (9).
        self.num_updates += 1
        if self.num_updates % q.target_sync_every == 0:
            self.critic_targ.load_state_dict(self.critic.state_dict())
        metrics.update(critic_loss=float(critic_loss.detach()), q1=float(q1.detach().mean()),
                       target_q=float(target_q.mean()))
        return metrics

    def actor_update(self, s: ObsTensors, behaviour_mean: torch.Tensor) -> dict[str, float]:
        """Eqs. (6)-(8) on states `s` with behaviour means (B, A), using the target critic."""
        with torch.no_grad():
            a_k = self._draws(behaviour_mean)  # (B, n, A), Eq. (6)
            q_k = self._q_samples(self.critic_targ, s, a_k)  # (B, n)
            adv = q_k - q_k.mean(dim=1, keepdim=True)
            adv = (adv - adv.mean()) / (adv.std() + 1e-5)  # Eq. (7)
            weights = torch.clamp(torch.exp(adv / self.qvwr.beta), max=self.qvwr.max_weight)
        mean = self.actor.mean(s.robot, s.humans, s.mask)  # (B, A)
        n = self.qvwr.samples
        log_prob = self.actor.log_prob(mean.repeat_interleave(n, dim=0), a_k.reshape(-1, a_k.shape[-1]))
        actor_loss = -(weights.reshape(-1) * log_prob).mean()  # Eq. (8)
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        return {"score_loss": float(actor_loss.detach()), "max_weight": float(weights.max())}

    def critic_warm_start(self, batch: Batch, returns: torch.Tensor) -> float:
        """One regression step of Q onto the demonstrations' Monte Carlo returns; the target follows."""
        s = batch.obs
        loss = F.mse_loss(self.critic(s.robot, s.humans, s.mask, batch.action), returns)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        self.critic_targ.load_state_dict(self.critic.state_dict())
        return float(loss.detach())
