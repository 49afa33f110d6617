"""Trained policies: load a checkpoint, act on observations, diffusion policies optionally with guidance.

`load_policy("qsm-a")` (or "qsm", "qsm-a-unicycle") loads a shipped policy from `src/colson/pretrained/`;
any other argument is a path to a `.safetensors` checkpoint (an actor file such as a run's best.safetensors, or
a full training checkpoint such as last.safetensors). The family of the learner that trained it
(`colson.algos.REGISTRY`) decides the class: `DiffusionPolicy` ("diffusion": qsm, qsm-a, dipo), `BestOfNPolicy`
("best-of-n", qvpo: a diffusion policy that acts by its critics) or `GaussianPolicy` ("gaussian": awac, awr, bc,
qvwr, cawr).

`act` takes a `colson.sim.state.Observation`, or the Gymnasium observation of colson.envs (the single env's
dict, returning (2,), or the vector env's batched dict, returning (B, 2)), and returns the env's commands for the
kinematics the policy was trained with (`algos.common.action_to_command`): world-frame velocities (m/s) for a
holonomic robot, (speed m/s, heading change rad) for a unicycle one.

Guidance terms are (cost_fn, weight) pairs; cost_fn(x0_hat, k) gets x0_hat (B, 2) in action units, so the
velocity it stands for is `policy.v_pref * x0_hat` (m/s), and returns a (B,) cost that the sampler lowers.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from colson import checkpoint as ckpt
from colson.algos import learner_spec
from colson.algos.common import act_diffusion, act_gaussian, action_to_command, obs_to_tensors
from colson.algos.qvpo import best_of_n
from colson.config import TrainConfig, from_dict
from colson.nets.critic import TwinCritic
from colson.nets.denoiser import DiffusionActor
from colson.nets.gaussian import GaussianActor
from colson.nets.schedule import GuidanceTerm, row_noise, sample
from colson.pretrained import PRETRAINED_DIR, SHIPPED
from colson.sim.state import HUMAN_DIM, KINEMATICS, MAX_COORD, ROBOT_DIM, Observation, check_array, heading_feature

ROBOT_STATE_FIELDS = ("px", "py", "vx", "vy", "gx", "gy", "theta")
"""The entries of `world_observation`'s robot_state, as its messages name them."""


class _TrainedPolicy:
    """What every trained policy shares: its actor and training config, thread pinning, and `act_one` over a
    batched `act(obs)`.

    num_threads: torch intra-op threads re-applied before each `act` (None leaves them alone). The default 1
    matters on small machines: numba's parallel simulator kernels reset the shared OpenMP count to the core
    count, and two threads made one-robot sampling about 25x slower on the 2-core machine.
    """

    def __init__(self, actor: torch.nn.Module, config: TrainConfig, name: str, num_threads: int | None = 1):
        self.actor = actor.eval().requires_grad_(False)
        self.config = config
        self.name = name
        self.v_pref = float(config.sim.robot_v_pref)
        self.dt = float(config.sim.dt)
        self.num_threads = num_threads

    def _inputs(self, obs: Observation):
        """Network inputs of `obs` (refused unless finite and in bounds: `check_observation`), with torch's thread
        count pinned first."""
        check_observation(obs)
        if self.num_threads is not None and torch.get_num_threads() != self.num_threads:
            torch.set_num_threads(self.num_threads)
        return obs_to_tensors(obs)

    def act_one(self, robot_state, human_states, rng: np.random.Generator | None = None) -> tuple[float, float]:
        """One action outside the simulator, from world-frame quantities (see `world_observation`).

        Args:
            robot_state, human_states: see `world_observation`.
            rng: draws the chain's noise, as `colson eval` does for each case: a case's generator is
                `np.random.default_rng([eval_seed, case])` (eval_seed is `--seed`, 0 by default), and each step
                draws its (T + 1, chains, 2) normals from it in turn. Passing a fresh generator of that seed
                and calling once per step replays the evaluation's actions bit for bit. None draws from this
                policy's own stream (`reseed`). Deterministic policies ignore it.

        Returns:
            (vx, vy) in m/s; (speed m/s, heading change rad) for a unicycle policy.
        """
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator or None; got {type(rng).__name__}")
        obs = world_observation(robot_state, human_states, kinematics=self.config.sim.kinematics)
        noise = None
        if rng is not None and isinstance(self, DiffusionPolicy):
            noise = row_noise([rng], self.actor.schedule.num_steps, self.actor.action_dim,
                              getattr(self, "samples", 1))
        v = self.act(obs, noise=noise)[0]
        return float(v[0]), float(v[1])


def _finite_action(v: np.ndarray, name: str) -> np.ndarray:
    """The (B, 2) velocities, or a RuntimeError where a row is not finite (it must never reach a robot)."""
    ok = np.isfinite(v).all(axis=-1)
    if not ok.all():
        row = int(np.argmin(ok))
        raise RuntimeError(f"non-finite action {v[row].tolist()} from policy {name} (row {row}) for finite inputs; "
                           f"its network weights may hold NaN or inf")
    return v


def _as_observation(obs) -> tuple[Observation, bool]:
    """`obs` as an `Observation`, and whether it was one unbatched Gymnasium observation (then `act` returns (2,)).

    A Gymnasium observation of colson.envs (a dict of robot, humans and mask, with or without the vector env's
    batch axis) goes through `colson.envs.observation_from_gym`, without its info: robot_pos is zeros and there
    is no wall point or target, which acting needs none of. To guide, pass `observation_from_gym(obs, info)`.
    """
    if isinstance(obs, Mapping):
        from colson.envs import observation_from_gym  # gymnasium is loaded only for its observations

        return observation_from_gym(obs), np.ndim(obs["robot"]) == 1
    return obs, False


def check_observation(obs: Observation, name: str = "obs") -> None:
    """Refuse, with a ValueError naming the field, an observation a policy must not act on: real numbers of the
    simulator's shapes, finite, positions within MAX_COORD (features, which are differences, within twice it).
    Only the real pedestrians (mask True) are checked; wall_point and target_prev_pos rows may be all NaN (none).
    """
    if not isinstance(obs, Observation):
        raise TypeError(f"{name} must be a colson.sim.state.Observation; got {type(obs).__name__}")
    robot = check_array(f"{name}.robot", obs.robot, (None, ROBOT_DIM), 2 * MAX_COORD)
    b = robot.shape[0]
    mask = np.asarray(obs.mask)
    if mask.dtype != np.bool_ and not (mask.dtype.kind in "iu" and np.isin(mask, (0, 1)).all()):
        raise ValueError(f"{name}.mask must be booleans (True for a real pedestrian); got dtype {mask.dtype}")
    if mask.ndim != 2 or mask.shape[0] != b:
        raise ValueError(f"{name}.mask must have shape ({b}, N); got {mask.shape}")
    check_array(f"{name}.humans", obs.humans, (b, mask.shape[1], HUMAN_DIM), 2 * MAX_COORD, mask=mask)
    check_array(f"{name}.robot_pos", obs.robot_pos, (b, 2))
    check_array(f"{name}.wall_point", obs.wall_point, (b, 2), nan_rows=True)
    check_array(f"{name}.target_prev_pos", obs.target_prev_pos, (b, 2), nan_rows=True)


def world_observation(robot_state, human_states, wall_point=(np.nan, np.nan),
                      target_prev=(np.nan, np.nan), kinematics: str = "holonomic") -> Observation:
    """One-row observation from world-frame quantities, in the simulator's feature layout.

    Every quantity must be a finite real number of magnitude at most MAX_COORD (1e4 m, m/s or rad); anything
    else (NaN, inf, 1e30, booleans, complex numbers, a wrong shape) is refused with a ValueError naming the
    argument, so that no NaN action can come out of it.

    Args:
        robot_state: (px, py, vx, vy, gx, gy, theta): position, velocity, goal (m, m/s) and heading (rad).
        human_states: (N, 4) rows (px, py, vx, vy) of the pedestrians, world frame; N may be 0.
        wall_point: (2,) nearest wall point for wall guidance; NaN for none.
        target_prev: (2,) companion target one step ago, for companion guidance; NaN for none.
        kinematics: the robot's, as the policy was trained (`policy.config.sim.kinematics`): a unicycle robot's
            heading enters relative to its goal's direction (`colson.sim.state.heading_feature`).

    Returns:
        `Observation` with B = 1.
    """
    state = np.asarray(robot_state)
    if state.shape != (len(ROBOT_STATE_FIELDS),):
        raise ValueError(f"robot_state must be the {len(ROBOT_STATE_FIELDS)} numbers "
                         f"({', '.join(ROBOT_STATE_FIELDS)}); got shape {state.shape}")
    try:
        state = check_array("robot_state", state)
    except ValueError:
        if state.dtype.kind in "iuf":  # name the entry: "robot_state[4] (gx) must be finite; got inf"
            for i, entry in enumerate(ROBOT_STATE_FIELDS):
                check_array(f"robot_state[{i}] ({entry})", state[i])
        raise
    hs = np.asarray(human_states)
    if hs.size == 0 and hs.dtype.kind in "iuf":
        hs = np.zeros((0, 4))
    if not ((hs.ndim == 2 and hs.shape[1] == 4) or (hs.ndim == 1 and hs.size % 4 == 0)):
        raise ValueError(f"human_states must have shape (N, 4), rows (px, py, vx, vy); got {hs.shape}")
    hs = check_array("human_states", hs.reshape(-1, 4))  # (N, 4)
    wall_point = check_array("wall_point", np.reshape(wall_point, -1), (2,), nan_rows=True)
    target_prev = check_array("target_prev", np.reshape(target_prev, -1), (2,), nan_rows=True)
    if kinematics not in KINEMATICS:
        raise ValueError(f"kinematics must be one of {', '.join(KINEMATICS)}; got {kinematics!r}")
    px, py, vx, vy, gx, gy, theta = (float(v) for v in state)
    heading = float(heading_feature(theta, gx - px, gy - py, kinematics))
    robot = np.array([[gx - px, gy - py, vx, vy, heading]], dtype=np.float32)  # (1, 5)
    humans = (hs - np.array([px, py, vx, vy]))[None].astype(np.float32)  # (1, N, 4)
    return Observation(robot=robot, humans=humans, mask=np.ones(humans.shape[:2], bool),
                       robot_pos=np.array([[px, py]]), wall_point=wall_point.reshape(1, 2),
                       target_prev_pos=target_prev.reshape(1, 2))


def _load_actor(path: Path) -> tuple[DiffusionActor | GaussianActor, TrainConfig, dict]:
    """The actor, of its learner's kind, the training config and the weights of a checkpoint (a policy file or
    a full training checkpoint)."""
    state, meta, _ = ckpt.load(path)
    if "config" not in meta:
        raise ckpt.CheckpointError(f"{path} has no training config in its sidecar")
    cfg = from_dict(meta["config"], TrainConfig)
    actor_state = state.get("actor") if "actor" in state else state.get("algo", {}).get("actor")
    if actor_state is None:
        raise ckpt.CheckpointError(f"{path} holds no actor weights")
    if learner_spec(cfg.algo).family == "gaussian":
        actor = GaussianActor(cfg.params.actor, cfg.learner.gnn, ROBOT_DIM, HUMAN_DIM, 2)
    else:
        actor = DiffusionActor(cfg.learner.denoiser, cfg.learner.gnn, ROBOT_DIM, HUMAN_DIM, 2)
    ckpt.load_module(actor, actor_state, "actor", path)
    return actor, cfg, state


def _load_critic(path: Path, cfg: TrainConfig, state: dict) -> TwinCritic:
    """The critics a policy that acts by Q (QVPO) ships beside its actor."""
    critic_state = state.get("critic") if "critic" in state else state.get("algo", {}).get("critic")
    if critic_state is None:
        raise ckpt.CheckpointError(f"{path} holds no critic weights, which a {cfg.algo} policy acts by")
    critic = TwinCritic(cfg.learner.critic, cfg.learner.gnn, ROBOT_DIM, HUMAN_DIM, 2)
    ckpt.load_module(critic, critic_state, "critic", path)
    return critic


class DiffusionPolicy(_TrainedPolicy):
    """A trained actor with its own sampling generator.

    Args:
        actor: the diffusion actor (weights loaded).
        config: the training configuration it came from (sim parameters give v_pref and dt).
        seed: seeds the chain's noise; the same seed and observations give the same actions.
        name: label for reports.
        noise_scale: scale of the chain's per-step noise (1 = the trained DDPM sampler).
        num_threads: see `_TrainedPolicy`.
    """

    def __init__(self, actor: DiffusionActor, config: TrainConfig, seed: int = 0, name: str = "diffusion",
                 noise_scale: float = 1.0, num_threads: int | None = 1):
        super().__init__(actor, config, name, num_threads)
        self.noise_scale = float(noise_scale)
        self.exploration_std = float(config.learner.exploration_std)
        self.generator = torch.Generator()
        self.reseed(seed)

    def reseed(self, seed: int) -> None:
        """Restart the sampling noise stream."""
        self.generator.manual_seed(int(seed))

    @classmethod
    def from_checkpoint(cls, path: str | Path, seed: int = 0, name: str | None = None) -> "DiffusionPolicy":
        path = Path(path)
        actor, cfg, _ = _load_actor(path)
        if not isinstance(actor, DiffusionActor):
            raise ckpt.CheckpointError(f"{path} holds a Gaussian policy ({cfg.algo}); load it with load_policy")
        return cls._from_parts(actor, cfg, seed, name or path.stem)

    @classmethod
    def _from_parts(cls, actor: DiffusionActor, cfg: TrainConfig, seed: int, name: str) -> "DiffusionPolicy":
        # Each learner is evaluated as it validates: DIPO with the posterior-mean chain, QSM with DDPM noise.
        noise_scale = getattr(cfg.params, "eval_noise_scale", 1.0)
        return cls(actor, cfg, seed=seed, name=name, noise_scale=noise_scale)

    def act(self, obs: Observation | Mapping, guidance: Sequence[GuidanceTerm] | None = None,
            deterministic: bool = True, noise: torch.Tensor | None = None, sampler=sample,
            row_exact: bool = True) -> np.ndarray:
        """Velocities for a batch of observations with the full T-step chain.

        Args:
            obs: batched observation (any number of pedestrian slots; masked slots are ignored), or a Gymnasium
                observation of colson.envs: the single env's dict, or the vector env's batched one.
            guidance: optional (cost_fn, weight) terms (see the module docstring).
            deterministic: True leaves out the training-time exploration noise; the chain's own noise is drawn
                from this policy's generator (see `reseed`).
            noise: optional injected chain noise (T + 1, B, 2) for fully deterministic sampling.
            sampler: the reverse chain (see `DiffusionActor.sample`).
            row_exact: each row computed on its own (`colson.nets.compiled`), so that its action does not
                depend on the rows beside it; False runs torch's batched products (the oracle).

        Returns:
            (B, 2) float64 world-frame velocities in m/s, |v| <= v_pref; (2,) for a single env's dict.
        """
        obs, single = _as_observation(obs)
        a = act_diffusion(self.actor, self._inputs(obs), self.generator, noise=noise, guidance=guidance,
                          noise_scale=self.noise_scale, sampler=sampler, row_exact=row_exact,
                          exploration_std=0.0 if deterministic else self.exploration_std)
        v = _finite_action(action_to_command(a.numpy(), self.config.sim), self.name)
        return v[0] if single else v


class GaussianPolicy(_TrainedPolicy):
    """A trained Gaussian actor (AWAC, AWR, BC, QVWR, CAWR): acts with its mean, clipped to the action box as in
    validation, deterministically; no guidance."""

    def __init__(self, actor: GaussianActor, config: TrainConfig, name: str = "gaussian", num_threads: int | None = 1):
        super().__init__(actor, config, name, num_threads)

    def reseed(self, seed: int) -> None:
        """Nothing is drawn at evaluation."""

    def act(self, obs: Observation | Mapping, guidance=None, deterministic: bool = True, noise=None, sampler=None,
            row_exact: bool = True) -> np.ndarray:
        """(B, 2) float64 world-frame velocities (m/s), |v| <= v_pref, from the mean action ((2,) for a single
        env's dict; obs and row_exact: see `DiffusionPolicy.act`)."""
        if guidance:
            raise ValueError(f"guidance applies to diffusion policies only; {self.name} is a Gaussian policy "
                             f"({self.config.algo})")
        obs, single = _as_observation(obs)
        a = act_gaussian(self.actor, self._inputs(obs), deterministic=True, row_exact=row_exact)
        v = _finite_action(action_to_command(a, self.config.sim), self.name)
        return v[0] if single else v


class BestOfNPolicy(DiffusionPolicy):
    """QVPO's trained policy: `samples` full chains per state, the one its critics rate highest executed.

    Noise injected through `act(noise=...)` is (T + 1, B samples, 2), state-major (row b samples + j is state
    b's j-th chain), which `colson.guidance.rollout.row_noise(..., samples=)` draws per case. No guidance.
    """

    def __init__(self, actor: DiffusionActor, critic: TwinCritic, config: TrainConfig, seed: int = 0,
                 name: str = "qvpo", num_threads: int | None = 1):
        super().__init__(actor, config, seed=seed, name=name, num_threads=num_threads)
        self.critic = critic.eval().requires_grad_(False)
        self.samples = int(config.params.eval_samples)

    def act(self, obs: Observation | Mapping, guidance: Sequence[GuidanceTerm] | None = None,
            deterministic: bool = True, noise: torch.Tensor | None = None, sampler=None,
            row_exact: bool = True) -> np.ndarray:
        """(B, 2) float64 world-frame velocities (m/s), |v| <= v_pref: the best of `samples` chains by min Q
        (ties to the first chain; (2,) for a single env's dict; obs and row_exact: see `DiffusionPolicy.act`)."""
        if guidance:
            raise ValueError(f"guidance is not available for {self.name} ({self.config.algo}), whose action is the "
                             f"best of several chains by Q")
        obs, single = _as_observation(obs)
        with torch.inference_mode():
            best = best_of_n(self.actor, self.critic, self._inputs(obs), self.samples, generator=self.generator,
                             noise=noise, noise_scale=self.noise_scale, row_exact=row_exact).numpy()
        v = _finite_action(action_to_command(best, self.config.sim), self.name)
        return v[0] if single else v


def policy_from_checkpoint(path: str | Path, seed: int = 0, name: str | None = None):
    """`GaussianPolicy`, `BestOfNPolicy` or `DiffusionPolicy`, as the checkpoint's training config says."""
    path = Path(path)
    actor, cfg, state = _load_actor(path)
    family = learner_spec(cfg.algo).family
    if family == "gaussian":
        return GaussianPolicy(actor, cfg, name=name or path.stem)
    if family == "best-of-n":
        return BestOfNPolicy(actor, _load_critic(path, cfg, state), cfg, seed=seed, name=name or path.stem)
    return DiffusionPolicy._from_parts(actor, cfg, seed, name or path.stem)


def available_policies() -> list[str]:
    """Shipped names whose files are present."""
    return [n for n, f in SHIPPED.items() if (PRETRAINED_DIR / f).is_file()]


def load_policy(name_or_path: str | Path, seed: int = 0) -> DiffusionPolicy | GaussianPolicy:
    """Load a shipped policy by name (qsm-a, qsm-a-crowd, qsm, qsm-a-unicycle: `SHIPPED`) or any checkpoint by path.

    Raises:
        FileNotFoundError: an unknown name or a missing file, listing the names that are available.
    """
    key = str(name_or_path)
    if key in SHIPPED:
        path = PRETRAINED_DIR / SHIPPED[key]
        if not path.is_file():
            have = ", ".join(available_policies()) or "none yet"
            raise FileNotFoundError(f"shipped policy {key!r} is not installed ({path} missing); available: {have}. "
                                    f"Train one with `colson train --algo {key}` and pass its best.safetensors path.")
        return policy_from_checkpoint(path, seed=seed, name=key)
    path = Path(key)
    if path.suffix != ".safetensors" or not path.is_file():
        have = ", ".join(available_policies()) or "none installed yet"
        raise FileNotFoundError(f"no policy {key!r}: give a shipped name ({', '.join(SHIPPED)}; installed: {have}) "
                                f"or the path of a .safetensors checkpoint")
    return policy_from_checkpoint(path, seed=seed)
