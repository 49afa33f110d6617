"""AWR: advantage-weighted regression with a state-value critic and TD(lambda) returns (a COLSON baseline).

Paper: X. B. Peng, A. Kumar, G. Zhang, S. Levine, "Advantage-Weighted Regression: Simple and Scalable Off-Policy
Reinforcement Learning", 2019 (arXiv 1910.00177). Reference code read, not copied: `xbpeng/awr`
(learning/awr_agent.py), whose values AWRConfig takes.

Objects: a Gaussian actor pi (own GNN, linear mean, fixed sigma; `colson.nets.gaussian`) and a state-value
network V (own GNN, ReLU MLP; `colson.nets.critic.ValueNet`), both trained by SGD with momentum. AWR is
batch-iterative: every `refresh_every` updates, over the `window` most recent replay rows, ordered by episode and
step, with the current V,

    (1) R_i = r_i + gamma^(dt v_pref) m_i [(1 - lambda) V(s'_i) + lambda R_{i+1}]       TD(lambda) return;
        R_{i+1} := V(s'_i) on an episode's last stored row (a timeout or a running episode bootstraps),
        m_i = 0 on success and collision
    (2) A_i = R_i - V(s_i),   A^_i = (A_i - mean A) / (std A + 1e-5),   w_i = min(exp(A^_i / beta), w_max)

and then each update takes one critic step and `actor_steps` actor steps, each on its own uniform minibatch of
the window:

    (3) L_V = mean_B 1/2 (R - V(s))^2
    (4) L_pi = -mean_B w log pi(a | s) + c_b mean_B 1/2 sum_A (min(mu - (-1), 0)^2 + max(mu - 1, 0)^2)

with the replay actions a and the bound penalty c_b on the mean mu. Acting samples pi (clipped to the box);
validation and evaluation take the mean (the environment clips it to the disc).

Choices for colson: the loop's shared replay (AWR keeps a FIFO of whole paths; here the window of the newest
rows, whose oldest episode may be cut at its start), the CrowdNav discount, AWR's schedule per sample (about 0.1
critic and 0.5 actor steps per environment step: 4 updates per ~45-step episode, 5 actor steps each) with the
shared batch of 128 instead of 256, no state or value normalisation (CrowdNav's observation is already in
metres and its returns lie in [-0.25, 1]), and the same pre-fill and warm starts as the other learners (V onto
the demonstrations' Monte Carlo returns, pi by maximum likelihood on their actions).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from colson.algos.common import Batch, GaussianLearner, LearnerConfig, ObsSpec, ObsTensors, ReplayBuffer, make_batch
from colson.nets.critic import CriticConfig, ValueNet
from colson.nets.gaussian import GaussianActor, GaussianConfig


@dataclass(frozen=True)
class AWRConfig:
    """AWR's own hyperparameters (AWR code values). Encoder shape and batch size come from the shared
    `learner` section of the training config (the discount from `sim`)."""

    actor: GaussianConfig = field(default_factory=lambda: GaussianConfig(hidden=(128, 64), tanh_mean=False,
                                                                          fixed_std=0.4))
    """Policy MLP, linear mean, fixed sigma."""
    value: CriticConfig = field(default_factory=lambda: CriticConfig(hidden=(128, 64)))
    """V MLP widths."""
    lam: float = 0.95
    """lambda of the TD(lambda) return (1)."""
    beta: float = 1.0
    """Temperature of the advantage weights (2)."""
    max_weight: float = 20.0
    """w_max of (2)."""
    window: int = 50_000
    """Newest replay rows that returns, advantages and minibatches are drawn from (AWR's buffer)."""
    refresh_every: int = 100
    """Updates between recomputations of (1)-(2) (AWR: once per 2048 samples; ~2,300 here at 4 per episode)."""
    actor_steps: int = 5
    """Actor steps per update, each on its own minibatch (AWR: 1000 actor per 200 critic steps)."""
    critic_lr: float = 1e-2
    """SGD learning rate of V."""
    actor_lr: float = 5e-5
    """SGD learning rate of pi."""
    momentum: float = 0.9
    """SGD momentum of both."""
    bound_weight: float = 10.0
    """c_b of (4)."""

    def __post_init__(self) -> None:
        for name in ("beta", "max_weight", "critic_lr", "actor_lr"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) > 0):
                raise ValueError(f"awr.{name} must be a number > 0; got {getattr(self, name)!r}")
        if not 0 <= self.lam <= 1:
            raise ValueError(f"awr.lam must be in [0, 1]; got {self.lam!r}")
        if not 0 <= self.momentum < 1:
            raise ValueError(f"awr.momentum must be in [0, 1); got {self.momentum!r}")
        if not self.bound_weight >= 0:
            raise ValueError(f"awr.bound_weight must be >= 0; got {self.bound_weight!r}")
        for name in ("window", "refresh_every", "actor_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"awr.{name} must be an integer >= 1; got {v!r}")
        if self.actor.fixed_std <= 0:
            raise ValueError("awr.actor.fixed_std must be > 0: AWR's policy has a fixed sigma")


def td_lambda_returns(reward: np.ndarray, v_next: np.ndarray, not_done: np.ndarray, episode_id: np.ndarray,
                      step_idx: np.ndarray, discount: float, lam: float) -> np.ndarray:
    """Eq. (1) for every row: rows may interleave episodes; `episode_id` and `step_idx` order them.

    Args:
        reward, v_next, not_done: (n,) r_i, V(s'_i) and m_i.
        episode_id, step_idx: (n,) each row's episode and step within it.
        discount: gamma per step.
        lam: lambda.

    Returns:
        (n,) float64 R_i, in the rows' own order.
    """
    order = np.lexsort((step_idx, episode_id))
    out = np.empty(len(reward), np.float64)
    ahead = 0.0  # R_{i+1}
    for j in range(len(order) - 1, -1, -1):
        i = order[j]
        last = j == len(order) - 1 or episode_id[order[j + 1]] != episode_id[i]
        if last:
            ahead = float(v_next[i])
        ahead = float(reward[i]) + discount * float(not_done[i]) * ((1.0 - lam) * float(v_next[i]) + lam * ahead)
        out[i] = ahead
    return out


class AWR(GaussianLearner):
    """AWR learner: Gaussian actor, V network, the refresh of Eqs. (1)-(2) and the steps of Eqs. (3)-(4)."""

    STATE = ("actor", "value", "actor_opt", "value_opt")
    """Modules and optimisers in the checkpoint; the current window's rows, returns and weights are added."""

    def __init__(self, cfg: LearnerConfig, awr: AWRConfig, obs_spec: ObsSpec, seed: int = 0, device: str = "cpu"):
        robot_dim, human_dim, action_dim = self._setup(cfg, obs_spec, seed, device)
        self.awr = awr
        self.actor = GaussianActor(awr.actor, cfg.gnn, robot_dim, human_dim, action_dim).to(self.device)
        self.value = ValueNet(awr.value, cfg.gnn, robot_dim, human_dim).to(self.device)
        self.actor_opt = torch.optim.SGD(self.actor.parameters(), lr=awr.actor_lr, momentum=awr.momentum)
        self.value_opt = torch.optim.SGD(self.value.parameters(), lr=awr.critic_lr, momentum=awr.momentum)
        self.rows = np.zeros(0, np.int64)  # replay rows of the window
        self.returns = np.zeros(0, np.float32)  # (1) per window row
        self.weights = np.zeros(0, np.float32)  # (2) per window row

    # ----------------------------------------------------------------------------------------------------------
    @torch.no_grad()
    def refresh(self, replay: ReplayBuffer, chunk: int = 4096) -> None:
        """Eqs. (1)-(2) over the newest `window` rows of `replay`, with the current V."""
        n = min(self.awr.window, len(replay))
        rows = (replay.pos - n + np.arange(n)) % replay.capacity if len(replay) == replay.capacity \
            else np.arange(len(replay) - n, len(replay))
        v, v_next = np.empty(n, np.float64), np.empty(n, np.float64)
        for lo in range(0, n, chunk):
            b = make_batch(replay.get(rows[lo:lo + chunk]), self.device)
            v[lo:lo + chunk] = self.value(b.obs.robot, b.obs.humans, b.obs.mask).numpy()
            v_next[lo:lo + chunk] = self.value(b.next_obs.robot, b.next_obs.humans, b.next_obs.mask).numpy()
        data = replay.data
        terminated = data["terminated"][rows]
        ret = td_lambda_returns(data["reward"][rows], v_next, 1.0 - terminated, data["episode_id"][rows],
                                data["step_idx"][rows], self.discount, self.awr.lam)  # Eq. (1)
        adv = ret - v  # Eq. (2)
        adv = (adv - adv.mean()) / (adv.std() + 1e-5)
        self.rows = rows.astype(np.int64)
        self.returns = ret.astype(np.float32)
        self.weights = np.minimum(np.exp(adv / self.awr.beta), self.awr.max_weight).astype(np.float32)

    def _minibatch(self, replay: ReplayBuffer, rng: np.random.Generator) -> tuple[Batch, torch.Tensor, torch.Tensor]:
        pick = rng.integers(0, len(self.rows), self.cfg.batch_size)
        batch = make_batch(replay.get(self.rows[pick]), self.device)
        return batch, torch.as_tensor(self.returns[pick]), torch.as_tensor(self.weights[pick])

    def train_step(self, replay: ReplayBuffer, rng: np.random.Generator) -> dict[str, float]:
        """One critic step, Eq. (3), and `actor_steps` actor steps, Eq. (4), after a refresh when one is due."""
        if self.num_updates % self.awr.refresh_every == 0 or len(self.rows) == 0:
            self.refresh(replay)
        batch, ret, _ = self._minibatch(replay, rng)
        s = batch.obs
        v = self.value(s.robot, s.humans, s.mask)
        value_loss = 0.5 * F.mse_loss(v, ret)  # Eq. (3)
        self.value_opt.zero_grad(set_to_none=True)
        value_loss.backward()
        self.value_opt.step()
        actor_loss = 0.0
        for _ in range(self.awr.actor_steps):
            batch, _, w = self._minibatch(replay, rng)
            actor_loss += self.actor_update(batch.obs, batch.action, w) / self.awr.actor_steps
        self.num_updates += 1
        return {"critic_loss": float(value_loss.detach()), "score_loss": actor_loss, "q1": float(v.detach().mean()),
                "target_q": float(ret.mean()), "max_weight": float(self.weights.max())}

    def actor_update(self, s: ObsTensors, a: torch.Tensor, w: torch.Tensor) -> float:
        """Eq. (4) on states `s`, replay actions `a` (B, A) and weights `w` (B,); returns the loss."""
        mean = self.actor.mean(s.robot, s.humans, s.mask)
        bound = 0.5 * (torch.clamp(mean + 1.0, max=0.0).square() + torch.clamp(mean - 1.0, min=0.0).square()).sum(-1)
        loss = -(w * self.actor.log_prob(mean, a)).mean() + self.awr.bound_weight * bound.mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return float(loss.detach())

    def actor_warm_start(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """Eq. (4) with unit weights on demonstrations (behaviour cloning)."""
        return {"score_loss": self.actor_update(s, a, torch.ones(a.shape[0]))}

    def critic_warm_start(self, batch: Batch, returns: torch.Tensor) -> float:
        """One Eq. (3) step onto the demonstrations' Monte Carlo returns."""
        s = batch.obs
        loss = 0.5 * F.mse_loss(self.value(s.robot, s.humans, s.mask), returns)
        self.value_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.value_opt.step()
        return float(loss.detach())

    # ----------------------------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {**super().state_dict(), "window_rows": torch.from_numpy(self.rows.copy()),
                "window_returns": torch.from_numpy(self.returns.copy()),
                "window_weights": torch.from_numpy(self.weights.copy())}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.rows = state["window_rows"].numpy().copy()
        self.returns = state["window_returns"].numpy().copy()
        self.weights = state["window_weights"].numpy().copy()
