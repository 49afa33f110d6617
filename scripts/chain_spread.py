"""How far apart are a guided policy's chains in the last steps of an episode? (Could best-of-N help there?)

Plays test cases exactly as `colson eval --guidance ...` does (one guided chain per step, the case's own noise),
then, at each of the episode's last LAST states, draws CHAINS extra guided chains with fresh noise. Prints the
episode's outcome and, per step, the executed action and the spread (standard deviation per component) and mean
of the extra chains' actions, in units of v_pref. A small spread means the chains agree, so ranking them
(`--guidance-samples`, docs/DESIGN.md "Best of N guided chains") has nothing to choose between.

    python scripts/chain_spread.py --cases 498 --guidance wall:300
"""

from __future__ import annotations

import argparse
import functools

import numpy as np
import torch

from colson import api
from colson.guidance.costs import build_guidance
from colson.guidance.kernel import guided_chain
from colson.guidance.rollout import GuidedDiffusionRobot, row_noise
from colson.policy import load_policy
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import CollisionKind, Outcome, SimParams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="qsm-a")
    parser.add_argument("--scenario", default="corridor")
    parser.add_argument("--cases", type=int, nargs="+", default=[498])
    parser.add_argument("--guidance", nargs="+", default=["wall:300"], help="NAME[:WEIGHT] terms")
    parser.add_argument("--chains", type=int, default=8)
    parser.add_argument("--last", type=int, default=4, help="steps to print, counted back from the episode's end")
    args = parser.parse_args()
    torch.set_num_threads(1)
    policy = load_policy(args.policy)
    terms = api.parse_guidance(args.guidance)
    robot = GuidedDiffusionRobot(policy, terms)
    params = SimParams.for_scenario(args.scenario)
    steps = policy.actor.schedule.num_steps
    for case in args.cases:
        env = BatchedCrowdEnv(params, 1, split="test", first_case=case)
        obs = env.reset()
        rngs = [np.random.default_rng([0, case])]  # what `colson eval --seed 0` draws for this case
        played = []  # (step, observation, executed action / v_pref)
        for t in range(int(round(params.time_limit / params.dt))):
            action = robot.act(obs, None, env.crowd, rngs)
            played.append((t, obs, action[0] / policy.v_pref))
            obs, _, terminated, truncated, info = env.step(action)
            if terminated[0] or truncated[0]:
                break
        outcome = Outcome(int(info["outcome"][0])).name.lower()
        kind = CollisionKind(int(info["collision_kind"][0])).name.lower() if outcome == "collision" else ""
        print(f"case {case}: {outcome} {kind} at {(t + 1) * params.dt:.2f} s")
        for t, seen, a in played[-args.last:]:  # the extra chains at the same states, with fresh noise
            many = seen[np.zeros(args.chains, dtype=np.int64)]
            guidance = build_guidance(terms, many, env.crowd.params, v_pref=policy.v_pref)
            noise = row_noise([np.random.default_rng([1, case, t, j]) for j in range(args.chains)], steps)
            extra = policy.act(many, guidance=guidance, noise=noise,
                               sampler=functools.partial(guided_chain, live_rows=args.chains)) / policy.v_pref
            spread, mean = extra.std(axis=0), extra.mean(axis=0)
            print(f"  step {t:3d}  action ({a[0]:+.2f}, {a[1]:+.2f})  {args.chains} chains: spread "
                  f"({spread[0]:.3f}, {spread[1]:.3f}), mean ({mean[0]:+.2f}, {mean[1]:+.2f})")


if __name__ == "__main__":
    main()
