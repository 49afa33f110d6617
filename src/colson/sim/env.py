"""A batched environment over B crowds with same-step autoreset, for training and throughput.

Autoreset mode (declared once, here): **same step**, as in brax. When an episode ends in `step`, that row is
regenerated before `step` returns, so the returned observation of an ended row is the first observation of
its next episode; the observation the episode ended on is in `info["final_obs"]`.

Cases: each reset hands out the next case index of the split, in row order. A training env with seed S starts
at case S * 10^7 + first_case (first_case < 10^7), so different seeds never share episodes; val and test start at
`first_case` and wrap at the split size (CrowdNav wraps at 500 test cases).

`MixedCrowdEnv` steps several episode distributions (crowd sizes, pedestrian models, visibility, scenarios) as one
batch, for policies trained on varied crowds.
"""

from __future__ import annotations

import numpy as np

from colson.sim.crowd import Crowd, StepOut, write_episode
from colson.sim.scenarios import generate
from colson.sim.state import MAX_COORD, SPLIT_SIZE, SPLITS, Observation, Outcome, SimParams, check_array

TRAIN_SEED_CASES = 10**7
"""Training cases per seed: seed S plays cases S * 10^7 onwards."""


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


class BatchedCrowdEnv:
    """B environments stepped together by compiled kernels.

    Args:
        params: the episode distribution.
        num_envs: B.
        seed: selects the training case range; ignored for val and test.
        split: train, val or test.
        first_case: first case index handed out (val and test), or offset into the seed's range (train).
    """

    def __init__(self, params: SimParams, num_envs: int, seed: int = 0, split: str = "train", first_case: int = 0):
        if not isinstance(params, SimParams):
            raise TypeError(f"params must be a SimParams; got {type(params).__name__}")
        if split not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)}; got {split!r}")
        if not (_is_int(num_envs) and num_envs >= 1):
            raise ValueError(f"num_envs must be an integer >= 1; got {num_envs!r}")
        if not (_is_int(seed) and seed >= 0):
            raise ValueError(f"seed must be an integer >= 0; got {seed!r}")
        size = TRAIN_SEED_CASES if split == "train" else SPLIT_SIZE[split]
        if not (_is_int(first_case) and 0 <= first_case < size):
            raise ValueError(f"first_case must be an integer from 0 to {size - 1} (split {split!r} has {size} cases"
                             f"{' per seed' if split == 'train' else ''}); "
                             f"got {first_case!r}")
        num_envs, seed, first_case = int(num_envs), int(seed), int(first_case)
        self.params = params
        self.crowd = Crowd(params)
        self.num_envs = num_envs
        self.split = split
        self._start = seed * TRAIN_SEED_CASES + first_case if split == "train" else first_case
        self._next = self._start
        self.state = None
        self.episode_return = np.zeros(num_envs)
        self.episode_steps = np.zeros(num_envs, np.int64)

    def _next_case(self) -> int:
        case = self._next % SPLIT_SIZE[self.split]
        self._next += 1
        return case

    def reset(self, restart: bool = True) -> Observation:
        """Start B episodes: the first cases of the range again (restart), or the next ones not yet handed out."""
        if restart:
            self._next = self._start
        cases = [self._next_case() for _ in range(self.num_envs)]
        episodes = [generate(self.params, self.split, c) for c in cases]
        self.state = self.crowd.initial_state(episodes, np.array(cases), self.params.num_humans)
        self.episode_return[:] = 0.0
        self.episode_steps[:] = 0
        return self.crowd.observe(self.state)

    def step(self, actions: np.ndarray):
        """Step all B environments; returns (obs, reward, terminated, truncated, info).

        Args:
            actions: (B, 2) real numbers as in SimParams.kinematics, finite and at most MAX_COORD in magnitude
                (then clipped to v_pref); booleans, complex numbers, NaN and inf are refused with a ValueError.
        """
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        actions = check_array("actions", actions, (self.num_envs, 2), MAX_COORD)
        out: StepOut = self.crowd.step(self.state, actions)
        self.episode_return += out.reward
        self.episode_steps += 1
        final_obs = self.crowd.observe(self.state)
        ended = out.outcome != Outcome.RUNNING
        info = {"final_obs": final_obs, "outcome": out.outcome, "collision_kind": out.collision_kind,
                "dmin": out.dmin, "danger": out.danger, "case": self.state.case.copy(),
                "episode_return": self.episode_return.copy(), "episode_steps": self.episode_steps.copy()}
        if ended.any():
            for b in np.nonzero(ended)[0]:
                case = self._next_case()
                write_episode(self.state, b, generate(self.params, self.split, case))
                self.state.case[b] = case
            self.episode_return[ended] = 0.0
            self.episode_steps[ended] = 0
            obs = self.crowd.observe(self.state)
        else:
            obs = final_obs
        return obs, out.reward, out.terminated, out.truncated, info

    def orca_actions(self) -> np.ndarray:
        """(B, 2) actions of the ORCA robot policy for the current state (the demonstrator)."""
        return self.crowd.orca_actions(self.state)


def pad_humans(humans: np.ndarray, mask: np.ndarray, num_slots: int) -> tuple[np.ndarray, np.ndarray]:
    """Pad (B, N, F) pedestrians and (B, N) mask with masked slots up to `num_slots` (N <= num_slots)."""
    b, n, f = humans.shape
    if n > num_slots:
        raise ValueError(f"observation has {n} pedestrian slots, more than the buffer's {num_slots}")
    if n == num_slots:
        return humans, mask
    out_h = np.zeros((b, num_slots, f), dtype=humans.dtype)
    out_m = np.zeros((b, num_slots), dtype=bool)
    out_h[:, :n], out_m[:, :n] = humans, mask
    return out_h, out_m


def pad_observation(obs: Observation, num_slots: int) -> Observation:
    """`obs` with its pedestrian slots padded (masked, zero features) up to `num_slots`."""
    humans, mask = pad_humans(obs.humans, obs.mask, num_slots)
    return Observation(robot=obs.robot, humans=humans, mask=mask, robot_pos=obs.robot_pos,
                       wall_point=obs.wall_point, target_prev_pos=obs.target_prev_pos)


def concat_observations(parts: list[Observation], num_slots: int) -> Observation:
    """Row-wise concatenation, pedestrian slots padded to `num_slots`."""
    parts = [pad_observation(o, num_slots) for o in parts]
    return Observation(**{name: np.concatenate([getattr(o, name) for o in parts])
                          for name in Observation.__dataclass_fields__})


# The fields every part of a mixed batch must share: the robot, its actions and the reward are one task.
_SHARED_FIELDS = ("kinematics", "dt", "time_limit", "robot_radius", "robot_v_pref", "max_rotation", "gamma",
                  "discomfort_dist", "discomfort_penalty_factor", "discomfort_dt_factor", "success_reward",
                  "collision_penalty")


class MixedCrowdEnv:
    """Several episode distributions stepped as one batch: rows [r_k, r_k + rows[k]) follow `params[k]`.

    Each part is a `BatchedCrowdEnv` of its own (its pedestrians' model, visibility, crowd size and walls are
    fixed per part, as the kernels take them); observations are concatenated in part order with the pedestrian
    slots padded to the largest crowd (padding is masked, and masked slots change no action). The parts must
    share the robot and the reward (`_SHARED_FIELDS`).

    Cases: on the train split, part k plays the seed's cases from k * 10^7 / K on, so parts never share a case;
    on val and test every part plays the split's cases from `first_case`, as `colson eval` would.

    Args:
        params: the parts' episode distributions.
        rows: environments per part (each >= 1).
        seed, split, first_case: as `BatchedCrowdEnv`.
    """

    def __init__(self, params, rows, seed: int = 0, split: str = "train", first_case: int = 0):
        params, rows = list(params), list(rows)
        if not params or len(params) != len(rows):
            raise ValueError(f"params and rows must be non-empty lists of one length; got {len(params)} and "
                             f"{len(rows)}")
        for k, p in enumerate(params):
            if not isinstance(p, SimParams):
                raise TypeError(f"params[{k}] must be a SimParams; got {type(p).__name__}")
            for name in _SHARED_FIELDS:
                if getattr(p, name) != getattr(params[0], name):
                    raise ValueError(f"params[{k}].{name} must equal params[0].{name} ({getattr(params[0], name)!r}): "
                                     f"one batch has one robot and one reward; got {getattr(p, name)!r}")
        for k, n in enumerate(rows):
            if not (_is_int(n) and n >= 1):
                raise ValueError(f"rows[{k}] must be an integer >= 1; got {n!r}")
        K = len(params)
        offsets = [k * (TRAIN_SEED_CASES // K) for k in range(K)] if split == "train" else [first_case] * K
        self.envs = [BatchedCrowdEnv(p, int(n), seed, split, off) for p, n, off in zip(params, rows, offsets)]
        self.params = params[0]  # what every part shares (the robot, the reward) is read from here
        self.num_envs = int(sum(rows))
        self.num_slots = max(p.num_humans for p in params)
        self.split = split
        self._bounds = np.cumsum([0] + [int(n) for n in rows])
        self.part = np.repeat(np.arange(K), rows)
        """(B,) index of each row's part."""

    def join(self, parts: list[Observation]) -> Observation:
        """The parts' observations as one batch (rows in part order, slots padded to num_slots)."""
        return concat_observations(parts, self.num_slots)

    def reset(self) -> Observation:
        return self.join([e.reset() for e in self.envs])

    def step(self, actions: np.ndarray):
        """Step every part with its rows of `actions` (B, 2); returns (obs, reward, terminated, truncated, info)
        as `BatchedCrowdEnv.step` does, rows in part order, info["part"] each row's part."""
        actions = check_array("actions", actions, (self.num_envs, 2), MAX_COORD)
        outs = [e.step(actions[a:b]) for e, a, b in zip(self.envs, self._bounds[:-1], self._bounds[1:])]
        obs = self.join([o[0] for o in outs])
        reward, terminated, truncated = (np.concatenate([o[i] for o in outs]) for i in (1, 2, 3))
        infos = [o[4] for o in outs]
        info = {key: (self.join([i[key] for i in infos]) if key == "final_obs"
                      else np.concatenate([i[key] for i in infos])) for key in infos[0]}
        info["part"] = self.part.copy()
        return obs, reward, terminated, truncated, info

    def orca_actions(self) -> np.ndarray:
        """(B, 2) actions of the ORCA robot policy for the current state, rows in part order."""
        return np.concatenate([e.orca_actions() for e in self.envs])

    @property
    def episode_return(self) -> np.ndarray:
        return np.concatenate([e.episode_return for e in self.envs])

    @property
    def episode_steps(self) -> np.ndarray:
        return np.concatenate([e.episode_steps for e in self.envs])
