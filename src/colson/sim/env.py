"""A batched environment over B crowds with same-step autoreset, for training and throughput.

Autoreset mode (declared once, here): **same step**, as in brax. When an episode ends in `step`, that row is
regenerated before `step` returns, so the returned observation of an ended row is the first observation of
its next episode; the observation the episode ended on is in `info["final_obs"]`.

Cases: each reset hands out the next case index of the split, in row order. A training env with seed S starts
at case S * 10^7, so different seeds never share episodes; val and test start at `first_case` and wrap at the
split size (CrowdNav wraps at 500 test cases).
"""

from __future__ import annotations

import numpy as np

from colson.sim.crowd import Crowd, StepOut, write_episode
from colson.sim.scenarios import generate
from colson.sim.state import MAX_COORD, SPLIT_SIZE, SPLITS, Observation, Outcome, SimParams, check_array


def _is_int(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


class BatchedCrowdEnv:
    """B environments stepped together by compiled kernels.

    Args:
        params: the episode distribution.
        num_envs: B.
        seed: selects the training case range; ignored for val and test beyond `first_case`.
        split: train, val or test.
        first_case: first case index handed out (val and test).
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
        size = SPLIT_SIZE[split]
        if not (_is_int(first_case) and 0 <= first_case < size):
            raise ValueError(f"first_case must be an integer from 0 to {size - 1} (split {split!r} has {size} cases); "
                             f"got {first_case!r}")
        num_envs, seed, first_case = int(num_envs), int(seed), int(first_case)
        self.params = params
        self.crowd = Crowd(params)
        self.num_envs = num_envs
        self.split = split
        self._start = seed * 10**7 if split == "train" else first_case
        self._next = self._start
        self.state = None
        self.episode_return = np.zeros(num_envs)
        self.episode_steps = np.zeros(num_envs, np.int64)

    def _next_case(self) -> int:
        case = self._next % SPLIT_SIZE[self.split]
        self._next += 1
        return case

    def reset(self) -> Observation:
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
