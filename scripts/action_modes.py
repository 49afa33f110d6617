"""Which way does the policy sidestep a pedestrian walking straight at it, and can wall guidance change the side?

Guidance selects among the actions the diffusion policy already proposes (the paper's Fig. 1): it can turn the
robot away from a wall only if the other side has mass. This samples the policy's action many times in a
head-on encounter (robot at (0, -4) walking at 1 m/s toward its goal (0, 4), one pedestrian DISTANCE metres
ahead, 0.05 m right of the line, walking at it at 1 m/s) and prints how often it goes left, right or straight
on, and the percentiles of the heading (degrees, 90 = straight ahead). With --wall-x X the same encounter is
sampled again beside a wall whose nearest point is (X, -4), guided by --guidance.

    python scripts/action_modes.py --policy qsm-a --wall-x 1.625 --guidance wall:400
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from colson import api
from colson.guidance.costs import build_guidance
from colson.policy import load_policy, world_observation
from colson.sim.state import Observation, SimParams


def encounter(batch: int, distance: float, wall_x: float) -> Observation:
    """`batch` copies of the head-on state."""
    robot = (0.0, -4.0, 0.0, 1.0, 0.0, 4.0, np.pi / 2)  # (px, py, vx, vy, gx, gy, theta)
    human = [(0.05, -4.0 + distance, 0.0, -1.0)]
    return world_observation(robot, human, wall_point=(wall_x, -4.0))[np.zeros(batch, int)]


def summary(v: np.ndarray) -> str:
    heading = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
    left, right = np.mean(v[:, 0] < -0.1), np.mean(v[:, 0] > 0.1)
    pct = " ".join(f"{p:4.0f}" for p in np.percentile(heading, [5, 25, 50, 75, 95]))
    return f"left {left:5.1%}  straight {1 - left - right:5.1%}  right {right:5.1%}  heading p5-p95 {pct}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="qsm-a")
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--distances", type=float, nargs="+", default=[4.0, 3.0, 2.0, 1.5], help="metres")
    parser.add_argument("--wall-x", type=float, default=None, help="x of the wall point beside the robot (m)")
    parser.add_argument("--guidance", nargs="+", default=["wall:400"], help="NAME[:WEIGHT] terms")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    torch.set_num_threads(1)
    policy = load_policy(args.policy, seed=args.seed)
    params = SimParams(scenario="corridor")
    terms = api.parse_guidance(args.guidance)
    for distance in args.distances:
        obs = encounter(args.samples, distance, np.nan if args.wall_x is None else args.wall_x)
        print(f"pedestrian {distance:3.1f} m ahead, unguided: {summary(policy.act(obs))}")
        if args.wall_x is not None:
            guided = policy.act(obs, guidance=build_guidance(terms, obs, params, policy.v_pref))
            print(f"{'':22} {' '.join(args.guidance)}: {summary(guided)}")


if __name__ == "__main__":
    main()
