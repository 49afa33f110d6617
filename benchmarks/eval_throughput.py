"""What row-exact evaluation costs: acting and whole evaluations, row by row against torch's batched products.

Prints, for the shipped QSM-A (full 100-step chain) and a Gaussian actor of the baselines' shape (random weights,
AWAC's 4 x 256 MLP), the time of one `act` over B observations on each path, and for QSM-A the wall time of a
500-case `colson eval`-style run (5 ORCA pedestrians) on each, with their ratio. Both paths are measured in the
same run, one torch thread, numba at its default thread count; the load average is printed beside them.

    PYTHONPATH=src python benchmarks/eval_throughput.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from colson.config import TrainConfig
from colson.eval.rollouts import run_episodes
from colson.guidance.rollout import GuidedDiffusionRobot
from colson.nets.gaussian import GaussianActor, GaussianConfig
from colson.nets.schedule import row_noise
from colson.policy import GaussianPolicy, load_policy
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import SimParams


def _best(fn, reps: int) -> float:
    fn()  # warm-up (compilation, caches)
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


class _Path:
    """A rollout policy forcing one path of `policy.act`."""

    def __init__(self, robot: GuidedDiffusionRobot, row_exact: bool):
        self.robot, self.row_exact, self.name = robot, row_exact, robot.name

    def act(self, obs, state, crowd, rngs):
        p = self.robot.policy
        return p.act(obs, noise=row_noise(rngs, p.actor.schedule.num_steps), row_exact=self.row_exact)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions and 100 cases")
    args = ap.parse_args()
    torch.set_num_threads(1)
    reps = 3 if args.quick else 10
    print(f"load average {os.getloadavg()[0]:.2f}, torch threads 1")
    qsm = load_policy("qsm-a")
    torch.manual_seed(0)
    cfg = TrainConfig()
    gauss = GaussianPolicy(GaussianActor(GaussianConfig(), cfg.learner.gnn), cfg)
    print(f"{'policy':<10}{'B':>6}{'row-exact ms':>15}{'torch ms':>11}{'ratio':>8}")
    for b in (1, 8, 64, 256):
        obs = BatchedCrowdEnv(SimParams(num_humans=5), num_envs=b, seed=0).reset()
        noise = row_noise([np.random.default_rng(i) for i in range(b)], qsm.actor.schedule.num_steps)
        for name, act in (("qsm-a", lambda ex: qsm.act(obs, noise=noise, row_exact=ex)),
                          ("gaussian", lambda ex: gauss.act(obs, row_exact=ex))):
            exact = _best(lambda: act(True), reps)
            batched = _best(lambda: act(False), reps)
            print(f"{name:<10}{b:>6}{1e3 * exact:>15.2f}{1e3 * batched:>11.2f}{exact / batched:>8.2f}")
    cases = range(100 if args.quick else 500)
    params = SimParams()
    robot = GuidedDiffusionRobot(qsm)
    run_episodes(robot, params, range(4))  # compile outside the timing
    times = {}
    for exact in (True, False):
        t0 = time.perf_counter()
        run_episodes(_Path(robot, exact), params, cases)
        times[exact] = time.perf_counter() - t0
    print(f"{len(cases)}-case evaluation, qsm-a, batch 256: row-exact {times[True]:.1f} s, torch batched "
          f"{times[False]:.1f} s, ratio {times[True] / times[False]:.2f}")


if __name__ == "__main__":
    main()
