"""Gymnasium vector throughput: env steps per second of `gym.make_vec(id, num_envs=B)` (the batched simulator
as a VectorEnv, colson.vector_env) against `gymnasium.vector.SyncVectorEnv` over B single CrowdNavEnv,
measured in the same run, autoreset included.

Actions are ORCA-free, so that only the environments are timed: random actions (drawn before the clock
starts) and a constant one (v_pref straight along +y, towards the circle-crossing goal). Compilation is warmed
up and excluded.

    python benchmarks/gym_vector.py [--id colson/CircleCrossing-v0] [--batch 256] [--seconds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import gymnasium as gym
import numpy as np

import colson.envs  # noqa: F401  (registers the ids)


def steps_per_second(envs, actions: np.ndarray, seconds: float) -> float:
    """env steps/s of `envs` stepped with actions[t % len(actions)], each (B, 2)."""
    envs.reset(seed=0)
    for t in range(5):  # warm-up: compilation and caches
        envs.step(actions[t % len(actions)])
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            envs.step(actions[steps % len(actions)])
            steps += 1
    return steps * envs.num_envs / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--id", default="colson/CircleCrossing-v0")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    b = args.batch
    fast = gym.make_vec(args.id, num_envs=b, vectorization_mode="vector_entry_point")
    sync = gym.make_vec(args.id, num_envs=b, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    v = fast.single_action_space.high[0]
    rng = np.random.default_rng(0)
    cases = {
        "random": rng.uniform(-v, v, (64, b, 2)),  # (T, B, 2)
        "constant": np.broadcast_to(np.array([0.0, v]), (1, b, 2)),  # (1, B, 2)
    }
    for name, actions in cases.items():
        sps_sync = steps_per_second(sync, actions, args.seconds)
        sps_fast = steps_per_second(fast, actions, args.seconds)
        print(f"SyncVectorEnv B={b} {args.id} actions={name:<8} {sps_sync:>10,.0f} env steps/s ({machine})")
        print(f"make_vec      B={b} {args.id} actions={name:<8} {sps_fast:>10,.0f} env steps/s "
              f"= {sps_fast / sps_sync:.1f}x SyncVectorEnv ({machine})", flush=True)


if __name__ == "__main__":
    main()
