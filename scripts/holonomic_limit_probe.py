"""How much of a policy's execution time is the robot's velocity bound? Play one policy's val cases in the four
Table I-II conditions twice: on the disc robot (|v| <= v_pref) and on the box robot (|v_x|,
|v_y| <= v_pref, SimParams.holonomic_limit), the policy's own actions mapped through each bound. A what-if, not a
result: a policy is evaluated on its own robot by `colson eval` (docs/decisions/025-holonomic-limit.md).

    python scripts/holonomic_limit_probe.py [--policy qsm-a] [--episodes 300]
"""

from __future__ import annotations

import argparse

import torch

from colson import api
from colson.config import replace
from colson.eval.metrics import aggregate
from colson.eval.rollouts import run_episodes
from colson.sim.state import SimParams

CONDITIONS = [("orca", True), ("orca", False), ("sf", True), ("sf", False)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="qsm-a", help="a shipped policy's name or a checkpoint path")
    ap.add_argument("--episodes", type=int, default=300, help="val cases per condition (from case 0)")
    ap.add_argument("--batch-size", type=int, default=100)
    args = ap.parse_args()
    torch.set_num_threads(1)

    robot = api.make_policy(args.policy)
    own = robot.policy.config
    print(f"{args.policy}: trained on the {own.sim.holonomic_limit} robot; {args.episodes} val cases per condition")
    print("| robot | pedestrians | success | collision | time [s] | return |")
    print("|:--|:--|:-:|:-:|:-:|:-:|")
    for limit in ("disc", "box"):
        robot.policy.config = replace(own, **{"sim.holonomic_limit": limit})  # the action mapping follows the bound
        for model, visible in CONDITIONS:
            sim = SimParams(human_model=model, robot_visible=visible, holonomic_limit=limit)
            records = run_episodes(robot, sim, range(args.episodes), split="val", batch_size=args.batch_size)
            m = aggregate(records, sim.time_limit)
            print(f"| {limit} | {model} {'visible' if visible else 'invisible'} | {m['success_rate']:.3f} | "
                  f"{m['collision_rate']:.3f} | {m['nav_time']:.2f} | {m['avg_return']:.3f} |")


if __name__ == "__main__":
    main()
