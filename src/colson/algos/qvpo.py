"""QVPO: Q-weighted variational policy optimisation of a diffusion policy (a COLSON baseline).

Paper: S. Ding, K. Hu, Z. Zhang, K. Ren, W. Zhang, J. Yu, J. Wang, Y. Shi, "Diffusion-based Reinforcement
Learning via Q-weighted Variational Policy Optimization", NeurIPS 2024 (arXiv 2405.16173). Reference code read,
not copied: `wadx2019/qvpo` (agent/qvpo.py, run with --weighted --aug), whose defaults QVPOConfig takes.

Objects: the diffusion actor (own GNN, colson's T-step chain), its Polyak target actor, twin critics with Polyak
targets. Acting and evaluation are best-of-N by the online critic (`best_of_n`): N_b = 4 chains per state while
collecting, 32 at evaluation. One `train_step` on two replay minibatches:

    (1) a'_k ~ pi_target(s'), k = 1..N_tgt;  a'* = argmax_k min_i Q'_i(s', a'_k)
    (2) y = r + gamma^(dt v_pref) m min_i Q'_i(s', a'*)
    (3) L_critic = mean_B (Q_1(s, a) - y)^2 + mean_B (Q_2(s, a) - y)^2          Adam, grad norm <= grad_clip
    (4) on a fresh batch of states: a_j ~ pi(s), j = 1..N_train,  q_j = min_i Q_i(s, a_j)   (updated critics)
        a* = argmax_j q_j,  w(s) = max(q(a*) - mean_j q_j, 0)                         the "qadv" Q-weight
    (5) u_l ~ U[-1, 1]^A, l = 1..N_e, each weighted w_ent w(s)                         the entropy term
    (6) L_pi = 1 / (B (1 + N_e) A) sum_i w_i |eps - eps_theta(sqrt(abar_k) x_i + sqrt(1 - abar_k) eps, k, s_i)|^2
        over x_i in {a*, u_1..u_Ne} per state, k ~ U{0..T-1}; the weights are not normalised     Adam
    (7) Q'_i <- (1 - tau) Q'_i + tau Q_i;  theta' <- (1 - tau_a) theta' + tau_a theta
    (8) w_ent = min(w0, max(w_min, w0 (1 - episodes / entropy_anneal_episodes)))      after every round

Choices for colson: the VP schedule and T = 100 of every colson chain for acting and evaluation (QVPO's code:
cosine, T = 20); the N_tgt target and N_train candidate chains use the critic target's respaced chain
(`learner.target_sampling_steps`, 10 steps), which is what makes 64 candidates per state affordable on a CPU; the
entropy weight anneals over episodes instead of environment steps; the CrowdNav discount; the same critic warm
start as QSM and a behaviour-cloning actor warm start (Eq. 6 with unit weights on the ORCA actions). The shipped
policy file carries the critics too, since evaluation picks among candidates by Q.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from colson.algos.common import (Batch, LearnerBase, LearnerConfig, ObsSpec, ObsTensors, ReplayBuffer, fit_critics,
                                 polyak, regress_critics)
from colson.nets.critic import TwinCritic
from colson.nets.denoiser import DiffusionActor
from colson.nets.schedule import Schedule, q_sample


@dataclass(frozen=True)
class QVPOConfig:
    """QVPO's own hyperparameters (QVPO code defaults). Networks, critic learning rate, batch size, tau
    and the respaced chain length come from the shared `learner` section of the training config."""

    behaviour_samples: int = 4
    """N_b: chains per state while collecting, the best by Q executed."""
    target_samples: int = 4
    """N_tgt of (1)."""
    train_samples: int = 64
    """N_train of (4)."""
    entropy_samples: int = 10
    """N_e of (5)."""
    eval_samples: int = 32
    """Chains per state at validation and evaluation."""
    entropy_weight: float = 0.02
    """w0 of (8)."""
    entropy_weight_min: float = 0.002
    """w_min of (8)."""
    entropy_anneal_episodes: int = 20_000
    """Episodes over which (8) anneals (QVPO: the run's environment steps)."""
    actor_lr: float = 1e-4
    """Adam learning rate of (6)."""
    grad_clip: float = 2.0
    """Global grad-norm clip of the critic and actor steps (0: none)."""
    actor_target_tau: float = 0.005
    """Polyak rate of the target actor (7)."""

    def __post_init__(self) -> None:
        for name in ("behaviour_samples", "target_samples", "train_samples", "eval_samples",
                     "entropy_anneal_episodes"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"qvpo.{name} must be an integer >= 1; got {v!r}")
        if isinstance(self.entropy_samples, bool) or not isinstance(self.entropy_samples, int) \
                or self.entropy_samples < 0:
            raise ValueError(f"qvpo.entropy_samples must be an integer >= 0; got {self.entropy_samples!r}")
        if not 0 <= self.entropy_weight_min <= self.entropy_weight:
            raise ValueError(f"qvpo.entropy_weight_min must be in [0, entropy_weight]; "
                             f"got {self.entropy_weight_min!r} with entropy_weight {self.entropy_weight!r}")
        if not (isinstance(self.actor_lr, (int, float)) and self.actor_lr > 0):
            raise ValueError(f"qvpo.actor_lr must be a number > 0; got {self.actor_lr!r}")
        if not self.grad_clip >= 0:
            raise ValueError(f"qvpo.grad_clip must be >= 0 (0: no clip); got {self.grad_clip!r}")
        if not 0 < self.actor_target_tau <= 1:
            raise ValueError(f"qvpo.actor_target_tau must be in (0, 1]; got {self.actor_target_tau!r}")

    def entropy_weight_at(self, episodes: int) -> float:
        """Eq. (8)."""
        w0 = self.entropy_weight
        frac = max(0, episodes) / self.entropy_anneal_episodes
        return float(min(w0, max(self.entropy_weight_min, w0 * (1.0 - frac))))


def candidates(actor: DiffusionActor, critic: TwinCritic, s: ObsTensors, n: int, *,
               schedule: Schedule | None = None, generator: torch.Generator | None = None,
               noise: torch.Tensor | None = None, noise_scale: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """n chains per state, scored by min_i Q_i.

    Args:
        actor, critic: the networks to sample and score with.
        s: (B, ...) states.
        n: chains per state.
        schedule: the chain (default the actor's full one).
        generator: RNG of the chains.
        noise: optional (K + 1, B n, A) chain noise, rows ordered state-major (row b n + j is state b's j-th).
        noise_scale: scale of the chains' per-step noise.

    Returns:
        ((B, n, A) actions in [-1, 1], (B, n) min Q).
    """
    b = s.batch_size
    a = actor.sample(s.robot, s.humans, s.mask, schedule=schedule, generator=generator, noise=noise, repeats=n,
                     noise_scale=noise_scale)
    c1 = critic.q1.encode(s.robot, s.humans, s.mask).repeat_interleave(n, 0)  # each state encoded once
    c2 = critic.q2.encode(s.robot, s.humans, s.mask).repeat_interleave(n, 0)
    q = torch.minimum(critic.q1.q_from_embedding(c1, a), critic.q2.q_from_embedding(c2, a))
    return a.reshape(b, n, -1), q.reshape(b, n)


def best_of_n(actor: DiffusionActor, critic: TwinCritic, s: ObsTensors, n: int, *, row_exact: bool = False,
              noise_scale: float = 1.0, **kwargs) -> torch.Tensor:
    """(B, A): for each state the candidate of `candidates` with the highest min Q (ties: the first). The
    best-of-N family's one acting path (QVPO's `act`, `colson.policy.BestOfNPolicy`); `row_exact` samples and
    scores each row on its own (`colson.nets.compiled`), so that a state's action is the same bits in any batch."""
    if not row_exact:
        a, q = candidates(actor, critic, s, n, noise_scale=noise_scale, **kwargs)
        return a[torch.arange(a.shape[0]), q.argmax(dim=1)]
    from colson.nets.compiled import critic_rows

    b = s.batch_size
    a = actor.sample(s.robot, s.humans, s.mask, repeats=n, noise_scale=noise_scale, row_exact=True,
                     **kwargs).numpy()  # (B n, A), state-major
    inputs = (s.robot.numpy(), s.humans.numpy(), s.mask.numpy())
    q = np.minimum(critic_rows(critic.q1, *inputs, a, repeats=n), critic_rows(critic.q2, *inputs, a, repeats=n))
    return torch.from_numpy(a.reshape(b, n, -1)[np.arange(b), q.reshape(b, n).argmax(axis=1)])  # (B, A)


class QVPO(LearnerBase):
    """QVPO learner: diffusion actor and its target, twin critics and the step of Eqs. (1)-(8)."""

    STATE = ("actor", "actor_targ", "critic", "critic_targ", "actor_opt", "critic_opt")
    """Modules and optimisers in the checkpoint (`LearnerBase.state_dict`)."""

    def __init__(self, cfg: LearnerConfig, qvpo: QVPOConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        dims = self._setup(cfg, obs_spec, seed, device)
        self.qvpo = qvpo
        self.actor = DiffusionActor(cfg.denoiser, cfg.gnn, *dims).to(self.device)
        self.actor_targ = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic = TwinCritic(cfg.critic, cfg.gnn, *dims).to(self.device)
        self.critic_targ = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=qvpo.actor_lr, eps=1e-5, foreach=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr, eps=1e-5, foreach=True)
        self.target_schedule = self.actor.schedule.respace(cfg.target_sampling_steps)
        self.entropy_weight = qvpo.entropy_weight_at(0)

    @property
    def eval_critic(self) -> TwinCritic:
        """Shipped beside the actor: evaluation picks among candidates by Q."""
        return self.critic

    def act(self, obs: ObsTensors, deterministic: bool = False, guidance: Sequence | None = None,
            generator: torch.Generator | None = None, noise: torch.Tensor | None = None,
            averaged: bool = False) -> np.ndarray:
        """Best of N_b full chains (N_eval when `deterministic`) by the online critic; (B, A) float32."""
        if guidance:
            raise ValueError("guidance is not available for QVPO, whose action is the best of several chains by Q")
        n = self.qvpo.eval_samples if deterministic else self.qvpo.behaviour_samples
        with torch.inference_mode():
            gen = self.generator if generator is None else generator
            a = best_of_n(self.actor, self.critic, obs, n, generator=gen, noise=noise)
        return a.numpy().astype(np.float32, copy=False)

    def set_progress(self, episodes: int) -> None:
        """Eq. (8) after `episodes` finished training episodes."""
        self.entropy_weight = self.qvpo.entropy_weight_at(episodes)

    # ----------------------------------------------------------------------------------------------------------
    def train_step(self, replay: ReplayBuffer, rng: np.random.Generator) -> dict[str, float]:
        """Eqs. (1)-(7) on two uniform minibatches of `replay`; returns metrics."""
        cfg, qvpo = self.cfg, self.qvpo
        batch = replay.sample(cfg.batch_size, rng)
        s, a, r, s2, m = batch.obs, batch.action, batch.reward, batch.next_obs, batch.not_done

        # Eqs. (1)-(2).
        with torch.no_grad():
            _, q_next = candidates(self.actor_targ, self.critic_targ, s2, qvpo.target_samples,
                                   schedule=self.target_schedule, generator=self.generator)
            target_q = r + self.discount * m * q_next.max(dim=1).values  # (B,)

        # Eq. (3).
        critic_loss, q1 = fit_critics(self.critic, self.critic_opt, s, a, target_q, self.qvpo.grad_clip)

        # Eqs. (4)-(6) on a fresh batch of states.
        states = replay.sample(cfg.batch_size, rng).obs
        metrics = self.policy_update(states)

        # Eq. (7).
        polyak(self.critic_targ, self.critic, cfg.tau)
        polyak(self.actor_targ, self.actor, qvpo.actor_target_tau)
        self.num_updates += 1
        metrics.update(critic_loss=float(critic_loss), q1=float(q1.mean()),
                       target_q=float(target_q.mean()), entropy_weight=self.entropy_weight)
        return metrics

    def policy_update(self, s: ObsTensors) -> dict[str, float]:
        """Eqs. (4)-(6) on states `s`, with `self.critic` as it stands."""
        qvpo = self.qvpo
        b, n_e = s.batch_size, qvpo.entropy_samples
        with torch.no_grad():
            cand, q = candidates(self.actor, self.critic, s, qvpo.train_samples, schedule=self.target_schedule,
                                 generator=self.generator)  # Eq. (4)
            best = q.argmax(dim=1)
            a_star = cand[torch.arange(b), best]  # (B, A)
            w = torch.clamp(q[torch.arange(b), best] - q.mean(dim=1), min=0.0)  # (B,)
            uniform = torch.rand((b, n_e, a_star.shape[-1]), generator=self.generator) * 2.0 - 1.0  # Eq. (5)
        x = torch.cat([a_star[:, None], uniform], dim=1).reshape(b * (1 + n_e), -1)  # state-major rows
        weights = torch.cat([w[:, None], self.entropy_weight * w[:, None].expand(b, n_e)], dim=1).reshape(-1)
        return self.weighted_bc(s, x, weights, 1 + n_e) | {"q_weight": float(w.mean())}

    def weighted_bc(self, s: ObsTensors, x: torch.Tensor, weights: torch.Tensor, per_state: int) -> dict[str, float]:
        """Eq. (6): the weighted denoising loss of actions `x` (B per_state, A), rows state-major."""
        sched = self.actor.schedule
        k = torch.randint(0, sched.num_steps, (x.shape[0],), generator=self.generator)
        eps = torch.randn(x.shape, generator=self.generator)
        x_k = q_sample(x, k, eps, sched)
        cond = self.actor.encoder(s.robot, s.humans, s.mask).repeat_interleave(per_state, 0)  # (B per_state, E)
        loss = (weights[:, None] * (self.actor.eps_net(x_k, k, cond) - eps).square()).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.qvpo.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.qvpo.grad_clip)
        self.actor_opt.step()
        return {"score_loss": float(loss.detach())}

    def actor_warm_start(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """Eq. (6) with unit weights on demonstrations (behaviour cloning); the target actor follows."""
        out = self.weighted_bc(s, a, torch.ones(a.shape[0]), 1)
        self.actor_targ.load_state_dict(self.actor.state_dict())
        return out

    def critic_warm_start(self, batch: Batch, returns: torch.Tensor) -> float:
        """One critic regression step onto demonstration returns, as QSM's."""
        return regress_critics(self.critic, self.critic_targ, self.critic_opt, batch, returns)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "entropy_weight": float(self.entropy_weight)}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.entropy_weight = float(state["entropy_weight"])
