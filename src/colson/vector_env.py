"""The batched simulator (`colson.sim.env.BatchedCrowdEnv`) as a `gymnasium.vector.VectorEnv`.

`gym.make_vec("colson.envs:colson/CircleCrossing-v0", num_envs=B)` (vectorization_mode "vector_entry_point",
the default for these ids) builds it. Every number is the batched env's: this class only renames.

Autoreset: **same step** (`metadata["autoreset_mode"] = AutoresetMode.SAME_STEP`), the batched env's own mode,
as Gymnasium's SyncVectorEnv(autoreset_mode="SameStep") lays it out: when row b ends, `step` returns its
reward, terminated and truncated, but the observation of b's next episode; the observation it ended on is
`info["final_obs"][b]` (an object array of single-env observation dicts, None in the rows that go on) and what
the single env's step info would have said is `info["final_info"]` (arrays over all rows), both masked by
`info["_final_obs"]` = `info["_final_info"]` = terminated | truncated.

Seeding, as BatchedCrowdEnv documents it: `reset(seed=S)` plays training cases S * 10^7, S * 10^7 + 1, ... in
row order and every autoreset takes the next case; val and test (`make_vec(..., split="test", first_case=i)`)
start at case i whatever the seed. `reset()` without a seed goes on with the next cases not yet played (as the
single env does; seed 0's cases before any seed), so it starts new episodes rather than replaying them.
"""

from __future__ import annotations

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from colson.envs import action_space, observation_space
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import Observation, SimParams


class CrowdNavVectorEnv(VectorEnv):
    """B crowd-navigation environments stepped together by the compiled kernels.

    Observations are the single env's Dict batched: robot (B, 5) float32, humans (B, N, 4) float32, mask (B, N)
    int8. Info always holds robot_pos (B, 2) and case (B,) of the returned observation (for an ended row, of
    its new episode), wall_point (B, 2) where there are walls and target_prev_pos (B, 2) where there is a
    companion target, and about the step just taken: outcome and collision_kind (B,) int8 (the values of
    colson.sim.state.Outcome and CollisionKind, not the single env's names), dmin (B,), danger (B,) and
    episode_return, episode_steps (B,) including this step. See the module docstring for final_obs/final_info.

    Args:
        params: the episode distribution.
        num_envs: B.
        split: train, val or test.
        first_case: first case handed out (val and test).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, params: SimParams, num_envs: int, split: str = "train", first_case: int = 0):
        self.sim = BatchedCrowdEnv(params, num_envs, seed=0, split=split, first_case=first_case)  # validates
        self.params = params
        self.num_envs = self.sim.num_envs
        self.split, self.first_case = split, first_case
        self.single_observation_space = observation_space(params)
        self.single_action_space = action_space(params)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None
        self._walls = len(self.sim.crowd.segments) > 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start B episodes (see the module docstring for the cases a seed plays).

        Args:
            seed: an integer >= 0, or None.
            options: not used; pass split and first_case to make_vec.

        Returns:
            (obs, info) as described in the class docstring, without the step keys.
        """
        if options:
            raise ValueError(f"options are not used by {type(self).__name__}; pass split and first_case to "
                             f"make_vec; got {options!r}")
        if seed is not None:
            if isinstance(seed, (list, tuple, np.ndarray)):
                raise ValueError("seed must be one integer >= 0 (row b plays case seed * 10^7 + b), not one per row; "
                                 f"got {seed!r}")
            self.sim = BatchedCrowdEnv(self.params, self.num_envs, seed=seed, split=self.split,
                                       first_case=self.first_case)
        super().reset(seed=seed)
        return self._obs_info(self.sim.reset(restart=self.sim.state is None))

    def step(self, actions):
        """Step all B rows.

        Args:
            actions: (B, 2) as the single env's action space, finite (see BatchedCrowdEnv.step).

        Returns:
            obs, reward (B,) float64, terminated (B,) bool, truncated (B,) bool, info.
        """
        o, reward, terminated, truncated, sim_info = self.sim.step(actions)
        obs, info = self._obs_info(o)
        step_keys = {k: sim_info[k] for k in ("outcome", "collision_kind", "dmin", "danger", "episode_return",
                                              "episode_steps")}
        info.update(step_keys)
        ended = terminated | truncated
        if ended.any():
            fo: Observation = sim_info["final_obs"]
            final_obs = np.full(self.num_envs, None, dtype=object)
            for b in np.nonzero(ended)[0]:
                final_obs[b] = {"robot": fo.robot[b], "humans": fo.humans[b], "mask": fo.mask[b].astype(np.int8)}
            final_info = {"robot_pos": fo.robot_pos, "case": sim_info["case"], **self._extras(fo), **step_keys}
            for key in list(final_info):
                final_info[f"_{key}"] = ended
            info.update(final_obs=final_obs, _final_obs=ended, final_info=final_info, _final_info=ended.copy())
        return obs, reward, terminated, truncated, info

    def _extras(self, o: Observation) -> dict:
        extras = {"wall_point": o.wall_point} if self._walls else {}
        if (self.sim.state.target >= 0).any():
            extras["target_prev_pos"] = o.target_prev_pos
        return extras

    def _obs_info(self, o: Observation) -> tuple[dict, dict]:
        obs = {"robot": o.robot, "humans": o.humans, "mask": o.mask.astype(np.int8)}
        return obs, {"robot_pos": o.robot_pos, "case": self.sim.state.case.copy(), **self._extras(o)}

    def orca_actions(self) -> np.ndarray:
        """(B, 2) actions of the ORCA robot for the current state (the demonstrator)."""
        return self.sim.orca_actions()
