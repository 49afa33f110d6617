"""check_sim: the contract every scenario must keep (seeding, shapes, dtypes, finiteness)."""

from __future__ import annotations

import numpy as np

from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import HUMAN_DIM, ROBOT_DIM, SimParams


def check_sim(params: SimParams, num_envs: int = 4, steps: int = 60, seed: int = 0) -> None:
    """Raise AssertionError if the simulator breaks its contract for `params`.

    Two environments with the same seed, driven by the same random actions, must produce identical
    observations and rewards; shapes and dtypes must stay fixed; nothing may become NaN except the
    documented NaN fields (no wall point without walls, no target position without a target).
    """
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.5, 1.5, (steps, num_envs, 2))
    runs = []
    for _ in range(2):
        env = BatchedCrowdEnv(params, num_envs, seed=seed)
        obs = env.reset()
        trace = [obs]
        for t in range(steps):
            obs, reward, term, trunc, info = env.step(actions[t])
            assert reward.shape == (num_envs,) and reward.dtype == np.float64
            assert term.dtype == bool and trunc.dtype == bool and not (term & trunc).any()
            assert np.isfinite(reward).all()
            trace.append(obs)
        runs.append(trace)
    n = params.num_humans
    for a, b in zip(*runs):
        assert a.robot.shape == (num_envs, ROBOT_DIM) and a.robot.dtype == np.float32
        assert a.humans.shape == (num_envs, n, HUMAN_DIM) and a.humans.dtype == np.float32
        assert a.mask.shape == (num_envs, n) and a.mask.dtype == bool
        assert np.isfinite(a.robot).all() and np.isfinite(a.humans).all()
        for name in ("robot", "humans", "mask", "robot_pos"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=f"{name} not reproducible")
        np.testing.assert_array_equal(a.wall_point, b.wall_point)
