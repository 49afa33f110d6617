"""The controller behind the ROS 2 node: latest inputs in, one holonomic velocity command out; no rclpy import.

Keeping it free of ROS lets the tests drive it with plain numbers, and keeps the node a thin shell of
subscriptions, a timer and a publisher.

Per control step (every `period` seconds, the simulator's dt of 0.25 s by default):

1. Stop (zero command, with the reason) when the latest odometry, pedestrians or goal was refused (NaN,
   infinite or beyond its bound; see `colson_ros2.conversions`), when odometry or pedestrians are missing or
   older than `stale_timeout`, when there is no goal, or once the goal is within `goal_tolerance` (latched
   until a new goal arrives, as an episode ends at success). A refusal lasts until a valid message of the
   same input arrives, which resumes navigation by itself.
2. Turn the scene into the policy frame (see `colson_ros2.conversions`) and build the observation exactly as
   the simulator does: goal and pedestrians relative to the robot, pedestrian velocities relative to the
   robot's, the nearest wall point, the companion target's position one step ago.
3. Sample the policy (with guidance when a weight is positive), turn the velocity back into the world frame,
   bound its speed by `v_pref` and express it in the body frame for cmd_vel. A non-finite policy output
   stops the robot (status non_finite_action): the last guard, should a finite input still overflow it.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from colson.guidance import GUIDED_SAMPLERS, check_samples
from colson_ros2.conversions import (MAX_SPEED, InvalidInput, RobotState, checked, checked_array,
                                     checked_points, clip_speed, estimate_velocities, goal_frame_angle,
                                     nearest_wall_point, rotate, world_to_body)

HOLONOMIC_HEADING = math.pi / 2
"""Heading feature given to the policy. The simulator's holonomic robot never turns (it keeps its initial
heading pi/2), so a holonomic policy has only ever seen this value, whatever the real robot's yaw."""
STATUSES = ("ok", "invalid_odometry", "no_odometry", "stale_odometry", "invalid_pedestrians", "no_pedestrians",
            "stale_pedestrians", "invalid_goal", "no_goal", "goal_reached", "non_finite_action")
"""Every status of a `Command`, the stop conditions in the order they are checked."""
REQUIRED_INPUTS = ("odometry", "pedestrians", "goal")
"""Inputs without which the robot stops; a refused message of one stops it too (status invalid_<input>)."""
OPTIONAL_INPUTS = ("walls", "companion")
"""Inputs the robot does without; a refused message of one is dropped and the last valid value stands."""


@dataclass
class NavigatorConfig:
    """Node parameters that shape the command (topics live in the node)."""

    policy: str = "qsm-a"
    """Shipped policy name (qsm-a, qsm) or path of a .safetensors checkpoint; holonomic diffusion policies only."""
    v_pref: float = 1.0
    """Speed bound (m/s) of the command; the policy's own bound (its training v_pref) applies as well."""
    wall_weight: float = 0.0
    """Weight of the wall guidance term (0 = off); needs walls."""
    companion_weight: float = 0.0
    """Weight of the companion guidance term (0 = off); needs a companion target."""
    period: float = 0.25
    """Control period (s); the simulator's dt, which the policies were trained at."""
    stale_timeout: float = 0.5
    """Inputs older than this (s) stop the robot."""
    goal_tolerance: float = 0.3
    """Distance (m) at which the goal counts as reached (the simulator's: the robot radius)."""
    max_pedestrian_speed: float = 2.0
    """Gate (m/s) of the frame-to-frame matching that estimates pedestrian velocities."""
    align_to_goal: bool = True
    """Turn the scene so that the goal lies along +y, as in every training episode."""
    seed: int = 0
    """Seed of the sampling noise."""
    torch_threads: int = 1
    """Torch intra-op threads."""
    guided_sampler: str = "compiled"
    """compiled (one numba call per action, ~3 ms with guidance) or torch (autograd, ~90 ms); see
    `colson.guidance.rollout.GuidedDiffusionRobot`."""
    guidance_samples: int = 1
    """Guided chains per action, the one of lowest weighted guidance cost executed (1: the paper's sampler)."""

    def __post_init__(self) -> None:
        for name in ("v_pref", "period", "stale_timeout", "goal_tolerance", "max_pedestrian_speed"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0; got {value!r}")
        for name in ("wall_weight", "companion_weight"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0 (0 turns the term off); got {value!r}")
        if not (isinstance(self.torch_threads, int) and self.torch_threads >= 1):
            raise ValueError(f"torch_threads must be an integer >= 1; got {self.torch_threads!r}")
        if self.guided_sampler not in GUIDED_SAMPLERS:
            raise ValueError(f"guided_sampler must be one of {', '.join(GUIDED_SAMPLERS)}; got {self.guided_sampler!r}")
        check_samples(self.guidance_samples)

    @property
    def guidance(self) -> tuple[str, ...]:
        """Terms in the NAME:WEIGHT form of `colson.api.parse_guidance`, zero weights left out."""
        terms = (("wall", self.wall_weight), ("companion", self.companion_weight))
        return tuple(f"{name}:{w!r}" for name, w in terms if w > 0)


class Command(NamedTuple):
    """One control step's output."""

    vx: float
    """Body frame, forward (m/s)."""
    vy: float
    """Body frame, left (m/s)."""
    status: str
    """One of STATUSES; anything but "ok" comes with a zero command."""
    reason: str = ""
    """What was wrong, where the status alone does not say: the refused field and value, or the action."""

    def status_line(self) -> str:
        """The status with its reason, e.g. ``invalid_goal: pose.position.x is nan, not a finite number``."""
        return f"{self.status}: {self.reason}" if self.reason else self.status


class _Crowd(NamedTuple):
    """What a rollout policy reads from the simulator: only its parameters (dt, robot radius) for guidance."""

    params: object


def load_robot(cfg: NavigatorConfig):
    """The rollout policy and the simulator parameters it was trained with, control period applied.

    Raises:
        ValueError: a built-in policy (they need the simulator's state) or a unicycle policy.
        FileNotFoundError: an unknown name or a missing checkpoint.
    """
    from colson import api

    if cfg.policy in api.BUILTIN_POLICIES:
        raise ValueError(f"{cfg.policy!r} needs the simulator's state; the node runs diffusion policies: a shipped "
                         f"name or a .safetensors checkpoint path")
    robot = api.make_policy(cfg.policy, cfg.guidance, cfg.torch_threads, cfg.guided_sampler, cfg.guidance_samples)
    sim = robot.policy.config.sim
    if sim.kinematics != "holonomic":
        raise ValueError(f"{cfg.policy!r} was trained with {sim.kinematics} kinematics; the node commands a "
                         f"holonomic base (vx, vy)")
    return robot, sim.replace(dt=float(cfg.period))


def policy_observation(robot: RobotState, goal, human_pos, human_vel, wall_point, target_prev, angle: float):
    """One-row observation in the policy frame, with the simulator's feature layout.

    Args:
        robot: world-frame pose and velocity.
        goal: (2,) world frame.
        human_pos, human_vel: (N, 2) world frame.
        wall_point: (2,) nearest wall point, world frame; NaN without walls.
        target_prev: (2,) companion target one step ago, world frame; NaN without a target.
        angle: world -> policy frame rotation (`goal_frame_angle`).

    Returns:
        `colson.sim.state.Observation` with B = 1.
    """
    # act_one() takes no wall point or companion target, so guidance needs the observation itself.
    from colson.policy import world_observation

    p = rotate((robot.px, robot.py), angle)  # (2,)
    v = rotate((robot.vx, robot.vy), angle)
    hp = rotate(np.asarray(human_pos, float).reshape(-1, 2), angle)  # (N, 2)
    hv = rotate(np.asarray(human_vel, float).reshape(-1, 2), angle)
    return world_observation((*p, *v, *rotate(goal, angle), HOLONOMIC_HEADING), np.concatenate([hp, hv], axis=-1),
                             rotate(wall_point, angle), rotate(target_prev, angle))


class Navigator:
    """Holds the latest inputs and turns them into commands.

    Args:
        cfg: the parameters.
        robot: a rollout policy (`act(obs, state, crowd, rngs)`); built from `cfg.policy` when None.
        sim: the simulator parameters that guidance reads (dt, robot radius); taken with `robot` when None.
    """

    def __init__(self, cfg: NavigatorConfig, robot=None, sim=None):
        self.cfg = cfg
        if robot is None:
            robot, sim = load_robot(cfg)
        self.robot = robot
        self._crowd = _Crowd(sim)
        self._rng = np.random.default_rng(cfg.seed)
        self._state: RobotState | None = None
        self._state_t = -math.inf
        self._peds = np.zeros((0, 2))
        self._ped_vel = np.zeros((0, 2))
        self._ped_t = -math.inf
        self._ped_clock: float | None = None
        self._goal: np.ndarray | None = None
        self._angle: float | None = None
        self._reached = False
        self._walls = np.zeros((0, 2, 2))
        self._target: np.ndarray | None = None
        self._target_t = -math.inf
        self._target_last_step: np.ndarray | None = None
        self._refused: dict[str, str] = {}  # required input -> why its latest message was refused

    def refuse(self, source: str, reason: str) -> None:
        """Record that the latest message of `source` was refused (its conversion raised `InvalidInput`, say).

        A required input stops the robot with status invalid_<source> until a valid message of it arrives;
        the last valid value of an optional input stands, so nothing is recorded for one.

        Args:
            source: one of REQUIRED_INPUTS or OPTIONAL_INPUTS.
            reason: what was wrong, reported as the command's `reason`.
        """
        if source not in REQUIRED_INPUTS + OPTIONAL_INPUTS:
            raise ValueError(f"source must be one of {', '.join(REQUIRED_INPUTS + OPTIONAL_INPUTS)}; got {source!r}")
        if source in REQUIRED_INPUTS:
            self._refused[source] = reason

    @contextmanager
    def _checking(self, source: str):
        """Refuse `source` on an `InvalidInput` raised inside (and re-raise it); clear its refusal otherwise."""
        try:
            yield
        except InvalidInput as exc:
            self.refuse(source, str(exc))
            raise
        self._refused.pop(source, None)

    def update_robot(self, state: RobotState, now: float) -> None:
        """Latest odometry, received at `now` (s).

        Raises:
            InvalidInput: a non-finite value, a position farther than MAX_COORDINATE from the origin or a velocity
                component beyond MAX_SPEED (see `colson_ros2.conversions`); the robot stops (invalid_odometry)
                until valid odometry arrives.
        """
        with self._checking("odometry"):
            px, py = checked_points("robot position", (state.px, state.py))
            vx, vy = checked_array("robot velocity", (state.vx, state.vy), MAX_SPEED, "m/s")
            yaw = checked("robot yaw", state.yaw, unit="rad")
        self._state, self._state_t = RobotState(float(px), float(py), float(vx), float(vy), yaw), now

    def update_pedestrians(self, positions, now: float, stamp: float | None = None) -> None:
        """Latest detections (N, 2), world frame; velocities come from the previous message.

        Args:
            positions: (N, 2).
            now: receipt time (s), for staleness.
            stamp: the message's own time (s) if set; differences of stamps are truer than of receipt times.

        Raises:
            InvalidInput: a coordinate NaN or infinite, or a position farther than MAX_COORDINATE from the origin;
                the robot stops (invalid_pedestrians) until a valid message arrives, whose velocities are then
                differenced against the last valid one.
        """
        with self._checking("pedestrians"):
            positions = checked_points("pedestrians", np.reshape(positions, (-1, 2)))  # a copy
        clock = now if stamp is None else stamp
        if self._ped_clock is not None:
            dt = clock - self._ped_clock
            if dt <= 1e-6:  # a repeated message: fresh, but nothing to difference
                self._ped_t = now
                return
            self._ped_vel = estimate_velocities(self._peds, positions, dt, self.cfg.max_pedestrian_speed)
        else:
            self._ped_vel = np.zeros_like(positions)
        self._peds, self._ped_t, self._ped_clock = positions, now, clock

    def set_goal(self, goal) -> None:
        """A goal (2,), world frame; the same goal again changes nothing (publishers may repeat it) but ends a
        refusal.

        Raises:
            InvalidInput: a coordinate NaN or infinite, or a goal farther than MAX_COORDINATE from the origin; the
                robot stops (invalid_goal) until a valid goal arrives, rather than drive on to the goal this one
                was meant to replace.
        """
        with self._checking("goal"):
            goal = checked_points("goal", np.reshape(goal, 2))
        if self._goal is not None and np.allclose(goal, self._goal, rtol=0, atol=1e-6):
            return
        self._goal, self._angle, self._reached = goal, None, False

    def set_walls(self, segments) -> None:
        """Static wall segments (S, 2, 2), world frame.

        Raises:
            InvalidInput: a coordinate NaN or infinite, or an end farther than MAX_COORDINATE from the origin;
                the previous walls stand.
        """
        self._walls = checked_points("walls", np.reshape(segments, (-1, 2, 2)))

    def update_companion(self, position, now: float) -> None:
        """Latest position (2,) of the pedestrian to accompany, world frame.

        Raises:
            InvalidInput: a coordinate NaN or infinite, or a point farther than MAX_COORDINATE from the origin;
                the previous target stands until it is stale, as when the target is lost.
        """
        self._target, self._target_t = checked_points("companion target", np.reshape(position, 2)), now

    def status(self, now: float) -> str:
        """Why the robot would stop now ("ok" when it would not)."""
        return self._check(now).status

    def _check(self, now: float) -> Command:
        """The first stop condition, in the order of STATUSES, that holds now, as a zero command ("ok": none)."""
        refused, timeout = self._refused, self.cfg.stale_timeout
        conditions = (("invalid_odometry", "odometry" in refused), ("no_odometry", self._state is None),
                      ("stale_odometry", now - self._state_t > timeout),
                      ("invalid_pedestrians", "pedestrians" in refused), ("no_pedestrians", self._ped_clock is None),
                      ("stale_pedestrians", now - self._ped_t > timeout),
                      ("invalid_goal", "goal" in refused), ("no_goal", self._goal is None))
        for status, holds in conditions:
            if holds:
                return Command(0.0, 0.0, status, refused.get(status.removeprefix("invalid_"), ""))
        if self._reached or math.dist((self._state.px, self._state.py), self._goal) <= self.cfg.goal_tolerance:
            self._reached = True
            return Command(0.0, 0.0, "goal_reached")
        return Command(0.0, 0.0, "ok")

    def step(self, now: float) -> Command:
        """One control step at time `now` (s); its command is always finite."""
        stop = self._check(now)
        target_prev = self._companion_prev(now)
        if stop.status != "ok":
            return stop
        s = self._state
        p = np.array([s.px, s.py])
        if self._angle is None:  # fixed per goal, like an episode's frame
            self._angle = goal_frame_angle(p, self._goal) if self.cfg.align_to_goal else 0.0
        obs = policy_observation(s, self._goal, self._peds, self._ped_vel, nearest_wall_point(p, self._walls),
                                 target_prev, self._angle)
        v_policy = np.asarray(self.robot.act(obs, None, self._crowd, [self._rng]), dtype=np.float64)[0]  # (2,)
        if not np.isfinite(v_policy).all():  # the inputs were checked, so this is the policy's own overflow
            return Command(0.0, 0.0, "non_finite_action", f"the policy returned {v_policy.tolist()}")
        v_world = clip_speed(rotate(v_policy, -self._angle), self.cfg.v_pref)
        vx, vy = world_to_body(v_world, s.yaw)
        return Command(float(vx), float(vy), "ok")

    def _companion_prev(self, now: float) -> np.ndarray:
        """p^i_{t-1}: the target as it was at the previous step (its current position on the first step)."""
        if self._target is None or now - self._target_t > self.cfg.stale_timeout:
            self._target_last_step = None
            return np.full(2, np.nan)
        prev = self._target if self._target_last_step is None else self._target_last_step
        self._target_last_step = self._target
        return prev
