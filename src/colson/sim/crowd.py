"""The crowd simulator: initial state, step and observation over a batch.

`Crowd` holds only what never changes within a run (parameters, walls, ORCA's obstacle structure, and the
kernels' named groups built from them once); `CrowdState` holds everything that does, and `Crowd` keeps no
state of its own. `Crowd.step` composes the kernels in CrowdNav's order: pedestrian velocities from the state
at the start of the step, then reward and outcome (timeout, collision, success, discomfort), then integration.
It advances the state it is given in place rather than returning a new one: fresh arrays for the seven it changes
would add about 6 us to a 20-30 us step at B = 1 (nothing at large B), and the batched envs and evaluation never
look back. Callers that need the old state keep `state.copy()`. Autoreset is not done here: `BatchedCrowdEnv`
resets ended environments in the same step (see env.py), evaluation instead retires them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

from colson.sim import kernels
from colson.sim.kernels import crowd_arrays, sim_constants
from colson.sim.orca import build_obstacles, orca_constants, orca_work
from colson.sim.scenarios import Episode, scenario_walls
from colson.sim.social_force import sf_constants
from colson.sim.state import CrowdState, Observation, SimParams, Walls, heading_feature


PARALLEL_MIN_BATCH = 32
"""Batches at least this large step their pedestrians on all numba threads."""


@dataclass
class StepOut:
    """What one step returns besides the new state; every array has a leading batch axis B."""

    reward: np.ndarray  # (B,) float64
    outcome: np.ndarray  # (B,) int8 Outcome; RUNNING when the episode goes on
    collision_kind: np.ndarray  # (B,) int8 CollisionKind
    dmin: np.ndarray  # (B,) float64 closest swept surface distance to a pedestrian this step (m)
    danger: np.ndarray  # (B,) bool: the discomfort branch applied
    robot_step_vel: np.ndarray  # (B, 2) float64 world-frame velocity the robot executed

    @property
    def terminated(self) -> np.ndarray:
        return (self.outcome == kernels.SUCCESS) | (self.outcome == kernels.COLLISION)

    @property
    def truncated(self) -> np.ndarray:
        return self.outcome == kernels.TIMEOUT


class Crowd:
    """Static part of a simulation: parameters, walls and the named groups the kernels take.

    Attributes:
        params: the `SimParams`.
        walls: the `Walls` (the scenario's unless given).
        segments: (S, 2, 2) float64 wall edges, `walls.segments`.
        obstacles: `ObstacleArrays`, RVO2's obstacles built from `walls.polygons`.
        sim_consts: `SimConstants` of `params`.
        orca_consts: `OrcaConstants` of `params.orca` and dt.
        sf_consts: `SocialForceConstants` of `params.social_force` and dt.
    """

    def __init__(self, params: SimParams, walls: Walls | None = None):
        self.params = params
        self.walls = scenario_walls(params) if walls is None else walls
        self.segments = self.walls.segments
        self.obstacles = build_obstacles(self.walls.polygons)
        self.sim_consts = sim_constants(params)
        self.orca_consts = orca_constants(params.orca, params.dt)
        self.sf_consts = sf_constants(params.social_force, params.dt)
        # the groups as the kernels take them, plain tuples (see kernels.py)
        self._sim, self._orca, self._sf = tuple(self.sim_consts), tuple(self.orca_consts), tuple(self.sf_consts)
        self._obstacles = tuple(self.obstacles)
        self._work = tuple(orca_work(len(self.obstacles.point), params.orca.max_neighbors))

    # ---------------------------------------------------------------- state
    def initial_state(self, episodes: list[Episode], cases: np.ndarray, num_slots: int | None = None) -> CrowdState:
        """Stack generated episodes into a batch; pedestrian slots are padded to `num_slots` and masked."""
        B = len(episodes)
        N = max([len(e.human_pos) for e in episodes] + [num_slots or 0])
        state = CrowdState(
            robot_pos=np.zeros((B, 2)), robot_vel=np.zeros((B, 2)),
            robot_theta=np.full(B, math.pi / 2), robot_goal=np.zeros((B, 2)),
            human_pos=np.zeros((B, N, 2)), human_vel=np.zeros((B, N, 2)), human_goal=np.zeros((B, N, 2)),
            human_mask=np.zeros((B, N), bool), human_speed=np.zeros((B, N)), time=np.zeros(B),
            case=np.asarray(cases, np.int64).copy(),
            target=np.full(B, -1, np.int64), target_prev_pos=np.full((B, 2), np.nan))
        for b, e in enumerate(episodes):
            write_episode(state, b, e)
        return state

    # ---------------------------------------------------------------- step
    def step(self, state: CrowdState, actions: np.ndarray) -> StepOut:
        """Advance every environment of `state` by one step, in place. `actions` (B, 2) as in SimParams.kinematics.

        `state`'s arrays are overwritten with the next state (see the module docstring for why); the returned
        StepOut holds what the step produced besides it. Holonomic actions are world-frame velocities (m/s),
        bounded by v_pref as SimParams.holonomic_limit says (radially, or each component); unicycle actions are
        (speed, heading change), clipped to [-v_pref, v_pref] and [-max_rotation, max_rotation].
        """
        p = self.params
        B = state.batch_size
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (B, 2):
            raise ValueError(f"actions must have shape ({B}, 2); got {actions.shape}")
        holonomic = p.kinematics == "holonomic"
        clipped = np.empty((B, 2))
        kernels.clip_actions(actions, p.robot_v_pref, p.max_rotation, holonomic, p.holonomic_limit == "box", clipped)
        step_vel = np.empty((B, 2))
        new_theta = np.empty(B)
        kernels.robot_velocity(clipped, state.robot_theta, holonomic, step_vel, new_theta)

        crowd = crowd_arrays(state)
        new_hvel = np.empty_like(state.human_vel)
        groups = (crowd, self._sim, self._orca, self._sf, self._obstacles, self.segments)
        threads = numba.get_num_threads() if B >= PARALLEL_MIN_BATCH else 1  # the call alone costs 1 us
        if threads > 1:
            kernels.human_velocities_parallel(*groups, threads, new_hvel)
        else:  # a parallel region costs more than it saves on a few environments
            kernels.human_velocities(0, B, *groups, new_hvel)

        reward = np.empty(B)
        outcome = np.empty(B, np.int8)
        kind = np.empty(B, np.int8)
        dmin = np.empty(B)
        danger = np.empty(B, bool)
        kernels.reward_and_outcome(crowd, step_vel, self.segments, self._sim, reward, outcome, kind, dmin, danger)
        kernels.transition(crowd, step_vel, new_theta, new_hvel, self.sim_consts.dt)
        return StepOut(reward, outcome, kind, dmin, danger, step_vel)

    # ---------------------------------------------------------------- observation and the ORCA robot
    def observe(self, state: CrowdState) -> Observation:
        B, N = state.batch_size, state.num_slots
        robot = np.empty((B, 5))
        humans = np.empty((B, N, 4))
        wall = np.empty((B, 2))
        kernels.observe(crowd_arrays(state), self.segments, robot, humans, wall)
        if self.params.kinematics != "holonomic":
            robot[:, 4] = heading_feature(robot[:, 4], robot[:, 0], robot[:, 1], self.params.kinematics)
        return Observation(robot=robot.astype(np.float32), humans=humans.astype(np.float32),
                           mask=state.human_mask.copy(), robot_pos=state.robot_pos.copy(), wall_point=wall,
                           target_prev_pos=state.target_prev_pos.copy())

    def orca_actions(self, state: CrowdState) -> np.ndarray:
        """(B, 2) velocities the ORCA robot would take now (holonomic; a unicycle robot gets speed and turn)."""
        p = self.params
        out = np.empty((state.batch_size, 2))
        kernels.orca_robot_actions(crowd_arrays(state), self._sim, self._orca, self._obstacles, self._work, out)
        if p.kinematics == "unicycle":
            heading = np.arctan2(out[:, 1], out[:, 0])
            turn = (heading - state.robot_theta + np.pi) % (2 * np.pi) - np.pi
            out = np.stack([np.hypot(out[:, 0], out[:, 1]), np.clip(turn, -p.max_rotation, p.max_rotation)], 1)
        return out


def write_episode(state: CrowdState, b: int, e: Episode) -> None:
    """Put a freshly generated episode into row b (the masked select of an autoreset)."""
    n = len(e.human_pos)
    state.robot_pos[b] = e.robot_pos
    state.robot_goal[b] = e.robot_goal
    state.robot_vel[b] = 0.0
    state.robot_theta[b] = math.pi / 2
    state.human_pos[b] = 0.0
    state.human_vel[b] = 0.0
    state.human_goal[b] = 0.0
    state.human_mask[b] = False
    state.human_pos[b, :n] = e.human_pos
    state.human_goal[b, :n] = e.human_goal
    state.human_mask[b, :n] = True
    state.human_speed[b] = 0.0
    state.human_speed[b, :n] = e.human_speed
    state.time[b] = 0.0
    state.target[b] = e.target
    state.target_prev_pos[b] = e.human_pos[e.target] if e.target >= 0 else np.nan


def take(state: CrowdState, index: np.ndarray) -> CrowdState:
    """Rows `index` of a state (a copy), used to drop finished episodes from an evaluation batch."""
    return CrowdState(**{f.name: getattr(state, f.name)[index] for f in fields(state)})
