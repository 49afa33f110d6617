"""How far float32 rounding carries a guided rollout: the same cases played by each guided sampler at two batch
sizes, each episode compared with the first variant's.

A guided chain kicks the action into one basin of the policy or another (docs/DESIGN.md, "What limits
guidance"), so a last-bit difference in one action can send the episode elsewhere. Prints, per variant
(sampler, batch size): success, collisions, timeouts, mean time and Frechet distance; then how many episodes
leave the robot path of the torch sampler at the first batch size by more than 1 mm, from which env step
(median), and how many leave the path of the same sampler at the first batch size. The compiled
sampler computes each row on its own, so its two batch sizes play every case alike; the torch sampler's matrix
products round differently for other batch sizes.

    python scripts/sampler_divergence.py --scenario companion --guidance companion:80 --episodes 100
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from colson import api
from colson.eval.metrics import aggregate
from colson.eval.rollouts import run_episodes
from colson.eval.social_metrics import aggregate_social
from colson.guidance import GUIDED_SAMPLERS
from colson.sim.state import SimParams


def first_departure(a, b, tol: float = 1e-3) -> int | None:
    """First env step at which two records' robot positions differ by more than tol (m), or None."""
    n = min(len(a.robot_pos), len(b.robot_pos))
    far = np.flatnonzero(np.abs(a.robot_pos[:n] - b.robot_pos[:n]).max(-1) > tol)
    if len(far):
        return int(far[0])
    return None if len(a.robot_pos) == len(b.robot_pos) else n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="qsm-a")
    parser.add_argument("--scenario", default="companion")
    parser.add_argument("--guidance", nargs="+", default=["companion:80"], help="NAME[:WEIGHT] terms")
    parser.add_argument("--split", default="val")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--batches", type=int, nargs=2, default=[256, 37], help="two batch sizes")
    args = parser.parse_args()
    torch.set_num_threads(1)
    params = SimParams.for_scenario(args.scenario)
    cases = range(args.episodes)
    variants = [(s, b) for s in GUIDED_SAMPLERS[::-1] for b in args.batches]  # torch first: the reference
    records = {}
    print(f"{args.policy} | {args.scenario} | {' '.join(args.guidance)} | {args.split} cases 0..{args.episodes - 1}")
    print(f"{'sampler':<9} {'batch':>5} {'success':>8} {'collision':>9} {'timeout':>8} {'time':>6} {'FD':>7} "
          f"{'off torch':>9} {'from step':>9} {'off own':>7}")
    for sampler, batch in variants:
        robot = api.make_policy(args.policy, tuple(args.guidance), 1, sampler)
        recs = run_episodes(robot, params, cases, split=args.split, batch_size=batch)
        records[sampler, batch] = recs
        m = aggregate(recs, params.time_limit)
        fd = aggregate_social(recs).get("frechet_distance")
        departures = [first_departure(a, b) for a, b in zip(records[variants[0]], recs)]
        left = [d for d in departures if d is not None]
        own = sum(first_departure(a, b) is not None for a, b in zip(records[sampler, args.batches[0]], recs))
        print(f"{sampler:<9} {batch:>5} {m['success_rate']:>8.1%} {m['collision_rate']:>9.1%} "
              f"{m['timeout_rate']:>8.1%} {m['nav_time']:>6.2f} {'-' if fd is None else f'{fd:.4f}':>7} "
              f"{len(left):>9} {np.median(left) if left else '-':>9} {own:>7}")


if __name__ == "__main__":
    main()
