"""Gymnasium environments, one per scenario, over the same kernels as the batched simulator (B = 1).

Registered as colson/CircleCrossing-v0, colson/SquareCrossing-v0, colson/Corridor-v0 and colson/Companion-v0.
Observations are a Dict of the policy features (robot, humans, mask); the robot position, and where they
exist the nearest wall point and the companion target's previous position, go in `info`. Timeout is truncation.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from colson.sim.crowd import Crowd, write_episode
from colson.sim.scenarios import generate
from colson.sim.state import SPLIT_SIZE, SPLITS, Outcome, SimParams

ENV_IDS = {
    "circle_crossing": "colson/CircleCrossing-v0",
    "square_crossing": "colson/SquareCrossing-v0",
    "corridor": "colson/Corridor-v0",
    "companion": "colson/Companion-v0",
    "corridor_companion": "colson/CorridorCompanion-v0",
}


class CrowdNavEnv(gym.Env):
    """One crowd-navigation episode at a time.

    `reset(seed=s)` starts the case sequence of training seed s; `reset(options={"case": i, "split": "test"})`
    plays a specific case (test case i is the paper's).
    """

    metadata = {"render_modes": []}

    def __init__(self, params: SimParams | None = None, **overrides):
        self.params = (params or SimParams()).replace(**overrides) if overrides else (params or SimParams())
        self.crowd = Crowd(self.params)
        n = self.params.num_humans
        big = np.float32(1e3)
        self.observation_space = spaces.Dict({
            "robot": spaces.Box(-big, big, (5,), np.float32),
            "humans": spaces.Box(-big, big, (n, 4), np.float32),
            "mask": spaces.MultiBinary(n),
        })
        v, rot = self.params.robot_v_pref, self.params.max_rotation
        if self.params.kinematics == "holonomic":
            self.action_space = spaces.Box(-v, v, (2,), np.float64)
        else:
            self.action_space = spaces.Box(np.array([-v, -rot]), np.array([v, rot]), (2,), np.float64)
        self._state = None
        self._next_case = 0
        self._split = "train"

    def _obs(self):
        o = self.crowd.observe(self._state)
        obs = {"robot": o.robot[0], "humans": o.humans[0], "mask": o.mask[0].astype(np.int8)}
        info = {"robot_pos": o.robot_pos[0], "case": int(self._state.case[0]), "split": self._split}
        if len(self.crowd.segments):
            info["wall_point"] = o.wall_point[0]
        if self._state.target[0] >= 0:
            info["target_prev_pos"] = o.target_prev_pos[0]
        return obs, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        if seed is not None:
            self._next_case = (seed * 10**7) % SPLIT_SIZE["train"]
            self._split = "train"
        split = options.get("split", self._split)
        if split not in SPLITS:
            raise ValueError(f"options['split'] must be one of {', '.join(SPLITS)}; got {split!r}")
        if "case" in options:
            case = int(options["case"])
        else:
            case = self._next_case % SPLIT_SIZE[split]
            self._next_case += 1
        self._split = split
        episode = generate(self.params, split, case)
        if self._state is None:
            self._state = self.crowd.initial_state([episode], np.array([case]), self.params.num_humans)
        else:
            write_episode(self._state, 0, episode)
            self._state.case[0] = case
        return self._obs()

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        out = self.crowd.step(self._state, np.asarray(action, dtype=np.float64).reshape(1, 2))
        obs, info = self._obs()
        info.update(outcome=Outcome(int(out.outcome[0])).name.lower(), collision_kind=int(out.collision_kind[0]),
                    dmin=float(out.dmin[0]), danger=bool(out.danger[0]))
        return obs, float(out.reward[0]), bool(out.terminated[0]), bool(out.truncated[0]), info

    def orca_action(self) -> np.ndarray:
        """The ORCA robot's action now, (2,)."""
        return self.crowd.orca_actions(self._state)[0]


def _make(scenario: str):
    def factory(**kwargs):
        return CrowdNavEnv(SimParams.for_scenario(scenario, **kwargs))

    return factory


def register_all() -> None:
    for scenario, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=_make(scenario), max_episode_steps=None)


register_all()
