"""ORCA velocity computations per second: colson's njit kernel vs the RVO2 C++ library (pyrvo).

Both run the same circle-crossing scenes (CrowdNav settings: dt 0.25, neighbor_dist 10, max_neighbors 10,
horizons 5, radius 0.31, unit speed) for 40 steps each. colson is timed from inside an njit loop, the way
the simulator calls it; pyrvo is timed on `do_step` alone (no Python per agent), so the ratio favours
pyrvo. Compilation is warmed up and excluded.

    PYTHONPATH=src python benchmarks/bench_orca.py
"""

from __future__ import annotations

import os
import time

import numba
import numpy as np

from colson.sim.orca import OrcaConstants, OrcaWork, build_obstacles, orca_velocity

DT, NEIGHBOR_DIST, MAX_NEIGHBORS, HORIZON, HORIZON_OBST = 0.25, 10.0, 10, 5.0, 5.0
RADIUS, STEPS = 0.31, 40


def scenes(n: int, count: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Starts on a 4 m circle with noise and antipodal goals, (count, n, 2) each, float32 values."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, 2 * np.pi, (count, n))
    start = 4.0 * np.stack([np.cos(angle), np.sin(angle)], -1) + rng.uniform(-0.5, 0.5, (count, n, 2))
    start = start.astype(np.float32).astype(np.float64)
    return start, -start


@numba.njit(cache=True)
def _run_colson(starts, goals, obstacles, orca, agent_radius):
    # Settings arrive as runtime values, as in the simulator (module constants would be compiled in).
    count, n = starts.shape[0], starts.shape[1]
    size = obstacles.point.shape[0] + orca.max_neighbors
    work = OrcaWork(np.empty((2 * size, 4), np.float32), np.empty(size, np.int64), np.empty(size, np.float32))
    radius = np.full(n, agent_radius)
    vel = np.zeros((n, 2))
    new = np.zeros((n, 2))
    calls = 0
    for c in range(count):
        pos = starts[c].copy()
        vel[:] = 0.0
        for _ in range(STEPS):
            for i in range(n):
                gx, gy = goals[c, i, 0] - pos[i, 0], goals[c, i, 1] - pos[i, 1]
                norm = np.sqrt(gx * gx + gy * gy)
                if norm > 1.0:
                    gx, gy = gx / norm, gy / norm
                new[i, 0], new[i, 1] = orca_velocity(i, pos, vel, radius, n, gx, gy, 1.0, obstacles, orca, work)
                calls += 1
            for i in range(n):
                vel[i, 0], vel[i, 1] = new[i, 0], new[i, 1]
                pos[i, 0] += new[i, 0] * orca.dt
                pos[i, 1] += new[i, 1] * orca.dt
    return calls


def run_colson(starts, goals, obstacles) -> float:
    orca = OrcaConstants(neighbor_dist=NEIGHBOR_DIST, max_neighbors=MAX_NEIGHBORS, time_horizon=HORIZON,
                         time_horizon_obst=HORIZON_OBST, dt=DT)
    args = (obstacles, orca, RADIUS)
    _run_colson(starts[:1], goals[:1], *args)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        calls = _run_colson(starts, goals, *args)
        best = min(best, time.perf_counter() - t0)
    return calls / best


def run_pyrvo(starts, goals) -> float:
    import pyrvo

    elapsed, calls = 0.0, 0
    for c in range(starts.shape[0]):
        sim = pyrvo.RVOSimulator(DT, NEIGHBOR_DIST, MAX_NEIGHBORS, HORIZON, HORIZON_OBST, RADIUS, 1.0)
        n = starts.shape[1]
        for i in range(n):
            sim.add_agent(tuple(starts[c, i]))
        for _ in range(STEPS):
            for i in range(n):
                p = sim.get_agent_position(i).to_tuple()
                g = goals[c, i] - p
                norm = np.hypot(*g)
                sim.set_agent_pref_velocity(i, tuple(g / norm if norm > 1 else g))
            t0 = time.perf_counter()
            sim.do_step()
            elapsed += time.perf_counter() - t0
            calls += n
    return calls / elapsed


def main() -> None:
    obstacles = build_obstacles(())
    machine = f"cpu: {os.cpu_count()} cores"
    for n in (6, 21):
        starts, goals = scenes(n, 2000 if n == 6 else 500)
        ours = run_colson(starts, goals, obstacles)
        try:
            ref = run_pyrvo(starts[:200], goals[:200])
            ratio = f" = {ours / ref:.1f}x pyrvo do_step ({ref / 1e6:.2f} M/s)"
        except ImportError:
            ratio = " (pyrvo not installed)"
        print(f"orca_velocity n={n}: {ours / 1e6:.2f} M calls/s, {1e9 / ours:.0f} ns/call{ratio} ({machine})")


if __name__ == "__main__":
    main()
