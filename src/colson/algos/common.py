"""Plumbing shared by the algorithms: observation batching, the action mapping, the replay buffer, Polyak.

Plain functions and one buffer class; every algorithm writes its own update.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch

from colson.nets.critic import CriticConfig
from colson.nets.denoiser import DenoiserConfig
from colson.nets.gnn import GNNConfig
from colson.sim.state import HUMAN_DIM, ROBOT_DIM, Observation


@dataclass(frozen=True)
class ObsSpec:
    """What an algorithm needs to know about the environment to build its networks and its discount."""

    robot_dim: int = ROBOT_DIM
    human_dim: int = HUMAN_DIM
    action_dim: int = 2
    dt: float = 0.25
    """Env step (s); the per-step discount is gamma ** (dt * v_pref), CrowdNav's convention."""
    v_pref: float = 1.0
    """Robot speed bound (m/s); also the action scale."""
    gamma: float = 0.9
    """The task's discount per second at v_pref = 1 (SimParams.gamma): the one the learners bootstrap with and
    the one the return metric is computed with."""

    @property
    def discount(self) -> float:
        """Per-step discount gamma ** (dt * v_pref)."""
        return self.gamma ** (self.dt * self.v_pref)

    @classmethod
    def from_sim(cls, params) -> "ObsSpec":
        """Build from a `colson.sim.state.SimParams`."""
        return cls(dt=params.dt, v_pref=params.robot_v_pref, gamma=params.gamma)


@dataclass(frozen=True)
class LearnerConfig:
    """What every learner shares (TrainConfig.learner): networks, learning rates, target rate, batch, the
    diffusion actor's exploration and target chain. Each learner's own fields are its `TrainConfig.params`."""

    gnn: GNNConfig = field(default_factory=GNNConfig)
    """Encoder shape (the actor and each critic get their own copy)."""
    denoiser: DenoiserConfig = field(default_factory=DenoiserConfig)
    """Noise network and chain (T = 100) of the diffusion learners."""
    critic: CriticConfig = field(default_factory=CriticConfig)
    """Q-head shape."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor (encoder and noise network)."""
    critic_lr: float = 3e-4
    """Adam learning rate of both critics."""
    batch_size: int = 256
    """Replay minibatch size."""
    exploration_std: float = 0.1
    """Std of the Gaussian added to sampled actions while collecting (then clipped to [-1, 1])."""
    target_action_noise: float = 0.1
    """Std of the Gaussian added to the bootstrap action a' (the QSM code adds the exploration noise there too)."""
    target_sampling_steps: int = 100
    """Denoising steps of the chain that draws a' for the critic target (respaced VP chain, the only place a
    shorter chain is allowed; acting and evaluation always use the full T)."""
    actor_ema_tau: float = 0.0
    """Polyak rate of an averaged copy of the actor that validation and the saved policy use; the online actor
    alone acts and learns, so the training run itself is unchanged. 0: no copy (QSM has none; DIPO and QVPO act
    with one)."""

    def __post_init__(self) -> None:
        for name in ("actor_lr", "critic_lr"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"{name} must be a number > 0; got {v!r}")
        if not (isinstance(self.tau, (int, float)) and 0 < self.tau <= 1):
            raise ValueError(f"tau must be in (0, 1]; got {self.tau!r}")
        if not (isinstance(self.actor_ema_tau, (int, float)) and 0 <= self.actor_ema_tau <= 1):
            raise ValueError(f"actor_ema_tau must be a number in [0, 1] (0: off); got {self.actor_ema_tau!r}")
        for name in ("exploration_std", "target_action_noise"):
            if not (isinstance(getattr(self, name), (int, float)) and getattr(self, name) >= 0):
                raise ValueError(f"{name} must be a number >= 0; got {getattr(self, name)!r}")
        if isinstance(self.batch_size, bool) or not (isinstance(self.batch_size, int) and self.batch_size >= 1):
            raise ValueError(f"batch_size must be an integer >= 1; got {self.batch_size!r}")
        steps = self.target_sampling_steps
        if isinstance(steps, bool) or not (isinstance(steps, int) and 1 <= steps <= self.denoiser.num_steps):
            raise ValueError(f"target_sampling_steps must be an integer in 1..denoiser.num_steps "
                             f"({self.denoiser.num_steps}); got {steps!r}")


# ---------------------------------------------------------------------------------------------------------------
# Actions


def action_to_velocity(action: np.ndarray | torch.Tensor, v_pref: float, limit: str = "disc"):
    """Map algorithm actions a in [-1, 1]^2 to world-frame velocities (m/s).

    v = v_pref * a, bounded as the robot is (SimParams.holonomic_limit): disc, clipped radially to |v| <= v_pref
    (the box's corners all map onto the disc's rim); box, each component clipped to +-v_pref (the linear map of the
    diffusion-RL codes). The box [-1, 1]^2 is the algorithm's space (diffusion samplers clip to it); bounding here
    as the env does makes the stored action and the executed velocity agree.

    Args:
        action: (B, 2) actions in [-1, 1].
        v_pref: the robot's maximum speed.
        limit: disc or box.

    Returns:
        (B, 2) velocities, same array type as `action` (numpy float64 for arrays).
    """
    if isinstance(action, torch.Tensor):
        v = v_pref * action
        if limit == "box":
            return v.clamp(-v_pref, v_pref)
        norm = v.norm(dim=-1, keepdim=True)
        return v * torch.clamp(v_pref / norm.clamp_min(1e-12), max=1.0)
    return _bound_velocity(v_pref * np.asarray(action, dtype=np.float64), v_pref, limit)


def _bound_velocity(v: np.ndarray, v_pref: float, limit: str) -> np.ndarray:
    if limit == "box":
        return np.clip(v, -v_pref, v_pref)
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, v_pref / np.maximum(norm, 1e-12))


def velocity_to_action(velocity: np.ndarray, v_pref: float, limit: str = "disc") -> np.ndarray:
    """Inverse of `action_to_velocity`: a = bound(v) / v_pref (float32), for demonstrations."""
    return (_bound_velocity(np.asarray(velocity, dtype=np.float64), v_pref, limit) / v_pref).astype(np.float32)


def action_to_command(action: np.ndarray, params) -> np.ndarray:
    """Algorithm actions a in [-1, 1]^2 -> the env's commands for `params.kinematics` (a SimParams).

    holonomic: the velocity of `action_to_velocity`. unicycle: speed v_pref (a_0 + 1) / 2 in [0, v_pref] (CrowdNav's
    unicycle robot does not reverse) and heading change max_rotation a_1 (rad, applied before the step's move).

    Returns:
        (B, 2) float64.
    """
    if params.kinematics == "holonomic":
        return action_to_velocity(action, params.robot_v_pref, params.holonomic_limit)
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return np.stack([params.robot_v_pref * (a[..., 0] + 1.0) / 2.0, params.max_rotation * a[..., 1]], -1)


def command_to_action(command: np.ndarray, params) -> np.ndarray:
    """Inverse of `action_to_command` (float32, clipped to the box), for the demonstrations of the pre-fill."""
    if params.kinematics == "holonomic":
        return velocity_to_action(command, params.robot_v_pref, params.holonomic_limit)
    c = np.asarray(command, dtype=np.float64)
    a = np.stack([2.0 * c[..., 0] / params.robot_v_pref - 1.0, c[..., 1] / params.max_rotation], -1)
    return np.clip(a, -1.0, 1.0).astype(np.float32)


# ---------------------------------------------------------------------------------------------------------------
# Observations


@dataclass
class ObsTensors:
    """The network inputs of an `Observation`, as torch tensors."""

    robot: torch.Tensor
    """(B, 5) float32."""
    humans: torch.Tensor
    """(B, N, 4) float32."""
    mask: torch.Tensor
    """(B, N) bool."""

    def __getitem__(self, index) -> "ObsTensors":
        return ObsTensors(self.robot[index], self.humans[index], self.mask[index])

    @property
    def batch_size(self) -> int:
        return self.robot.shape[0]


def obs_to_tensors(obs: Observation, device: str | torch.device = "cpu") -> ObsTensors:
    """Convert the network inputs of a batched `Observation` (zero-copy where dtypes already match)."""
    return ObsTensors(
        robot=torch.as_tensor(np.asarray(obs.robot, dtype=np.float32), device=device),
        humans=torch.as_tensor(np.asarray(obs.humans, dtype=np.float32), device=device),
        mask=torch.as_tensor(np.asarray(obs.mask, dtype=bool), device=device),
    )


# ---------------------------------------------------------------------------------------------------------------
# Replay


@dataclass
class Batch:
    """A sampled minibatch as tensors. `mask` fields are pedestrian masks; `not_done` is the bootstrap mask m."""

    obs: ObsTensors
    action: torch.Tensor
    """(B, A) actions in [-1, 1]."""
    reward: torch.Tensor
    """(B,)"""
    next_obs: ObsTensors
    not_done: torch.Tensor
    """(B,) float: 0 where the episode terminated (success or collision), 1 otherwise (timeouts bootstrap)."""
    extra: dict[str, torch.Tensor]
    """Optional columns, by name."""


def transition_columns(num_slots: int, spec: ObsSpec = ObsSpec(),
                       extra: dict[str, tuple[tuple[int, ...], str]] | None = None) -> dict:
    """Column layout of a transition buffer: name -> (per-row shape, numpy dtype name).

    Base columns: s (robot, humans, mask), a, r, s', terminated, truncated, episode_id, step_idx. `extra` adds
    algorithm-specific ones (e.g. DIPO's improved action, QWR's behaviour distribution).
    """
    cols = {
        "robot": ((spec.robot_dim,), "float32"),
        "humans": ((num_slots, spec.human_dim), "float32"),
        "mask": ((num_slots,), "bool"),
        "action": ((spec.action_dim,), "float32"),
        "reward": ((), "float32"),
        "next_robot": ((spec.robot_dim,), "float32"),
        "next_humans": ((num_slots, spec.human_dim), "float32"),
        "next_mask": ((num_slots,), "bool"),
        "terminated": ((), "bool"),
        "truncated": ((), "bool"),
        "episode_id": ((), "int64"),
        "step_idx": ((), "int32"),
    }
    for name, layout in (extra or {}).items():
        if name in cols:
            raise ValueError(f"extra column {name!r} clashes with a base column")
        cols[name] = layout
    return cols


class ReplayBuffer:
    """Ring buffer of named columns with a leading row axis, filled in insertion order.

    Rows keep the order they were added in (modulo wrap-around), so per-episode slices stay recoverable through
    `episode_id` and `step_idx`.
    """

    def __init__(self, capacity: int, columns: dict[str, tuple[tuple[int, ...], str]]):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1; got {capacity}")
        self.capacity = int(capacity)
        self.columns = {k: (tuple(shape), str(dtype)) for k, (shape, dtype) in columns.items()}
        self.data = {k: np.zeros((self.capacity, *shape), dtype=dtype) for k, (shape, dtype) in self.columns.items()}
        self.size = 0
        self.pos = 0
        self.total_added = 0

    def __len__(self) -> int:
        return self.size

    def add(self, **rows: np.ndarray) -> None:
        """Append a batch of rows; every column must be given, each with the same leading length."""
        missing = set(self.columns) - set(rows)
        unknown = set(rows) - set(self.columns)
        if missing or unknown:
            raise KeyError(f"add() needs exactly the columns {sorted(self.columns)}; "
                           f"missing {sorted(missing)}, unknown {sorted(unknown)}")
        n = len(next(iter(rows.values())))
        if n == 0:
            return
        if n > self.capacity:  # only the newest rows survive
            rows = {k: v[-self.capacity:] for k, v in rows.items()}
            n = self.capacity
        idx = (self.pos + np.arange(n)) % self.capacity  # (n,)
        for k, v in rows.items():
            shape, _ = self.columns[k]
            v = np.asarray(v)
            if v.shape != (n, *shape):
                raise ValueError(f"column {k!r}: expected shape {(n, *shape)}, got {v.shape}")
            self.data[k][idx] = v
        self.pos = int((self.pos + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))
        self.total_added += n

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return rng.integers(0, self.size, size=batch_size)

    def get(self, idx: np.ndarray) -> dict[str, np.ndarray]:
        return {k: v[idx] for k, v in self.data.items()}

    def put(self, column: str, idx: np.ndarray, values) -> None:
        """Overwrite rows `idx` of one column (DIPO's improved actions); rows must already be filled."""
        if column not in self.data:
            raise KeyError(f"no replay column {column!r}; columns: {', '.join(self.columns)}")
        idx = np.asarray(idx)
        if idx.size and (idx.min() < 0 or idx.max() >= self.size):
            raise IndexError(f"replay rows must be in 0..{self.size - 1}")
        self.data[column][idx] = np.asarray(values, dtype=self.data[column].dtype)

    def sample(self, batch_size: int, rng: np.random.Generator, device: str | torch.device = "cpu") -> Batch:
        """Uniform minibatch (with replacement) as a `Batch` of tensors."""
        return make_batch(self.get(self.sample_indices(batch_size, rng)), device)

    # Persistence: plain arrays, so the buffer can go to .npz without pickling.
    def state_arrays(self) -> dict[str, np.ndarray]:
        out = {f"col.{k}": v[: self.size] for k, v in self.data.items()}
        out["meta"] = np.array([self.capacity, self.size, self.pos, self.total_added], dtype=np.int64)
        return out

    def load_state_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        capacity, size, pos, total = (int(v) for v in arrays["meta"])
        if capacity != self.capacity:
            raise ValueError(f"replay capacity mismatch: saved {capacity}, configured {self.capacity}")
        saved = {k[4:] for k in arrays if k.startswith("col.")}
        if saved != set(self.columns):
            raise ValueError(f"replay columns mismatch: saved {sorted(saved)}, expected {sorted(self.columns)}")
        for k in self.columns:
            v = arrays[f"col.{k}"]
            if v.shape[1:] != self.data[k].shape[1:]:
                raise ValueError(f"replay column {k!r}: saved rows of shape {v.shape[1:]}, "
                                 f"expected {self.data[k].shape[1:]}")
            self.data[k][:size] = v
        self.size, self.pos, self.total_added = size, pos, total


def make_batch(rows: dict[str, np.ndarray], device: str | torch.device = "cpu") -> Batch:
    """Turn sampled buffer rows into a `Batch`; columns beyond the base ones go to `extra`."""
    t = lambda k: torch.as_tensor(rows[k], device=device)  # noqa: E731
    base = {"robot", "humans", "mask", "action", "reward", "next_robot", "next_humans", "next_mask", "terminated",
            "truncated", "episode_id", "step_idx"}
    return Batch(
        obs=ObsTensors(t("robot"), t("humans"), t("mask")),
        action=t("action"),
        reward=t("reward"),
        next_obs=ObsTensors(t("next_robot"), t("next_humans"), t("next_mask")),
        not_done=1.0 - t("terminated").to(torch.float32),
        extra={k: t(k) for k in rows if k not in base},
    )


# ---------------------------------------------------------------------------------------------------------------
# Targets


def fit_critics(critic, optimiser, s: ObsTensors, a: torch.Tensor, target: torch.Tensor,
                grad_clip: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:
    """One optimiser step of twin critics onto fixed targets y (B,): mean (Q_1 - y)^2 + mean (Q_2 - y)^2, with an
    optional global grad-norm clip. The learners build y themselves (their Eq. 2); this is the regression.

    Returns:
        (loss, Q_1(s, a) (B,)), both detached.
    """
    q1, q2 = critic(s.robot, s.humans, s.mask, a)
    loss = torch.nn.functional.mse_loss(q1, target) + torch.nn.functional.mse_loss(q2, target)
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(critic.parameters(), grad_clip)
    optimiser.step()
    return loss.detach(), q1.detach()


def regress_critics(critic, critic_targ, optimiser, batch: Batch, returns: torch.Tensor) -> float:
    """One step of both critics onto Monte Carlo returns of demonstrations, targets synced (critic warm start).

    The imitation phase CrowdNav runs on its 2000 ORCA episodes before RL, applied to the critics: it gives
    the bootstrap values that already know how far the goal is, instead of ~0 everywhere.
    """
    loss, _ = fit_critics(critic, optimiser, batch.obs, batch.action, returns)
    critic_targ.load_state_dict(critic.state_dict())
    return float(loss)


# ---------------------------------------------------------------------------------------------------------------
# Acting: one path per policy family, taken by the learners' `act` (collection, validation) and by
# `colson.policy` (evaluation, deployment); QVPO's best-of-N is `colson.algos.qvpo.best_of_n`.


def act_diffusion(actor, obs: ObsTensors, generator: torch.Generator, *, noise: torch.Tensor | None = None,
                  guidance=None, noise_scale: float = 1.0, exploration_std: float = 0.0, sampler=None,
                  row_exact: bool = False) -> torch.Tensor:
    """(B, A) actions in [-1, 1] of a `DiffusionActor`: its full chain (`DiffusionActor.sample`; guidance,
    noise_scale, sampler and row_exact as there), plus N(0, exploration_std^2) noise clipped to the box when
    exploring."""
    kwargs = {} if sampler is None else {"sampler": sampler}
    # Guided sampling differentiates through the chain, which inference tensors cannot do.
    with torch.no_grad() if guidance else torch.inference_mode():
        a = actor.sample(obs.robot, obs.humans, obs.mask, generator=generator, noise=noise, guidance=guidance,
                         noise_scale=noise_scale, row_exact=row_exact, **kwargs)
        if exploration_std > 0:
            a = (a + exploration_std * torch.randn(a.shape, generator=generator)).clamp_(-1.0, 1.0)
    return a.detach()


def act_gaussian(actor, obs: ObsTensors, *, deterministic: bool = True, generator: torch.Generator | None = None,
                 row_exact: bool = False) -> np.ndarray:
    """(B, A) float32 actions in [-1, 1] of a `GaussianActor`: its mean clipped to the box when `deterministic`
    (a no-op for a tanh mean; row by row with `row_exact`, `colson.nets.compiled`), else a clipped draw."""
    if deterministic and row_exact:
        from colson.nets.compiled import gaussian_mean_rows

        mean = gaussian_mean_rows(actor, obs.robot.numpy(), obs.humans.numpy(), obs.mask.numpy())
        return np.clip(mean, -1, 1).astype(np.float32, copy=False)
    with torch.inference_mode():
        mean = actor.mean(obs.robot, obs.humans, obs.mask)
        a = mean.clamp(-1.0, 1.0) if deterministic else actor.sample(mean, generator)
    return a.numpy().astype(np.float32, copy=False)


class LearnerBase:
    """Plumbing shared by the learners of the training loop (`colson.training`); the math stays in each file.

    Defaults: no extra replay columns, nothing annealed (alpha NaN in the logs), the online actor validated and
    shipped, and a checkpoint state made of the modules and optimisers named in STATE plus the torch generator
    and the update count.
    """

    STATE: tuple[str, ...] = ()
    """Attribute names of the modules and optimisers saved in checkpoints."""
    alpha = float("nan")
    """QSM's alpha; learners without one log NaN."""
    OFFLINE = False
    """True for learners that learn from the pre-filled demonstrations only (BC): the loop stores none of the
    transitions they play."""

    def _setup(self, cfg: LearnerConfig, obs_spec: "ObsSpec", seed: int, device: str) -> tuple[int, int, int]:
        """Shared config, spec, device, discount, sampling generator and update count; seeds torch's global RNG
        for the networks the learner builds next. Returns the (robot, human, action) feature sizes."""
        self.cfg = cfg
        self.spec = obs_spec
        self.device = torch.device(device)
        self.discount = obs_spec.discount
        self.generator = torch.Generator().manual_seed(seed + 1)
        self.num_updates = 0
        torch.manual_seed(seed)  # network initialisation
        return obs_spec.robot_dim, obs_spec.human_dim, obs_spec.action_dim

    @property
    def eval_actor(self):
        """The weights to validate and ship."""
        return self.actor

    eval_critic = None
    """Critics shipped beside the actor, for policies that act by Q (QVPO's best-of-N); None ships none."""

    @property
    def replay_columns(self) -> dict[str, tuple[tuple[int, ...], str]]:
        """Extra replay columns (name -> (per-row shape, dtype)) beyond `transition_columns`' base ones."""
        return {}

    def replay_rows(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """Values of the extra columns for transitions stored with actions `action` (B, A)."""
        return {}

    def set_progress(self, episodes: int) -> None:
        """Called with the number of finished training episodes before each round of updates."""

    def state_dict(self) -> dict:
        """Plain tensors and values (see colson.checkpoint)."""
        return {**{n: getattr(self, n).state_dict() for n in self.STATE}, "generator": self.generator.get_state(),
                "num_updates": int(self.num_updates)}

    def load_state_dict(self, state: dict) -> None:
        # Optimisers keep the given moment tensors rather than copying them: copies, so that two learners loaded
        # from one state never alias.
        for n in self.STATE:
            obj = getattr(self, n)
            obj.load_state_dict(copy.deepcopy(state[n]) if isinstance(obj, torch.optim.Optimizer) else state[n])
        self.generator.set_state(state["generator"])
        self.num_updates = int(state["num_updates"])


class GaussianLearner(LearnerBase):
    """`LearnerBase` of the learners whose `actor` is a `colson.nets.gaussian.GaussianActor` (AWAC, AWR, BC):
    their shared way of acting."""

    def act(self, obs: ObsTensors, deterministic: bool = False, guidance=None,
            generator: torch.Generator | None = None, noise: torch.Tensor | None = None,
            averaged: bool = False) -> np.ndarray:
        """The mean clipped to the box when `deterministic` (a no-op for a tanh mean), else a clipped draw;
        (B, A) float32 in [-1, 1]. `noise` and `averaged` are accepted for the loop's sake."""
        if guidance:
            raise ValueError(f"guidance applies to diffusion policies only, not to {type(self).__name__}'s Gaussian "
                             f"policy")
        return act_gaussian(self.actor, obs, deterministic=deterministic,
                            generator=self.generator if generator is None else generator)

    def actor_warm_start(self, s: ObsTensors, a: torch.Tensor) -> dict[str, float]:
        """One maximum-likelihood step on demonstrations (behaviour cloning), with the learner's `actor_opt`."""
        loss = -self.actor.log_prob(self.actor.mean(s.robot, s.humans, s.mask), a).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return {"score_loss": float(loss.detach())}


@torch.no_grad()
def polyak(target: torch.nn.Module, online: torch.nn.Module, tau: float) -> None:
    """theta' <- (1 - tau) theta' + tau theta, in place."""
    t_params = list(target.parameters())
    o_params = list(online.parameters())
    torch._foreach_mul_(t_params, 1.0 - tau)
    torch._foreach_add_(t_params, o_params, alpha=tau)


def returns_to_go(reward: np.ndarray, episode_id: np.ndarray, step_idx: np.ndarray, discount: float) -> np.ndarray:
    """Discounted return-to-go of every row, within its episode: G_t = r_t + discount * G_{t+1}.

    Rows may be interleaved across episodes (B environments write in turn); `episode_id` and `step_idx` order
    them. An episode cut short (a timeout) is treated as ending there.
    """
    order = np.lexsort((step_idx, episode_id))  # by episode, then step
    out = np.empty(len(reward), np.float64)
    g = 0.0
    for j in range(len(order) - 1, -1, -1):
        i = order[j]
        if j == len(order) - 1 or episode_id[order[j + 1]] != episode_id[i]:
            g = 0.0
        g = float(reward[i]) + discount * g
        out[i] = g
    return out
