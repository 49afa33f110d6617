"""What guidance costs at inference: guided against unguided sampling of the shipped policy, in the same run.

Guided sampling back-propagates each denoising step's cost through the noise network (Algorithms 2 and 3). The
torch sampler does so with autograd, op by op; the compiled one (`colson.guidance.kernel`, the default) runs the
forward and backward passes of all steps in one numba call. Prints, per batch size, the time of one policy call
(the full 100-step chain) and actions/s without guidance and, on each sampler, with the wall term and with
wall + companion: the ratio to unguided, the compiled sampler's speed-up over torch, the largest difference
between the two samplers' actions (float32 rounding) and for one robot the share of the control period
(dt = 0.25 s) a guided action takes. With --samples N, a last line per batch size times the best-of-N policy
(N compiled guided chains per robot, wall + companion, the cheapest executed) against one chain.
Observations are the first step of the corridor_companion test cases, so both terms have their inputs; one torch
thread, as `colson eval` and the ROS 2 node run it. Warm-up excluded; the median of several calls.

    PYTHONPATH=src python benchmarks/guidance_latency.py [--batch 1 8 256] [--reps 10] [--samples 4] [--profile]

--profile then prints cProfile's top entries for torch-sampler guided calls (wall:300) at the first batch size:
where a guided step's time goes (the autograd backward, the cost function's operations, the sampler loop).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import time

import numpy as np
import torch

from colson.guidance.rollout import GuidedDiffusionRobot
from colson.policy import load_policy
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import SimParams

VARIANTS = {"unguided": (), "wall:300": (("wall", 300.0),),
            "wall:300 companion:60": (("wall", 300.0), ("companion", 60.0))}


def median_call(robot, obs, crowd, rngs, reps: int) -> float:
    robot.act(obs, None, crowd, rngs)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        robot.act(obs, None, crowd, rngs)
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 8, 256])
    parser.add_argument("--reps", type=int, default=10)
    parser.add_argument("--policy", default="qsm-a")
    parser.add_argument("--samples", type=int, default=1, help="also time N guided chains per robot (N > 1)")
    parser.add_argument("--profile", action="store_true", help="cProfile guided calls at the first batch size")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.policy)
    params = SimParams.for_scenario("corridor_companion")
    print(f"policy {args.policy}, {policy.actor.schedule.num_steps}-step chain, load average "
          f"{os.getloadavg()[0]:.2f}")
    print(f"{'B':>4} {'guidance':<26} {'sampler':<9} {'ms / call':>10} {'actions/s':>10} {'x unguided':>11} "
          f"{'vs torch':>9} {'max |diff|':>11}")
    for b in args.batch:
        env = BatchedCrowdEnv(params, b, split="test")
        obs = env.reset()
        rngs = [np.random.default_rng(i) for i in range(b)]
        base = median_call(GuidedDiffusionRobot(policy, ()), obs, env.crowd, rngs, args.reps)
        print(f"{b:>4} {'unguided':<26} {'':<9} {1e3 * base:>10.1f} {b / base:>10.0f} {1.0:>10.1f}x")
        for name, terms in list(VARIANTS.items())[1:]:
            torch_seconds, torch_actions = None, None
            for sampler in ("torch", "compiled"):
                robot = GuidedDiffusionRobot(policy, terms, sampler=sampler)
                seconds = median_call(robot, obs, env.crowd, rngs, args.reps)
                actions = robot.act(obs, None, env.crowd, [np.random.default_rng(i) for i in range(b)])
                speedup = diff = ""
                if torch_seconds is None:
                    torch_seconds, torch_actions = seconds, actions
                else:
                    speedup = f"{torch_seconds / seconds:.1f}x"
                    diff = f"{np.abs(actions - torch_actions).max():.1e}"
                share = f"  {seconds / params.dt:.0%} of dt" if b == 1 else ""
                print(f"{b:>4} {name:<26} {sampler:<9} {1e3 * seconds:>10.1f} {b / seconds:>10.0f} "
                      f"{seconds / base:>10.1f}x {speedup:>9} {diff:>11}{share}")
        if args.samples > 1:  # the last variant (both terms) again, against its compiled one-chain time above
            many = median_call(GuidedDiffusionRobot(policy, terms, samples=args.samples), obs, env.crowd, rngs,
                               args.reps)
            share = f"  {many / params.dt:.0%} of dt" if b == 1 else ""
            print(f"{b:>4} {name + f' x{args.samples}':<26} {'compiled':<9} {1e3 * many:>10.1f} {b / many:>10.0f} "
                  f"{many / base:>10.1f}x {'':>9} {'':>11}  {many / seconds:.1f}x one chain{share}")
    if args.profile:
        b = args.batch[0]
        env = BatchedCrowdEnv(params, b, split="test")
        obs = env.reset()
        rngs = [np.random.default_rng(i) for i in range(b)]
        robot = GuidedDiffusionRobot(policy, VARIANTS["wall:300"], sampler="torch")
        robot.act(obs, None, env.crowd, rngs)
        profiler = cProfile.Profile()
        profiler.runcall(lambda: [robot.act(obs, None, env.crowd, rngs) for _ in range(args.reps)])
        pstats.Stats(profiler).sort_stats("tottime").print_stats(8)


if __name__ == "__main__":
    main()
