"""Simulator throughput: env steps per second of BatchedCrowdEnv, autoreset included.

Cases: B in {1, 64, 256, 1024}, N in {5, 10, 20}, ORCA or social-force pedestrians, the ORCA robot or a
constant-velocity robot. The baseline, measured in the same run, is a CrowdNav-style loop: one Python env,
one RVO2 (pyrvo) simulator per pedestrian updated and stepped every step, as CrowdNav's `policy/orca.py`
does; its ratio is printed beside each ORCA row with a constant-velocity robot. Compilation is warmed up
and excluded.

    python benchmarks/sim_throughput.py [--batch 256 1024] [--humans 5 20] [--human-model orca]
                                        [--robot constant_velocity] [--seconds 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np

from colson.eval.rollouts import ConstantVelocityRobot
from colson.sim.env import BatchedCrowdEnv
from colson.sim.scenarios import generate
from colson.sim.state import SimParams


def bench_batched(params: SimParams, batch: int, robot: str, seconds: float) -> float:
    env = BatchedCrowdEnv(params, batch, seed=0)
    env.reset()
    cv = ConstantVelocityRobot()

    def actions():
        if robot == "orca":
            return env.orca_actions()
        return cv.act(None, env.state, env.crowd, None)

    for _ in range(5):  # warm-up: compilation and caches
        env.step(actions())
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            env.step(actions())
        steps += 10
    return steps * batch / (time.perf_counter() - t0)


def bench_crowdnav_style(params: SimParams, seconds: float) -> float | None:
    """One env in Python with a pyrvo simulator per pedestrian (CrowdNav's decentralised ORCA)."""
    try:
        import pyrvo
    except ImportError:
        return None
    p, o = params, params.orca
    steps = 0
    case = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        e = generate(p, "train", case)
        case += 1
        hp, hv, hg = e.human_pos.copy(), np.zeros_like(e.human_pos), e.human_goal
        rp, rv, rg = e.robot_pos.copy(), np.zeros(2), e.robot_goal
        n = len(hp)
        sims = [None] * n
        for _ in range(int(p.time_limit / p.dt)):
            others_p = list(hp) + [rp]
            others_v = list(hv) + [rv]
            new_v = np.empty_like(hv)
            for i in range(n):
                if sims[i] is None:
                    sims[i] = pyrvo.RVOSimulator(p.dt, o.neighbor_dist, o.max_neighbors, o.time_horizon,
                                                 o.time_horizon_obst, p.human_radius, 1.0)
                    for _ in range(n + 1):
                        sims[i].add_agent((0.0, 0.0))
                sim = sims[i]
                order = [i] + [j for j in range(n + 1) if j != i]
                for k, j in enumerate(order):
                    sim.set_agent_position(k, tuple(map(float, others_p[j])))
                    sim.set_agent_velocity(k, tuple(map(float, others_v[j])))
                    sim.set_agent_radius(k, p.human_radius + o.radius_margin)
                    sim.set_agent_pref_velocity(k, (0.0, 0.0))
                g = hg[i] - hp[i]
                s = math.hypot(*g)
                g = g / s if s > 1 else g
                sim.set_agent_pref_velocity(0, tuple(map(float, g)))
                sim.do_step()
                v = sim.get_agent_velocity(0)
                new_v[i] = (v.x, v.y)
            d = rg - rp
            a = d / max(math.hypot(*d), 1e-9)
            done = False
            for i in range(n):  # CrowdNav's collision loop
                rel = hp[i] - rp
                end = rel + (hv[i] - a) * p.dt
                seg = end - rel
                u = np.clip(-(rel @ seg) / max(seg @ seg, 1e-12), 0, 1)
                if np.linalg.norm(rel + u * seg) - 2 * p.human_radius < 0:
                    done = True
                    break
            rp = rp + a * p.dt
            rv = a
            hp = hp + new_v * p.dt
            hv = new_v
            steps += 1
            if done or np.linalg.norm(rp - rg) < p.robot_radius:
                break
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 256, 1024])
    ap.add_argument("--humans", type=int, nargs="+", default=[5, 10, 20])
    ap.add_argument("--human-model", nargs="+", default=["orca", "sf"], choices=["orca", "sf"])
    ap.add_argument("--robot", nargs="+", default=["constant_velocity", "orca"], choices=["constant_velocity", "orca"])
    ap.add_argument("--seconds", type=float, default=1.5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"
    rows = []
    for n in args.humans:
        baseline = None
        for hm in args.human_model:
            params = SimParams(num_humans=n, human_model=hm)
            if hm == "orca" and "constant_velocity" in args.robot:
                baseline = bench_crowdnav_style(params, args.seconds)
                if baseline:
                    print(f"baseline crowdnav-style N={n:<2} orca: {baseline:>12,.0f} env steps/s "
                          "(1 env, Python + RVO2)")
            for robot in args.robot:
                for b in args.batch:
                    sps = bench_batched(params, b, robot, args.seconds)
                    ratio = f" = {sps / baseline:6.1f}x crowdnav-style" if baseline and hm == "orca" else ""
                    print(f"step B={b:<5} N={n:<2} {hm:<4} robot={robot:<17} {sps:>12,.0f} env steps/s{ratio}"
                          f" ({machine})", flush=True)
                    rows.append({"humans": n, "batch": b, "human_model": hm, "robot_policy": robot,
                                 "steps_per_s": sps, "baseline_steps_per_s": baseline if hm == "orca" else None})
    if args.json:
        from colson.io import atomic_write_json

        atomic_write_json(args.json, rows)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
