"""Q-score matching (QSM) with the linear alpha annealing of COLSON (QSM-A).

Papers: M. Psenka, A. Escontrela, P. Abbeel, Y. Ma, "Learning a Diffusion Model Policy from Rewards via
Q-Score Matching", ICML 2024 (arXiv 2312.11752); K. Matsumoto, Y. Tomita, Y. Hyodo, R. Kurazume, "COLSON:
Controllable Learning-Based Social Navigation via Diffusion-Based Reinforcement Learning" (Algorithm 1 and
Section "Q-Score Matching and Annealing"). Reference code read, not copied: the official QSM learner
(`Alescontrela/score_matching_rl`, jaxrl5/agents/score_matching/score_matching_learner.py).

Objects: the diffusion actor (own GNN encoder c_pi and noise network eps_theta), twin critics Q_1, Q_2 (each with
its own GNN) and their Polyak targets Q'_1, Q'_2. No target actor. One `update` on a replay batch (s, a, r, s', m),
m = 0 where the episode terminated (success or collision) and 1 otherwise (timeouts bootstrap):

    (1) a' = clip(pi_theta(s') + N(0, sigma_t^2), -1, 1),    the current actor's chain, optionally respaced to
                                                            `target_sampling_steps` steps
    (2) y  = r + gamma^(dt v_pref) m min_i Q'_i(s', a')
    (3) L_critic = mean_B (Q_1(s, a) - y)^2 + mean_B (Q_2(s, a) - y)^2
    (4) k ~ U{0..T-1}, eps ~ N(0, I),  a_k = sqrt(abar_k) a + sqrt(1 - abar_k) eps      (a: the replay action)
    (5) g  = 1/2 [grad_a Q_1(s, a) + grad_a Q_2(s, a)] at a = a_k, with the critics just updated, no gradient
    (6) L_score = mean_B mean_A (eps_theta(a_k, k, c_pi(s)) + alpha g)^2
    (7) Q'_i <- (1 - tau) Q'_i + tau Q_i
    (8) alpha(e) = alpha_start + (alpha_end - alpha_start) min(1, e / alpha_anneal_episodes), e = finished episodes
    (9) optional: theta_avg <- (1 - tau_a) theta_avg + tau_a theta after each score step (`actor_ema_tau`), the
        weights that validation and the saved policy use

Sign convention. COLSON's Algorithm 1 writes ||Psi - alpha grad_a Q||^2 while its Algorithm 2 uses Psi as a noise
prediction in x0_hat = (x - sqrt(1 - abar) Psi) / sqrt(abar). With that sampler a step moves x by
-beta_k / sqrt(1 - abar_k) Psi / sqrt(alpha_k); it climbs Q only if Psi points along -grad Q. We therefore use
the official QSM convention (6): eps_theta is regressed onto -alpha grad_a Q, so Psi = eps_theta and every
reverse step moves along +grad_a Q. tests/algos/test_qsm.py checks it on a known Q.

Choices where the papers are silent (documented in QSMConfig): mean (not min) of the two critics' gradients as
in the QSM code; the bootstrap action gets the exploration noise as in the QSM code; alpha is annealed per
finished episode, since COLSON's budget is counted in episodes.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from colson.algos.common import (Batch, LearnerBase, LearnerConfig, ObsSpec, ObsTensors, ReplayBuffer,
                                 act_diffusion, fit_critics, polyak, regress_critics)
from colson.nets.critic import TwinCritic
from colson.nets.denoiser import DiffusionActor
from colson.nets.schedule import GuidanceTerm, q_sample


@dataclass(frozen=True)
class QSMConfig:
    """QSM's own hyperparameters, alpha's schedule (the shared ones are `LearnerConfig`). Defaults: QSM-A as in
    COLSON."""

    alpha_start: float = 1.0
    """alpha at episode 0 (QSM-A: 1; fixed-alpha QSM: set equal to alpha_end)."""
    alpha_end: float = 400.0
    """alpha once annealing is over (paper: 400 for QSM and QSM-A)."""
    alpha_anneal_episodes: int = 100_000
    """Finished training episodes over which alpha goes linearly from alpha_start to alpha_end."""

    def __post_init__(self) -> None:
        for name in ("alpha_start", "alpha_end"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"{name} must be a number > 0; got {v!r}")
        n = self.alpha_anneal_episodes
        if isinstance(n, bool) or not (isinstance(n, int) and n >= 1):
            raise ValueError(f"alpha_anneal_episodes must be an integer >= 1; got {n!r}")

    def alpha_at(self, episodes: int) -> float:
        """Eq. (8): the linearly annealed alpha after `episodes` finished training episodes."""
        frac = min(1.0, max(0, episodes) / self.alpha_anneal_episodes)
        return float(self.alpha_start + (self.alpha_end - self.alpha_start) * frac)


class QSM(LearnerBase):
    """QSM learner: networks, optimisers and the update of Eqs. (1)-(7)."""

    STATE = ("actor", "critic", "critic_targ", "actor_opt", "critic_opt")
    """Modules and optimisers in the checkpoint, beside alpha and the optional averaged actor."""

    def __init__(self, cfg: LearnerConfig, qsm: QSMConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        dims = self._setup(cfg, obs_spec, seed, device)
        self.qsm = qsm
        self.actor = DiffusionActor(cfg.denoiser, cfg.gnn, *dims).to(self.device)
        self.critic = TwinCritic(cfg.critic, cfg.gnn, *dims).to(self.device)
        self.critic_targ = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_avg = copy.deepcopy(self.actor).requires_grad_(False) if cfg.actor_ema_tau > 0 else None
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, foreach=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, foreach=True)
        self.target_schedule = self.actor.schedule.respace(cfg.target_sampling_steps)
        self.alpha = qsm.alpha_at(0)

    # ----------------------------------------------------------------------------------------------------------
    @property
    def eval_actor(self) -> DiffusionActor:
        """The weights to validate and ship: the averaged actor of Eq. (9) if kept, else the online one."""
        return self.actor if self.actor_avg is None else self.actor_avg

    def act(self, obs: ObsTensors, deterministic: bool = False, guidance: Sequence[GuidanceTerm] | None = None,
            generator: torch.Generator | None = None, noise: torch.Tensor | None = None,
            averaged: bool = False) -> np.ndarray:
        """Sample actions with the full T-step chain.

        Args:
            obs: batched network inputs.
            deterministic: leave out the exploration noise (the chain's own DDPM noise stays, as in QSM's
                evaluation; pass `generator` or `noise` for repeatable draws).
            guidance: optional inference-time cost terms.
            generator: RNG for the chain and the exploration noise (defaults to the learner's).
            noise: optional (T + 1, B, A) injected chain noise.
            averaged: sample with `eval_actor` instead of the online actor.

        Returns:
            (B, A) float32 actions in [-1, 1].
        """
        a = act_diffusion(self.eval_actor if averaged else self.actor, obs,
                          self.generator if generator is None else generator, noise=noise, guidance=guidance,
                          exploration_std=0.0 if deterministic else self.cfg.exploration_std)
        return a.numpy().astype(np.float32, copy=False)

    # ----------------------------------------------------------------------------------------------------------
    def update(self, batch: Batch) -> dict[str, float]:
        """One gradient step of critics and score network on `batch`, in paper order; returns metrics."""
        cfg = self.cfg
        s, a, r, s2, m = batch.obs, batch.action, batch.reward, batch.next_obs, batch.not_done

        # Eqs. (1)-(2): bootstrap target with the current actor and the target critics.
        with torch.no_grad():
            a2 = self.actor.sample(s2.robot, s2.humans, s2.mask, schedule=self.target_schedule,
                                   generator=self.generator)
            if cfg.target_action_noise > 0:
                a2 = (a2 + cfg.target_action_noise * torch.randn(a2.shape, generator=self.generator)).clamp(-1, 1)
            q1_targ, q2_targ = self.critic_targ(s2.robot, s2.humans, s2.mask, a2)
            target_q = r + self.discount * m * torch.minimum(q1_targ, q2_targ)  # (B,)

        # Eq. (3): critic regression.
        critic_loss, q1 = fit_critics(self.critic, self.critic_opt, s, a, target_q)

        # Eqs. (4)-(6): score matching onto -alpha grad_a Q with the updated critics.
        metrics = self.score_update(s, a)

        # Eq. (7): Polyak averaging of the target critics.
        polyak(self.critic_targ, self.critic, cfg.tau)
        self.num_updates += 1
        metrics.update(critic_loss=float(critic_loss), q1=float(q1.mean()),
                       target_q=float(target_q.mean()), alpha=float(self.alpha))
        return metrics

    def score_update(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """Eqs. (4)-(6) on states `s` and replay actions `a` (B, A), using `self.critic` as it stands."""
        sched = self.actor.schedule
        b = a.shape[0]
        k = torch.randint(0, sched.num_steps, (b,), generator=self.generator)  # (B,)
        eps = torch.randn(a.shape, generator=self.generator)  # (B, A)
        a_k = q_sample(a, k, eps, sched).requires_grad_(True)  # Eq. (4)
        # Eq. (5): mean of the two critics' action gradients at the noised action; encoders run without grad.
        with torch.no_grad():
            c1 = self.critic.q1.encode(s.robot, s.humans, s.mask)
            c2 = self.critic.q2.encode(s.robot, s.humans, s.mask)
        q_sum = self.critic.q1.q_from_embedding(c1, a_k) + self.critic.q2.q_from_embedding(c2, a_k)
        (grad_q,) = torch.autograd.grad(q_sum.sum(), a_k)
        grad_q = 0.5 * grad_q  # (B, A)
        # Eq. (6).
        cond = self.actor.encoder(s.robot, s.humans, s.mask)  # (B, E)
        eps_pred = self.actor.eps_net(a_k.detach(), k, cond)  # (B, A)
        score_loss = (eps_pred + self.alpha * grad_q).pow(2).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        score_loss.backward()
        self.actor_opt.step()
        if self.actor_avg is not None:
            polyak(self.actor_avg, self.actor, self.cfg.actor_ema_tau)  # Eq. (9)
        return {"score_loss": float(score_loss.detach()), "grad_q_norm": float(grad_q.norm(dim=-1).mean())}

    def critic_warm_start(self, batch: Batch, returns: torch.Tensor) -> float:
        """One critic regression step onto demonstration returns (`colson.algos.common.regress_critics`)."""
        return regress_critics(self.critic, self.critic_targ, self.critic_opt, batch, returns)

    def actor_warm_start(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """Fit the score network to the warm critics (Eq. 6 at the starting alpha) on demonstration states."""
        return self.score_update(s, a)

    # Loop interface (colson.training, see LearnerBase): the per-episode schedule and one training step.
    def set_progress(self, episodes: int) -> None:
        """Eq. (8) after `episodes` finished training episodes."""
        self.alpha = self.qsm.alpha_at(episodes)

    def train_step(self, replay: ReplayBuffer, rng: np.random.Generator) -> dict[str, float]:
        """`update` on one uniform minibatch of `replay`."""
        return self.update(replay.sample(self.cfg.batch_size, rng))

    # ----------------------------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """`LearnerBase.state_dict` plus alpha and, if kept, the averaged actor."""
        return {**super().state_dict(), "alpha": float(self.alpha),
                **({"actor_avg": self.actor_avg.state_dict()} if self.actor_avg is not None else {})}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.alpha = float(state["alpha"])
        if self.actor_avg is not None:
            self.actor_avg.load_state_dict(state["actor_avg"])
