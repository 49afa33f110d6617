"""Run a robot policy on a list of cases and record every episode.

A batch of cases is stepped together; finished episodes are retired from the batch (no autoreset), so each
case is played exactly once. Stochastic policies draw their noise from one generator per case, seeded by
(seed, case), which makes results independent of batch size and of how cases are split among workers.
"""

from __future__ import annotations

import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from typing import Protocol

import numpy as np

from colson.eval.records import EpisodeRecord
from colson.sim.crowd import Crowd, take
from colson.sim.scenarios import generate
from colson.sim.state import CrowdState, Observation, Outcome, SimParams


class RobotPolicy(Protocol):
    """Anything that maps a batch of observations to (B, 2) robot actions."""

    name: str

    def act(self, obs: Observation, state: CrowdState, crowd: Crowd, rngs: list[np.random.Generator]) -> np.ndarray:
        ...


class OrcaRobot:
    """CrowdNav's ORCA robot: it reads the simulator state (float64) rather than the float32 features."""

    name = "orca"

    def act(self, obs, state, crowd, rngs):
        return crowd.orca_actions(state)


class ConstantVelocityRobot:
    """Walks straight at the goal at v_pref, blind to everyone: a throughput and sanity baseline."""

    name = "constant_velocity"

    def act(self, obs, state, crowd, rngs):
        d = state.robot_goal - state.robot_pos
        n = np.linalg.norm(d, axis=1, keepdims=True)
        return d / np.maximum(n, 1e-9) * np.minimum(n / crowd.params.dt, crowd.params.robot_v_pref)


class TrainedRobot:
    """A deterministic trained policy (`colson.policy.GaussianPolicy`) as a rollout policy: obs -> velocities."""

    def __init__(self, policy, name: str | None = None):
        self.policy = policy
        self.name = name or policy.name

    def act(self, obs, state, crowd, rngs):
        return self.policy.act(obs)


def run_episodes(policy: RobotPolicy, params: SimParams, cases, split: str = "test", batch_size: int = 256,
                 seed: int = 0, progress=None) -> list[EpisodeRecord]:
    """Play each case once and return the records in case order.

    Args:
        policy: the robot policy.
        params: scenario, crowd model, visibility, number of pedestrians.
        cases: case indices within `split`.
        batch_size: cases stepped together.
        seed: seeds each case's noise generator with (seed, case).
        progress: optional callable(n_finished) for progress bars.
    """
    cases = [int(c) for c in cases]
    crowd = Crowd(params)
    records: dict[int, EpisodeRecord] = {}
    for start in range(0, len(cases), batch_size):
        chunk = cases[start:start + batch_size]
        for rec in _run_chunk(policy, crowd, chunk, split, seed):
            records[rec.case] = rec
            if progress is not None:
                progress(1)
    return [records[c] for c in cases]


def _run_chunk(policy, crowd: Crowd, cases: list[int], split: str, seed: int) -> list[EpisodeRecord]:
    p = crowd.params
    episodes = [generate(p, split, c) for c in cases]
    state = crowd.initial_state(episodes, np.array(cases), p.num_humans)
    rngs = [np.random.default_rng([seed, c]) for c in cases]
    n_real = [len(e.human_pos) for e in episodes]
    rows = np.arange(len(cases))  # original row of each live row
    traj_robot = [[state.robot_pos[b].copy()] for b in range(len(cases))]
    traj_hpos = [[state.human_pos[b].copy()] for b in range(len(cases))]
    traj_hvel = [[state.human_vel[b].copy()] for b in range(len(cases))]
    vel, rew, dmin = ([[] for _ in cases] for _ in range(3))
    danger = [[] for _ in cases]
    out_records = []
    while len(rows):
        obs = crowd.observe(state)
        actions = policy.act(obs, state, crowd, [rngs[r] for r in rows])
        so = crowd.step(state, actions)
        for j, r in enumerate(rows):
            traj_robot[r].append(state.robot_pos[j].copy())
            traj_hpos[r].append(state.human_pos[j].copy())
            traj_hvel[r].append(state.human_vel[j].copy())
            vel[r].append(so.robot_step_vel[j].copy())
            rew[r].append(so.reward[j])
            dmin[r].append(so.dmin[j])
            danger[r].append(so.danger[j])
        ended = so.outcome != Outcome.RUNNING
        for j in np.nonzero(ended)[0]:
            r = rows[j]
            n = n_real[r]
            e = episodes[r]
            out_records.append(EpisodeRecord(
                case=cases[r], outcome=int(so.outcome[j]), collision_kind=int(so.collision_kind[j]),
                time=float(state.time[j]), rewards=np.array(rew[r]), robot_pos=np.array(traj_robot[r]),
                robot_vel=np.array(vel[r]), human_pos=np.array(traj_hpos[r])[:, :n],
                human_vel=np.array(traj_hvel[r])[:, :n], dmin=np.array(dmin[r]), goal=e.robot_goal.copy(),
                human_goal=e.human_goal.copy(), dt=p.dt, robot_radius=p.robot_radius, human_radius=p.human_radius,
                v_pref=p.robot_v_pref, discount=p.discount, wall_polygons=crowd.walls.polygons, target=e.target,
                danger=np.array(danger[r], bool)))
        if ended.any():
            keep = np.nonzero(~ended)[0]
            state = take(state, keep)
            rows = rows[keep]
    return out_records


def evaluate(policy_factory, params: SimParams, cases, split: str = "test", batch_size: int = 256, seed: int = 0,
             workers: int = 1, progress=None) -> tuple[list[EpisodeRecord], float]:
    """Like run_episodes, optionally over worker processes; returns (records, wall seconds).

    `policy_factory` is a picklable zero-argument callable building the policy inside each worker.
    """
    cases = list(cases)
    t0 = time.perf_counter()
    if workers <= 1:
        records = run_episodes(policy_factory(), params, cases, split, batch_size, seed, progress)
    else:
        parts = [cases[i::workers] for i in range(workers)]
        # spawn, not fork: the kernels' thread pool (OpenMP) must not be forked
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_worker, policy_factory, params, part, split, batch_size, seed) for part in parts]
            done = {}
            for f in futures:
                for rec in f.result():
                    done[rec.case] = rec
                    if progress is not None:
                        progress(1)
        records = [done[c] for c in cases]
    return records, time.perf_counter() - t0


def _worker(policy_factory, params, cases, split, batch_size, seed):
    import numba

    numba.set_num_threads(1)  # one process per core already
    return run_episodes(policy_factory(), params, cases, split, batch_size, seed)
