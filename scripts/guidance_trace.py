"""Why does guidance (not) move an action? Trace the guided reverse chain at one state of a guided rollout.

Rolls the guided policy on one case for STEP env steps exactly as `colson eval --seed SEED --guided-sampler S`
plays that case (the same per-case noise; with torch, the same padded guided batch), then re-runs the chain at
that observation with the same noise on the torch sampler, whose per-step hook gives the diagnostics (equal to
the compiled chain to float32 rounding), and prints, every few denoising steps, the iterate x_k, the
clean-action estimate x0_hat, the cost J and its weighted gradient at x0_hat (first term only), the gradient the
sampler applies (all terms, taken through the noise network to x_k), their cosine, and the applied shift
sigma^g_k * grad: a negative cosine means the network's Jacobian turns the step against the cost.

    python scripts/guidance_trace.py --scenario corridor --guidance wall:100 --case 0 --step 12
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import torch

from colson import api
from colson.algos.common import obs_to_tensors
from colson.guidance import GUIDED_SAMPLERS
from colson.guidance.costs import build_guidance
from colson.guidance.rollout import GuidedDiffusionRobot, pad_rows, row_noise
from colson.policy import load_policy
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import SimParams


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="qsm-a")
    parser.add_argument("--scenario", default="corridor")
    parser.add_argument("--humans", type=int, default=None, help="default: the scenario's crowd")
    parser.add_argument("--corridor-width", type=float, default=SimParams.corridor_width, help="metres")
    parser.add_argument("--corridor-offset", type=float, default=SimParams.corridor_offset, help="metres")
    parser.add_argument("--guidance", nargs="+", default=["wall:100"], help="NAME[:WEIGHT] terms")
    parser.add_argument("--split", default="val")
    parser.add_argument("--case", type=int, default=0)
    parser.add_argument("--step", type=int, default=10, help="env steps to roll before tracing")
    parser.add_argument("--every", type=int, default=10, help="print every n-th denoising step (and the last 5)")
    parser.add_argument("--seed", type=int, default=0, help="evaluation seed, as colson eval --seed")
    parser.add_argument("--guided-sampler", choices=GUIDED_SAMPLERS, default="compiled",
                        help="sampler of the rollout, as colson eval --guided-sampler")
    args = parser.parse_args()

    torch.set_num_threads(1)
    policy = load_policy(args.policy)
    params = SimParams.for_scenario(args.scenario, args.humans, corridor_width=args.corridor_width,
                                    corridor_offset=args.corridor_offset)
    terms = api.parse_guidance(args.guidance)
    env = BatchedCrowdEnv(params, 1, split=args.split, first_case=args.case)
    obs = env.reset()
    rng = [np.random.default_rng([args.seed, args.case])]  # colson.eval.rollouts' per-case generator
    robot = GuidedDiffusionRobot(policy, terms, sampler=args.guided_sampler)
    num_steps = policy.actor.schedule.num_steps
    for t in range(args.step):
        obs, _, terminated, truncated, _ = env.step(robot.act(obs, None, env.crowd, rng))
        if terminated[0] or truncated[0]:
            raise SystemExit(f"the episode ended at step {t + 1}; choose --step <= {t}")

    noise = row_noise(rng, num_steps)
    obs, noise = pad_rows(obs, noise)  # row 0 is the traced robot
    guidance = build_guidance(terms, obs, params)
    first_cost, first_weight = guidance[0]
    sched = policy.actor.schedule
    print(f"case {args.case} step {args.step}: robot {obs.robot_pos[0].round(3)}, wall point "
          f"{obs.wall_point[0].round(3)}, terms {terms}")
    print(f"{'k':>3} {'sigma':>6} {'x_k':>15} {'x0_hat':>16} {'J':>6} {'w dJ/dx0_hat':>16} {'applied':>16} "
          f"{'cos':>5} {'shift':>16}")

    def show(j, xk, x0_hat, grad):
        if j % args.every and j >= 5:
            return
        x0 = x0_hat.clone().requires_grad_(True)
        with torch.enable_grad():
            cost = first_cost(x0, j)
            (g0,) = torch.autograd.grad(cost.sum(), x0)
        g0, g = first_weight * g0[0], grad[0]
        cos = float(g0 @ g / (g0.norm() * g.norm() + 1e-12))
        sigma = float(sched.guidance_sigmas[j])
        fmt = lambda v: np.array2string(v.numpy(), precision=3, floatmode="fixed")  # noqa: E731
        print(f"{j:3d} {sigma:6.3f} {fmt(xk[0]):>15} {fmt(x0_hat[0]):>16} {float(cost[0].detach()):6.3f} {fmt(g0):>16} "
              f"{fmt(g):>16} {cos:5.2f} {fmt(sigma * g):>16}")

    t = obs_to_tensors(obs)
    with torch.no_grad():
        guided = policy.actor.sample(t.robot, t.humans, t.mask, noise=noise, guidance=guidance,
                                     noise_scale=policy.noise_scale, on_guided_step=show)
        plain = policy.actor.sample(t.robot, t.humans, t.mask, noise=noise, noise_scale=policy.noise_scale)
    print(f"action unguided {plain[0].numpy().round(3)}, guided {guided[0].numpy().round(3)} "
          f"(|shift of the action| {math.dist(plain[0].tolist(), guided[0].tolist()):.3f})")


if __name__ == "__main__":
    main()
