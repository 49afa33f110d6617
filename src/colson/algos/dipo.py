"""DIPO: a diffusion policy trained online by action gradient (a COLSON baseline).

Paper: L. Yang, Z. Huang, F. Lei, Y. Zhong, Y. Yang, C. Fang, S. Wen, B. Zhou, Z. Lin, "Policy Representation via
Diffusion Probability Model for Reinforcement Learning", 2023 (arXiv 2305.13122). Reference code read, not
copied: `BellmanTimeHut/DIPO` (agent/DiPo.py); the hyperparameters are the code's defaults (DIPOConfig).

Objects: the diffusion actor (own GNN, the same network and T-step chain as QSM's), its Polyak target actor, twin
critics with Polyak targets, and the diffusion memory: the replay column `memory_action`, one improved action per
transition, initialised to the action taken. One `train_step` on the replay D:

    (1) (s, a, r, s', m) ~ D;  a' ~ pi_target(s')              the target actor's chain (respaced, as QSM's)
    (2) y = r + gamma^(dt v_pref) m min_i Q'_i(s', a')
    (3) L_critic = mean_B (Q_1(s, a) - y)^2 + mean_B (Q_2(s, a) - y)^2             Adam, grad norm <= grad_clip
    (4) an independent batch (s, a~) of the memory; a fresh Adam(lr = action_lr) over a~, K times:
            g = grad_a~ [-sum_B min_i Q_i(s, a~)],  g <- g min(1, A ratio / |g|_F),  Adam step,  a~ <- clip(a~)
        (`action_optimizer: ascent` takes the paper's plain step a~ <- a~ - action_lr g instead of Adam's)
        and write a~ back to the memory, so improvements accumulate over updates (`accumulate`; off: a~ starts
        from the action taken every time and nothing is written back)
    (5) L_bc = mean_B mean_A (eps - eps_theta(sqrt(abar_k) a~ + sqrt(1 - abar_k) eps, k, c(s)))^2,  k ~ U{0..T-1}
        (plain diffusion behaviour cloning of the improved actions)                 Adam, grad norm <= grad_clip
    (6) Q'_i <- (1 - tau) Q'_i + tau Q_i;  theta' <- (1 - tau_a) theta' + tau_a theta

Acting samples the online actor's chain with its DDPM noise and no added Gaussian (DIPO acts with rho = 1); the
shipped policy is the online actor, evaluated with the posterior-mean chain (rho = 0, `eval_noise_scale`), as in
the DIPO code. Choices for colson: the VP schedule and T = 100 of every colson diffusion policy (DIPO's code uses
a cosine schedule), the CrowdNav discount, the same critic warm start on the ORCA pre-fill as QSM, and the actor
warm start is step (5) on the pre-fill's ORCA actions.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from colson.algos.common import (Batch, LearnerBase, LearnerConfig, ObsSpec, ObsTensors, ReplayBuffer,
                                 act_diffusion, fit_critics, make_batch, polyak, regress_critics)
from colson.nets.critic import TwinCritic
from colson.nets.denoiser import DiffusionActor
from colson.nets.schedule import GuidanceTerm, q_sample

MEMORY = "memory_action"
"""Replay column of the diffusion memory."""
ACTION_OPTIMIZERS = ("adam", "ascent")


@dataclass(frozen=True)
class DIPOConfig:
    """DIPO's own hyperparameters (DIPO code defaults). Networks, learning rates, batch size, tau and the
    target chain length come from the shared `learner` section of the training config."""

    action_lr: float = 0.03
    """Adam learning rate of the action gradient (4)."""
    action_gradient_steps: int = 20
    """K of (4)."""
    action_grad_ratio: float = 0.1
    """The action gradient's Frobenius norm over the batch is clipped to action_dim * ratio."""
    grad_clip: float = 2.0
    """Global grad-norm clip of the critic and actor steps (0: none)."""
    actor_target_tau: float = 0.005
    """Polyak rate of the target actor (6)."""
    eval_noise_scale: float = 0.0
    """Chain noise scale of validation and of the shipped policy (DIPO evaluates the posterior-mean chain)."""
    action_optimizer: str = "adam"
    """Step of (4): adam (DIPO's code: a fresh Adam per update, which moves each coordinate by about action_lr
    per step whatever the gradient's size) or ascent (the paper's a <- a + eta grad_a Q, eta = action_lr)."""
    accumulate: bool = True
    """Write improved actions back to the memory, so that a row's improvements add up over updates (DIPO's code);
    False improves the action taken afresh at every visit, at most K * action_lr away from it."""

    def __post_init__(self) -> None:
        for name in ("action_lr", "action_grad_ratio"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) > 0):
                raise ValueError(f"dipo.{name} must be a number > 0; got {getattr(self, name)!r}")
        if not (isinstance(self.action_gradient_steps, int) and self.action_gradient_steps >= 0):
            raise ValueError(f"dipo.action_gradient_steps must be an integer >= 0; got {self.action_gradient_steps!r}")
        if not self.grad_clip >= 0:
            raise ValueError(f"dipo.grad_clip must be >= 0 (0: no clip); got {self.grad_clip!r}")
        if not 0 < self.actor_target_tau <= 1:
            raise ValueError(f"dipo.actor_target_tau must be in (0, 1]; got {self.actor_target_tau!r}")
        if self.action_optimizer not in ACTION_OPTIMIZERS:
            raise ValueError(f"dipo.action_optimizer must be one of {', '.join(ACTION_OPTIMIZERS)}; "
                             f"got {self.action_optimizer!r}")
        if not isinstance(self.accumulate, bool):
            raise ValueError(f"dipo.accumulate must be true or false; got {self.accumulate!r}")
        if not 0 <= self.eval_noise_scale <= 1:
            raise ValueError(f"dipo.eval_noise_scale must be in [0, 1]; got {self.eval_noise_scale!r}")


class DIPO(LearnerBase):
    """DIPO learner: networks, optimisers, the diffusion memory's layout and the step of Eqs. (1)-(6)."""

    STATE = ("actor", "actor_targ", "critic", "critic_targ", "actor_opt", "critic_opt")
    """Modules and optimisers in the checkpoint (`LearnerBase.state_dict`)."""

    def __init__(self, cfg: LearnerConfig, dipo: DIPOConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        dims = self._setup(cfg, obs_spec, seed, device)
        self.dipo = dipo
        self.actor = DiffusionActor(cfg.denoiser, cfg.gnn, *dims).to(self.device)
        self.actor_targ = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic = TwinCritic(cfg.critic, cfg.gnn, *dims).to(self.device)
        self.critic_targ = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, eps=1e-5, foreach=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, eps=1e-5, foreach=True)
        self.target_schedule = self.actor.schedule.respace(cfg.target_sampling_steps)

    # ----------------------------------------------------------------------------------------------------------
    @property
    def replay_columns(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """Extra replay columns: the diffusion memory."""
        return {MEMORY: ((self.spec.action_dim,), "float32")}

    def replay_rows(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """Values of the extra columns for newly stored transitions: the memory starts at the action taken."""
        return {MEMORY: np.asarray(action, np.float32)}

    def act(self, obs: ObsTensors, deterministic: bool = False, guidance: Sequence[GuidanceTerm] | None = None,
            generator: torch.Generator | None = None, noise: torch.Tensor | None = None,
            averaged: bool = False) -> np.ndarray:
        """Actions from the online actor's full chain: DDPM noise while training, `eval_noise_scale` when
        `deterministic` (validation). `averaged` is accepted for the loop's sake; DIPO ships the online actor."""
        a = act_diffusion(self.actor, obs, self.generator if generator is None else generator, noise=noise,
                          guidance=guidance, noise_scale=self.dipo.eval_noise_scale if deterministic else 1.0)
        return a.numpy().astype(np.float32, copy=False)

    # ----------------------------------------------------------------------------------------------------------
    def train_step(self, replay: ReplayBuffer, rng: np.random.Generator) -> dict[str, float]:
        """Eqs. (1)-(6) on two minibatches of `replay` (which must hold the memory column); returns metrics."""
        cfg = self.cfg
        batch = replay.sample(cfg.batch_size, rng)
        s, a, r, s2, m = batch.obs, batch.action, batch.reward, batch.next_obs, batch.not_done

        # Eqs. (1)-(2): bootstrap on the target actor's action.
        with torch.no_grad():
            a2 = self.actor_targ.sample(s2.robot, s2.humans, s2.mask, schedule=self.target_schedule,
                                        generator=self.generator)
            q1_targ, q2_targ = self.critic_targ(s2.robot, s2.humans, s2.mask, a2)
            target_q = r + self.discount * m * torch.minimum(q1_targ, q2_targ)  # (B,)

        # Eq. (3).
        critic_loss, q1 = fit_critics(self.critic, self.critic_opt, s, a, target_q, self.dipo.grad_clip)

        # Eq. (4): action gradient on an independent memory batch, written back.
        idx = replay.sample_indices(cfg.batch_size, rng)
        mem = make_batch(replay.get(idx))
        improved, q_gain = self.improve_actions(mem.obs, mem.extra[MEMORY] if self.dipo.accumulate else mem.action)
        if self.dipo.accumulate:
            replay.put(MEMORY, idx, improved.numpy())

        # Eq. (5).
        metrics = self.bc_update(mem.obs, improved)

        # Eq. (6).
        polyak(self.critic_targ, self.critic, cfg.tau)
        polyak(self.actor_targ, self.actor, self.dipo.actor_target_tau)
        self.num_updates += 1
        metrics.update(critic_loss=float(critic_loss), q1=float(q1.mean()),
                       target_q=float(target_q.mean()), action_q_gain=q_gain)
        return metrics

    def improve_actions(self, s: ObsTensors, actions: torch.Tensor) -> tuple[torch.Tensor, float]:
        """Eq. (4): K clipped Adam steps up min_i Q_i(s, .) from `actions` (B, A); returns (new actions in
        [-1, 1], mean gain of min Q). The critic's weights are left untouched."""
        dipo = self.dipo
        with torch.no_grad():
            c1 = self.critic.q1.encode(s.robot, s.humans, s.mask)
            c2 = self.critic.q2.encode(s.robot, s.humans, s.mask)

        def min_q(x):
            return torch.minimum(self.critic.q1.q_from_embedding(c1, x), self.critic.q2.q_from_embedding(c2, x))

        x = actions.detach().clone().requires_grad_(True)
        with torch.no_grad():
            q_before = min_q(x).mean()
        opt = (torch.optim.Adam([x], lr=dipo.action_lr, eps=1e-5) if dipo.action_optimizer == "adam"
               else torch.optim.SGD([x], lr=dipo.action_lr))
        max_norm = self.spec.action_dim * dipo.action_grad_ratio
        for _ in range(dipo.action_gradient_steps):
            opt.zero_grad(set_to_none=True)
            (grad,) = torch.autograd.grad(-min_q(x).sum(), x)
            x.grad = grad * min(1.0, max_norm / (float(grad.norm()) + 1e-6))
            opt.step()
            with torch.no_grad():
                x.clamp_(-1.0, 1.0)
        x = x.detach()
        with torch.no_grad():
            gain = float(min_q(x).mean() - q_before)
        return x, gain

    def bc_update(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """Eq. (5): one denoising-regression step of the actor onto actions `a` (B, A)."""
        sched = self.actor.schedule
        k = torch.randint(0, sched.num_steps, (a.shape[0],), generator=self.generator)  # (B,)
        eps = torch.randn(a.shape, generator=self.generator)  # (B, A)
        a_k = q_sample(a, k, eps, sched)
        cond = self.actor.encoder(s.robot, s.humans, s.mask)  # (B, E)
        bc_loss = (self.actor.eps_net(a_k, k, cond) - eps).pow(2).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        bc_loss.backward()
        if self.dipo.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.dipo.grad_clip)
        self.actor_opt.step()
        return {"score_loss": float(bc_loss.detach())}

    def actor_warm_start(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """Behaviour cloning of demonstrations, Eq. (5); the target actor follows."""
        out = self.bc_update(s, a)
        self.actor_targ.load_state_dict(self.actor.state_dict())
        return out

    def critic_warm_start(self, batch: Batch, returns: torch.Tensor) -> float:
        """One critic regression step onto demonstration returns, as QSM's."""
        return regress_critics(self.critic, self.critic_targ, self.critic_opt, batch, returns)
