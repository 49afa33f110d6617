"""The collect-then-update training loop (COLSON Algorithm 1 over a batched environment).

    pre-fill: run the ORCA robot until `prefill_episodes` episodes have finished, storing every transition
              -> warm starts -> `random_episodes` episodes of uniform random actions, stored (default none)
    loop:     act on all B envs with the diffusion policy (+ exploration noise) -> env.step -> store transitions
              -> for every finished episode, `updates_per_episode` learner steps on uniform minibatches
              -> alpha <- alpha(episodes) -> log / validate / checkpoint at their episode intervals

The learner (`make_learner`: the class that `colson.algos.REGISTRY[cfg.algo]` names, e.g. `colson.algos.qsm.QSM`
or `colson.algos.dipo.DIPO`) supplies the loop interface (`colson.algos.common.LearnerBase`): act,
train_step(replay, rng), set_progress(episodes), its extra replay columns, the warm-start steps and its state.
An OFFLINE learner (BC) plays the online episodes without storing them: it learns from the pre-fill only, and its
episodes are its learning curve.

s' of an ended row is taken from info["final_obs"] (the env resets ended rows within the same step); m = 0 on
success and collision, timeouts bootstrap (unless `bootstrap_timeouts` is off: then they are stored as terminal).

Exact resume: a checkpoint holds the learner (networks, optimiser moments, torch generator, alpha), the
minibatch generator, the loop counters, the replay buffer and the environment (its `CrowdState` arrays and case
counter; the simulator has no other hidden state). Resuming from any checkpoint, periodic or written on
SIGINT/SIGTERM, continues the exact trajectory of the uninterrupted run given the same thread count, and so does
resuming after a kill at any moment: checkpoint sets are committed atomically (`colson.checkpoint`), each start
finishes or drops an interrupted one and removes orphan temp files, the logs are cut back to the checkpoint, and
a run killed before its first checkpoint starts over. A resume refuses a config.yaml that differs from the
checkpoint's recorded config in anything but a raised `num_episodes`.
Validation uses its own environment and generator, so it never perturbs training.

Signals: SIGINT or SIGTERM during the loop finishes the env step, writes last.safetensors and stops; `train` then
returns that path, or with `raise_on_signal` raises `TrainingInterrupted` (the CLI exits 128 + the signal: 130, 143).

TensorBoard (out_dir/tb): the scalars under train/ and val/ (val_crowd/ for each crowd of `TrainConfig.crowds`,
also in val_parts.csv), and once at the start of a run the resolved config as text ("config") and as hparams
(dotted keys, e.g. learner.actor_lr), so runs compare in the HParams tab.

Model selection uses only the val split (cases 0..val_episodes-1 of colson.sim.state's val range, disjoint from
the test cases): `best.safetensors` is the actor with the highest val success rate (ties: fewer collisions,
then shorter time). The test split is never touched here.
"""

from __future__ import annotations

import csv
import io
import math
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import torch

from colson import checkpoint as ckpt
from colson.algos import learner_spec
from colson.algos.common import (LearnerBase, ObsSpec, ReplayBuffer, action_to_command, command_to_action,
                                 make_batch, obs_to_tensors, returns_to_go, transition_columns)
from colson.config import ConfigError, TrainConfig, from_dict, from_yaml, to_dict, to_yaml
from colson.io import atomic_write_text, folder_lock, remove_temp_files
from colson.sim.env import BatchedCrowdEnv, MixedCrowdEnv, pad_humans
from colson.sim.state import CrowdState, Observation, Outcome


CSV_FIELDS = ("episodes", "env_steps", "updates", "wall_s", "episodes_per_s", "alpha", "success_rate",
              "collision_rate", "timeout_rate", "episode_steps", "critic_loss", "score_loss", "q1", "target_q",
              "grad_q_norm")
VAL_FIELDS = ("episodes", "updates", "val_success", "val_collision", "val_timeout", "val_time", "best")
VAL_PART_FIELDS = ("episodes", "crowd", "success", "collision", "timeout", "time")
"""val_parts.csv, a row per crowd and validation of a run among varied crowds (`TrainConfig.crowds`)."""


@dataclass
class LoopState:
    """Counters and running statistics of the loop; everything here is saved in checkpoints."""

    episodes: int = 0
    env_steps: int = 0
    updates: int = 0
    update_credit: float = 0.0
    next_episode_id: int = 0
    wall_s: float = 0.0
    next_log: int = 0
    next_val: int = 0
    next_ckpt: int = 0
    best_key: list = field(default_factory=lambda: [-1.0, 0.0, 0.0])
    best_episodes: int = -1


def pin_torch_threads(n: int) -> None:
    """Re-apply torch's intra-op thread count.

    numba's first parallel kernel launch (the simulator's pedestrian step) resets the shared OpenMP thread count,
    and two intra-op threads on the 2-core machine made elementwise ops up to 60x slower next to TensorBoard's
    writer thread (measured), so the loop re-checks this after env steps.
    """
    if torch.get_num_threads() != n:
        torch.set_num_threads(n)


def load_run_config(run_dir: str | Path) -> TrainConfig:
    """The configuration a run folder was started with (run_dir/config.yaml)."""
    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: {run_dir} is not a colson training run folder")
    return from_yaml(path, TrainConfig)


def extend_run(run_dir: str | Path, episodes: int) -> TrainConfig:
    """Raise a run's episode budget so that `train(..., resume=True)` continues past its old end.

    Only `num_episodes` changes: QSM-A's annealing horizon stays, so alpha holds at its target for the new
    episodes. When the old budget is a multiple of the checkpoint and validation intervals, the extended run equals
    one started with the larger budget: checkpoints, validations and model selection fall on the same episodes.
    """
    cfg = load_run_config(run_dir)
    if episodes < cfg.num_episodes:
        raise ValueError(f"episodes must be at least the run's num_episodes ({cfg.num_episodes}); got {episodes}")
    if episodes == cfg.num_episodes:
        return cfg
    cfg = replace(cfg, num_episodes=episodes)
    atomic_write_text(Path(run_dir) / "config.yaml", to_yaml(cfg))
    return cfg


# ---------------------------------------------------------------------------------------------------------------
# Environment snapshot (plain arrays, for exact resume)


TrainingEnv = BatchedCrowdEnv | MixedCrowdEnv


def make_env(cfg: TrainConfig, split: str = "train", rows: int | None = None) -> TrainingEnv:
    """The run's environments: cfg.num_envs rows of cfg.sim, or of its crowds (`TrainConfig.crowds`); with
    `rows`, that many per crowd, from the split's first case (validation)."""
    if not cfg.crowds:
        return BatchedCrowdEnv(cfg.sim, rows or cfg.num_envs, seed=cfg.seed if rows is None else 0, split=split)
    counts = [rows] * len(cfg.crowds) if rows else [c.envs for c in cfg.crowds]
    return MixedCrowdEnv(cfg.crowd_params, counts, seed=cfg.seed if rows is None else 0, split=split)


def env_state(env: TrainingEnv, episode_ids: np.ndarray) -> dict[str, torch.Tensor]:
    """The environments' state as plain arrays (a mixed batch's parts under `partK.`), for exact resume."""
    out = {"episode_ids": torch.from_numpy(episode_ids.copy())}
    parts = env.envs if isinstance(env, MixedCrowdEnv) else [env]
    for k, part in enumerate(parts):
        prefix = f"part{k}." if isinstance(env, MixedCrowdEnv) else ""
        out.update({f"{prefix}crowd.{f.name}": torch.from_numpy(np.ascontiguousarray(getattr(part.state, f.name)))
                    for f in fields(CrowdState)})
        out[f"{prefix}episode_return"] = torch.from_numpy(part.episode_return.copy())
        out[f"{prefix}episode_steps"] = torch.from_numpy(part.episode_steps.copy())
        out[f"{prefix}next_case"] = torch.tensor(part._next, dtype=torch.int64)  # the env's case counter
    return out


def restore_env(env: TrainingEnv, saved: dict[str, torch.Tensor]) -> tuple[Observation, np.ndarray]:
    parts = env.envs if isinstance(env, MixedCrowdEnv) else [env]
    for k, part in enumerate(parts):
        prefix = f"part{k}." if isinstance(env, MixedCrowdEnv) else ""
        arrays = {f.name: saved[f"{prefix}crowd.{f.name}"].numpy().copy() for f in fields(CrowdState)
                  if f"{prefix}crowd.{f.name}" in saved}
        if "human_speed" not in arrays:  # checkpoints from before per-pedestrian speeds: everyone walked at v_pref
            arrays["human_speed"] = np.full(arrays["human_pos"].shape[:2], part.params.human_v_pref)
        part.state = CrowdState(**arrays)
        part.episode_return = saved[f"{prefix}episode_return"].numpy().copy()
        part.episode_steps = saved[f"{prefix}episode_steps"].numpy().copy()
        part._next = int(saved[f"{prefix}next_case"])
    obs = [part.crowd.observe(part.state) for part in parts]
    obs = env.join(obs) if isinstance(env, MixedCrowdEnv) else obs[0]
    return obs, saved["episode_ids"].numpy().copy()


# ---------------------------------------------------------------------------------------------------------------
# Validation


@torch.inference_mode()
def validate(algo: LearnerBase, cfg: TrainConfig) -> dict:
    """One episode on each of the first `val_episodes` val cases (of each crowd, `TrainConfig.crowds`) with the
    full chain, no exploration noise; rates over all of them."""
    env = make_env(cfg, "val", rows=cfg.val_episodes)
    n = env.num_envs
    gen = torch.Generator().manual_seed(10_007 * (cfg.seed + 1))  # independent of the training streams
    obs = env.reset()
    outcome = np.zeros(n, np.int8)
    steps = np.zeros(n, np.int64)
    zero = np.zeros((n, 2))
    for _ in range(int(math.ceil(cfg.sim.time_limit / cfg.sim.dt)) + 2):
        active = outcome == Outcome.RUNNING
        if not active.any():
            break
        vel = zero.copy()
        a = algo.act(obs_to_tensors(obs[active]), deterministic=True, generator=gen, averaged=True)
        vel[active] = action_to_command(a, cfg.sim)
        obs, _, _, _, info = env.step(vel)
        pin_torch_threads(cfg.torch_threads)
        ended = active & (info["outcome"] != Outcome.RUNNING)
        outcome[ended] = info["outcome"][ended]
        steps[ended] = info["episode_steps"][ended]
    val = {f"val_{k}": v for k, v in _rates(outcome, steps, cfg.sim).items()}
    if isinstance(env, MixedCrowdEnv):  # each crowd's own rates beside the pooled ones (val_parts.csv)
        val["parts"] = [{"crowd": crowd_label(p), **_rates(outcome[env.part == k], steps[env.part == k], cfg.sim)}
                        for k, p in enumerate(cfg.crowd_params)]
    return val


def _rates(outcome: np.ndarray, steps: np.ndarray, sim) -> dict[str, float]:
    success = outcome == Outcome.SUCCESS
    return {"success": float(success.mean()), "collision": float((outcome == Outcome.COLLISION).mean()),
            "timeout": float(((outcome == Outcome.TIMEOUT) | (outcome == Outcome.RUNNING)).mean()),
            "time": float(steps[success].mean() * sim.dt) if success.any() else sim.time_limit}


def crowd_label(p) -> str:
    """A crowd's name in logs: scenario, pedestrian model, visibility, size (circle_crossing-sf-invisible-n20)."""
    return f"{p.scenario}-{p.human_model}-{'visible' if p.robot_visible else 'invisible'}-n{p.num_humans}"


# ---------------------------------------------------------------------------------------------------------------
# Files


def save_policy(path: Path, algo: LearnerBase, cfg: TrainConfig, extra: dict) -> Path:
    """Actor checkpoint (with the critics for learners that act by Q) loadable by colson.policy.load_policy."""
    weights = {"actor": algo.eval_actor.state_dict()}
    if algo.eval_critic is not None:
        weights["critic"] = algo.eval_critic.state_dict()
    return ckpt.save(path, weights,
                     {"kind": "policy", "config": to_dict(cfg), **extra})


def _save_training(path: Path, algo: LearnerBase, cfg: TrainConfig, loop: LoopState, rng: np.random.Generator,
                   env: TrainingEnv, episode_ids: np.ndarray, recent: deque, replay: ReplayBuffer) -> Path:
    state = {"algo": algo.state_dict(), "env": env_state(env, episode_ids)}
    meta = {"kind": "training", "config": to_dict(cfg),
            "loop": {f.name: getattr(loop, f.name) for f in fields(LoopState)},
            "numpy_rng": rng.bit_generator.state, "recent_outcomes": [int(o) for o in recent]}
    return ckpt.save(path, state, meta, replay=replay.state_arrays())


def _trim_csv(path: Path, max_episodes: int) -> None:
    """Drop rows written after the checkpoint a run resumes from (and a row a kill cut short), atomically: a kill
    while trimming loses no row."""
    if not path.is_file():
        return
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    keep = [rows[0]] + [r for r in rows[1:] if len(r) == len(rows[0]) and int(float(r[0])) <= max_episodes]
    buf = io.StringIO()
    csv.writer(buf).writerows(keep)
    atomic_write_text(path, buf.getvalue())


def _config_changes(recorded: dict, now: dict, prefix: str = "") -> list[str]:
    """'key: checkpoint A, config.yaml B' for every leaf that differs, by dotted key."""
    changes = []
    for key in recorded.keys() | now.keys():
        a, b = recorded.get(key), now.get(key)
        if isinstance(a, dict) and isinstance(b, dict):
            changes += _config_changes(a, b, f"{prefix}{key}.")
        elif a != b:
            changes.append(f"{prefix}{key}: checkpoint {a!r}, config.yaml {b!r}")
    return sorted(changes)


def _check_resume_config(cfg: TrainConfig, recorded: dict, source: Path) -> None:
    """Refuse to resume with a config other than the one the checkpoint was trained with; only the episode budget
    may grow (`extend_run`, `--episodes`)."""
    try:  # through the dataclass, so that fields added since the checkpoint take their defaults on both sides
        saved = from_dict(recorded, TrainConfig)
    except ConfigError as e:
        raise ckpt.CheckpointError(f"{source}: its recorded config is not one this colson reads ({e})") from None
    changes = _config_changes(to_dict(replace(saved, num_episodes=cfg.num_episodes)), to_dict(cfg))
    if cfg.num_episodes < saved.num_episodes:
        changes.append(f"num_episodes: checkpoint {saved.num_episodes}, config.yaml {cfg.num_episodes} "
                       f"(the budget may only grow)")
    if changes:
        raise ValueError(f"{source.parent / 'config.yaml'} differs from the config {source.name} was trained "
                         f"with: {'; '.join(changes)}. Only num_episodes may change on resume (raise it with "
                         f"--episodes); restore the other values, or start a new run")


class _CsvLog:
    def __init__(self, path: Path, names: tuple[str, ...]):
        new = not path.is_file() or path.stat().st_size == 0
        self.f = path.open("a", newline="")
        self.w = csv.DictWriter(self.f, fieldnames=list(names), extrasaction="ignore")
        if new:
            self.w.writeheader()

    def write(self, row: dict) -> None:
        self.w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
        self.f.flush()

    def close(self) -> None:
        self.f.close()


class TrainingInterrupted(Exception):
    """`train(..., raise_on_signal=True)` stopped by SIGINT or SIGTERM, after writing the checkpoint `path`."""

    def __init__(self, path: Path, signum: int):
        self.path = Path(path)
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(self.signum).name} at {self.path} (checkpoint written); "
                         f"resume with `colson train --resume {self.path.parent}`")

    @property
    def exit_code(self) -> int:
        """128 + the signal number, the status a shell reports for a process a signal stopped (130, 143)."""
        return 128 + self.signum


class _Signals:
    """Turns SIGINT/SIGTERM into a flag checked once per env step (main thread only)."""

    def __init__(self):
        self.received: int | None = None
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.received = signum

    def __exit__(self, *exc):
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


# ---------------------------------------------------------------------------------------------------------------
# The loop


def make_learner(cfg: TrainConfig, spec: ObsSpec, device: str = "cpu") -> LearnerBase:
    """The learner of `cfg.algo` (its REGISTRY entry), freshly initialised from `cfg.seed`."""
    return learner_spec(cfg.algo).learner_class(cfg.learner, cfg.params, spec, seed=cfg.seed, device=device)


def _store(replay: ReplayBuffer, obs: Observation, action: np.ndarray, reward, next_obs: Observation, terminated,
           truncated, episode_ids: np.ndarray, steps: np.ndarray, extra: dict[str, np.ndarray]) -> None:
    slots = replay.columns["mask"][0][0]
    humans, mask = pad_humans(obs.humans, obs.mask, slots)
    next_humans, next_mask = pad_humans(next_obs.humans, next_obs.mask, slots)
    replay.add(robot=obs.robot, humans=humans, mask=mask, action=action.astype(np.float32),
               reward=np.asarray(reward, np.float32), next_robot=next_obs.robot, next_humans=next_humans,
               next_mask=next_mask, terminated=np.asarray(terminated, bool), truncated=np.asarray(truncated, bool),
               episode_id=episode_ids.copy(), step_idx=(steps - 1).astype(np.int32), **extra)


def _terminal(cfg: TrainConfig, terminated: np.ndarray, truncated: np.ndarray) -> np.ndarray:
    """The stored `terminated` flag (m = 0 where set): time-limit ends too when timeouts do not bootstrap."""
    return terminated if cfg.bootstrap_timeouts else terminated | truncated


def _collect(env: TrainingEnv, obs: Observation, replay: ReplayBuffer, cfg: TrainConfig, episode_ids: np.ndarray,
             loop: LoopState, algo: LearnerBase, episodes: int, act) -> Observation:
    """Store the transitions of the actions act() gives, (B, 2) in the box, until `episodes` episodes have
    finished."""
    done = 0
    while done < episodes:
        action = act()
        obs2, r, term, trunc, info = env.step(action_to_command(action, cfg.sim))
        pin_torch_threads(cfg.torch_threads)
        _store(replay, obs, action, r, info["final_obs"], _terminal(cfg, term, trunc), trunc, episode_ids,
               info["episode_steps"], algo.replay_rows(action))
        ended = term | trunc
        k = int(ended.sum())
        done += k
        episode_ids[ended] = loop.next_episode_id + np.arange(k)
        loop.next_episode_id += k
        obs = obs2
    return obs


def _prefill(env: TrainingEnv, obs: Observation, replay: ReplayBuffer, cfg: TrainConfig,
             episode_ids: np.ndarray, loop: LoopState, algo: LearnerBase) -> Observation:
    """Store ORCA-robot episodes (the demonstrator of the pre-filled dataset) until enough have finished."""
    return _collect(env, obs, replay, cfg, episode_ids, loop, algo, cfg.prefill_episodes,
                    lambda: command_to_action(env.orca_actions(), cfg.sim))


def _explore_uniform(env: TrainingEnv, obs: Observation, replay: ReplayBuffer, cfg: TrainConfig,
                     episode_ids: np.ndarray, loop: LoopState, algo: LearnerBase) -> Observation:
    """Store episodes of actions drawn uniformly over the box [-1, 1]^2 until `random_episodes` have finished.
    Their generator is their own ([seed, 29]), so a run without them draws the same minibatches as before."""
    rng = np.random.default_rng([cfg.seed, 29])
    return _collect(env, obs, replay, cfg, episode_ids, loop, algo, cfg.random_episodes,
                    lambda: rng.uniform(-1.0, 1.0, (cfg.num_envs, 2)).astype(np.float32))


def _warm_start_critic(algo: LearnerBase, replay: ReplayBuffer, cfg: TrainConfig, rng: np.random.Generator) -> None:
    """Regress the critics onto the pre-filled demonstrations' discounted returns, then as many actor steps
    (QSM: the score network fitted to the warm critics, Eq. 6 at the starting alpha; the baselines: behaviour
    cloning of the demonstrations), so that the first online episodes already follow them. No-op with 0 updates.
    """
    if cfg.critic_warm_start_updates <= 0:
        return
    rows = replay.get(np.arange(len(replay)))
    returns = returns_to_go(rows["reward"], rows["episode_id"], rows["step_idx"], algo.discount)
    for _ in range(cfg.critic_warm_start_updates):
        idx = rng.integers(0, len(replay), cfg.learner.batch_size)
        algo.critic_warm_start(make_batch(replay.get(idx)), torch.as_tensor(returns[idx], dtype=torch.float32))
    for _ in range(cfg.critic_warm_start_updates):
        batch = replay.sample(cfg.learner.batch_size, rng)
        algo.actor_warm_start(batch.obs, batch.action)


def train(cfg: TrainConfig, out_dir: str | Path, resume: bool = False, progress: bool = True,
          extend_to: int | None = None, device: str = "cpu", raise_on_signal: bool = False) -> Path:
    """Train the learner of cfg.algo (QSM, QSM-A or a baseline) and keep the best actor by val success.

    Args:
        cfg: the run's configuration (written to out_dir/config.yaml; on resume it must equal that file).
        out_dir: run folder: config.yaml, last.safetensors (+ .json, .replay.npz), best.safetensors (+ .json),
            progress.csv, val.csv, tb/ (TensorBoard).
        resume: continue from out_dir/last.safetensors (a run killed before its first checkpoint starts over).
        progress: show a tqdm bar (episodes/s, recent success rate, alpha).
        extend_to: with resume, first raise the run's episode budget to this (`extend_run`).
        device: torch device of the learner; only "cpu" for now (the learners act and draw their noise on the
            CPU; `colson.api.resolve_device`).
        raise_on_signal: raise `TrainingInterrupted` after SIGINT or SIGTERM instead of returning last.safetensors.

    Returns:
        out_dir/best.safetensors once training is done; out_dir/last.safetensors if interrupted by SIGINT or
        SIGTERM (after writing it).

    Raises:
        TrainingInterrupted: with `raise_on_signal`, after SIGINT or SIGTERM, once the checkpoint is written.
    """
    if device != "cpu":
        raise ValueError(f"device must be 'cpu': the learners act and draw their noise on the CPU; got {device!r}")
    out = Path(out_dir)
    if resume and not out.is_dir():
        raise FileNotFoundError(f"nothing to resume: {out} is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    with folder_lock(out):
        if resume and extend_to is not None:
            cfg = extend_run(out, extend_to)
        path, signum = _train(cfg, out, resume, progress, device)
    if signum is not None and raise_on_signal:
        raise TrainingInterrupted(path, signum)
    return path


def _train(cfg: TrainConfig, out: Path, resume: bool, progress: bool, device: str) -> tuple[Path, int | None]:
    """The run; returns (best.safetensors, None), or (last.safetensors, the signal) when a signal stopped it."""
    last_path, best_path = out / "last.safetensors", out / "best.safetensors"
    for path in (last_path, best_path):  # a checkpoint write that a kill interrupted: finish or drop it
        ckpt.recover(path)
    remove_temp_files(out, ("config.yaml", "progress.csv", "val.csv", "val_parts.csv"))
    if resume:
        saved_cfg = load_run_config(out)
        if saved_cfg != cfg:
            raise ValueError(f"resume config differs from {out / 'config.yaml'}; resume with that config")
        if not last_path.is_file():
            print(f"{out} holds no checkpoint yet (stopped before the first one): starting the run over",
                  file=sys.stderr)
            resume = False
    else:
        if last_path.exists() or best_path.exists():
            raise FileExistsError(f"{out} already holds a run; resume it or choose another folder")
        atomic_write_text(out / "config.yaml", to_yaml(cfg))
    torch.set_num_threads(cfg.torch_threads)

    spec = ObsSpec.from_sim(cfg.sim)
    algo = make_learner(cfg, spec, device)
    if algo.OFFLINE and cfg.random_episodes:
        raise ValueError(f"random_episodes must be 0 for algo {cfg.algo}: it learns from the pre-fill only and "
                         f"stores no online episode; got {cfg.random_episodes}")
    rng = np.random.default_rng([cfg.seed, 17])
    env = make_env(cfg)
    replay = ReplayBuffer(cfg.replay_capacity, transition_columns(cfg.num_slots, spec, algo.replay_columns))
    loop = LoopState(next_log=cfg.log_every_episodes, next_val=cfg.val_every_episodes or -1,
                     next_ckpt=cfg.checkpoint_every_episodes)
    recent: deque = deque(maxlen=cfg.success_window)

    if resume:
        state, meta, replay_arrays = ckpt.load(last_path, with_replay=True)
        _check_resume_config(cfg, meta.get("config", {}), last_path)
        for name in algo.STATE:
            if isinstance(getattr(algo, name), torch.nn.Module):
                ckpt.check_shapes(getattr(algo, name), state["algo"][name], name, last_path)
                ckpt.check_finite(state["algo"][name], name, last_path)
        algo.load_state_dict(state["algo"])
        replay.load_state_arrays(replay_arrays)
        rng.bit_generator.state = meta["numpy_rng"]
        for k, v in meta["loop"].items():
            setattr(loop, k, v)
        recent.extend(meta["recent_outcomes"])
        obs, episode_ids = restore_env(env, state["env"])
    else:
        obs = env.reset()
        episode_ids = np.arange(cfg.num_envs, dtype=np.int64)
        loop.next_episode_id = cfg.num_envs
        obs = _prefill(env, obs, replay, cfg, episode_ids, loop, algo)
        _warm_start_critic(algo, replay, cfg, rng)
        obs = _explore_uniform(env, obs, replay, cfg, episode_ids, loop, algo)
    for name in ("progress.csv", "val.csv", "val_parts.csv"):  # rows after the checkpoint (all when starting over)
        _trim_csv(out / name, loop.episodes)
    algo.set_progress(loop.episodes)

    log = _CsvLog(out / "progress.csv", CSV_FIELDS)
    val_log = _CsvLog(out / "val.csv", VAL_FIELDS)
    parts_log = _CsvLog(out / "val_parts.csv", VAL_PART_FIELDS) if cfg.crowds else None
    writer = _tensorboard(out, loop.episodes)
    if writer is not None and loop.episodes == 0:  # once per run: a resumed run has them from its start
        _log_config(writer, cfg)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.num_episodes, initial=loop.episodes, unit="ep", dynamic_ncols=True, file=sys.stderr)
    sums: dict[str, float] = {}
    n_sums = 0
    ep_steps: list[int] = []
    t_start, wall_start = time.perf_counter(), loop.wall_s
    eps_start = loop.episodes
    interrupted = None
    try:
        with _Signals() as signals:
            while loop.episodes < cfg.num_episodes:
                action = algo.act(obs_to_tensors(obs), deterministic=False)
                obs2, r, term, trunc, info = env.step(action_to_command(action, cfg.sim))
                pin_torch_threads(cfg.torch_threads)
                if not algo.OFFLINE:
                    _store(replay, obs, action, r, info["final_obs"], _terminal(cfg, term, trunc), trunc,
                           episode_ids, info["episode_steps"], algo.replay_rows(action))
                loop.env_steps += cfg.num_envs
                ended = term | trunc
                k = int(ended.sum())
                if k:
                    recent.extend(int(o) for o in info["outcome"][ended])
                    ep_steps.extend(int(s) for s in info["episode_steps"][ended])
                    episode_ids[ended] = loop.next_episode_id + np.arange(k)
                    loop.next_episode_id += k
                    loop.episodes += k
                    if bar is not None:
                        bar.update(min(k, cfg.num_episodes - bar.n))
                    # One (or updates_per_episode) gradient update per finished episode, with alpha of Eq. (8).
                    algo.set_progress(loop.episodes)
                    loop.update_credit += k * cfg.updates_per_episode
                    n_up = int(loop.update_credit)
                    loop.update_credit -= n_up
                    for _ in range(n_up):
                        metrics = algo.train_step(replay, rng)
                        for key, v in metrics.items():
                            sums[key] = sums.get(key, 0.0) + v
                        n_sums += 1
                    loop.updates += n_up
                obs = obs2
                loop.wall_s = wall_start + time.perf_counter() - t_start
                done = loop.episodes >= cfg.num_episodes

                if loop.episodes >= loop.next_log or done:
                    loop.next_log = (loop.episodes // cfg.log_every_episodes + 1) * cfg.log_every_episodes
                    row = _log_row(loop, recent, sums, n_sums, ep_steps, algo.alpha,
                                   (loop.episodes - eps_start) / max(loop.wall_s - wall_start, 1e-9))
                    log.write(row)
                    if writer is not None:
                        for key, v in row.items():
                            if key != "episodes" and isinstance(v, (int, float)) and math.isfinite(v):
                                writer.add_scalar(f"train/{key}", v, loop.episodes)
                    if bar is not None:
                        bar.set_postfix(success=f"{row['success_rate']:.2f}", alpha=f"{algo.alpha:.1f}",
                                        upd=loop.updates, refresh=False)
                    sums, n_sums, ep_steps = {}, 0, []

                if (loop.next_val > 0 and loop.episodes >= loop.next_val) or (done and cfg.val_every_episodes):
                    if loop.next_val > 0:
                        loop.next_val = (loop.episodes // cfg.val_every_episodes + 1) * cfg.val_every_episodes
                    _validate_and_select(algo, cfg, loop, best_path, val_log, parts_log, writer, bar)

                if loop.episodes >= loop.next_ckpt or done:
                    loop.next_ckpt = (loop.episodes // cfg.checkpoint_every_episodes + 1) \
                        * cfg.checkpoint_every_episodes
                    _save_training(last_path, algo, cfg, loop, rng, env, episode_ids, recent, replay)

                if signals.received is not None and not done:
                    _save_training(last_path, algo, cfg, loop, rng, env, episode_ids, recent, replay)
                    interrupted = signals.received
                    print(f"\ninterrupted (signal {signals.received}) at {loop.episodes} episodes; "
                          f"checkpoint written to {last_path}; continue with "
                          f"`colson train --resume {last_path.parent}` (train(..., resume=True))", file=sys.stderr)
                    break
    finally:
        log.close()
        val_log.close()
        if parts_log is not None:
            parts_log.close()
        if writer is not None:
            writer.close()
        if bar is not None:
            bar.close()
    if interrupted is not None:
        return last_path, interrupted
    if not best_path.is_file():  # validation disabled: the final actor is the result
        save_policy(best_path, algo, cfg, {"episodes": loop.episodes, "updates": loop.updates, "val": None})
    return best_path, None


def _tensorboard(out: Path, step: int):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is a declared dependency; keep training if it is missing anyway
        return None
    return SummaryWriter(str(out / "tb"), purge_step=step if step > 0 else None)


HPARAM_METRICS = ("val/success", "val/collision", "val/time", "train/success_rate", "train/critic_loss")
"""Scalar tags the HParams tab shows beside each run's config (logged by the loop and by validation)."""


def flat_hparams(tree: dict, prefix: str = "") -> dict[str, float | int | str | bool]:
    """A config dict as TensorBoard hparams: dotted keys, numbers, strings and booleans kept, lists and None as text."""
    out: dict[str, float | int | str | bool] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flat_hparams(value, f"{name}."))
        elif isinstance(value, (bool, int, float, str)):
            out[name] = value
        else:
            out[name] = str(value)
    return out


def _log_config(writer, cfg: TrainConfig) -> None:
    """The resolved config as text (YAML, a Markdown code block) and as hparams, into the run's own event file
    (SummaryWriter.add_hparams would open a sub-run of its own)."""
    from torch.utils.tensorboard.summary import hparams

    writer.add_text("config", "".join(f"    {line}\n" for line in to_yaml(cfg).splitlines()), 0)
    for summary in hparams(flat_hparams(to_dict(cfg)), {tag: 0.0 for tag in HPARAM_METRICS}):
        writer.file_writer.add_summary(summary, 0)
    writer.flush()


def _log_row(loop: LoopState, recent: deque, sums: dict, n: int, ep_steps: list, alpha: float, rate: float) -> dict:
    outcomes = np.asarray(recent, dtype=np.int64)
    frac = (lambda o: float((outcomes == o).mean())) if len(outcomes) else (lambda o: float("nan"))
    row = {"episodes": loop.episodes, "env_steps": loop.env_steps, "updates": loop.updates,
           "wall_s": loop.wall_s, "episodes_per_s": rate, "alpha": alpha,
           "success_rate": frac(Outcome.SUCCESS), "collision_rate": frac(Outcome.COLLISION),
           "timeout_rate": frac(Outcome.TIMEOUT),
           "episode_steps": float(np.mean(ep_steps)) if ep_steps else float("nan")}
    for key in ("critic_loss", "score_loss", "q1", "target_q", "grad_q_norm"):
        row[key] = sums[key] / n if n and key in sums else float("nan")
    return row


def _validate_and_select(algo: LearnerBase, cfg: TrainConfig, loop: LoopState, best_path: Path, val_log: _CsvLog,
                         parts_log: _CsvLog | None, writer, bar) -> None:
    val = validate(algo, cfg)
    key = [val["val_success"], -val["val_collision"], -val["val_time"]]
    better = key > loop.best_key
    if better:
        loop.best_key = key
        loop.best_episodes = loop.episodes
        save_policy(best_path, algo, cfg, {"episodes": loop.episodes, "updates": loop.updates, "val": val})
    val_log.write({"episodes": loop.episodes, "updates": loop.updates, **val, "best": int(better)})
    for part in val.get("parts", []):
        parts_log.write({"episodes": loop.episodes, **part})
    if writer is not None:
        for k, v in val.items():
            if k != "parts":
                writer.add_scalar(f"val/{k[4:]}", v, loop.episodes)
        for part in val.get("parts", []):
            writer.add_scalar(f"val_crowd/{part['crowd']}/success", part["success"], loop.episodes)
    if bar is not None:
        bar.write(f"val @ {loop.episodes} ep: success {val['val_success']:.2f}, collision "
                  f"{val['val_collision']:.2f}, time {val['val_time']:.2f} s{' (best)' if better else ''}")
