"""The controller behind the ROS 2 node: latest inputs in, one velocity command out; no rclpy import.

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
3. Sample the policy (with guidance when a term is on) and turn its action into a body-frame command for the
   kinematics it was trained with (`conversions.action_to_body_twist`): a holonomic velocity bounded radially by
   `v_pref` (a policy trained on the box robot too, SimParams.holonomic_limit: a real robot's speed bound is a
   disc), or a unicycle's speed and turn rate. A non-finite policy output stops the robot (status
   non_finite_action): the last guard, should a finite input still overflow it.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np

from colson.guidance import GUIDANCE_NAMES, GUIDED_SAMPLERS, check_samples
from colson_ros2.conversions import (KINEMATICS, MAX_SPEED, InvalidInput, RobotState, Track, action_to_body_twist,
                                     checked, checked_array, checked_points, estimate_velocities, goal_frame_angle,
                                     nearest_wall_point, rotate)

HOLONOMIC_HEADING = math.pi / 2
"""Heading feature given to a holonomic policy. The simulator's holonomic robot never turns (it keeps its
initial heading pi/2), so such a policy has only ever seen this value, whatever the real robot's yaw."""
STATUSES = ("ok", "invalid_odometry", "no_odometry", "stale_odometry", "invalid_pedestrians", "no_pedestrians",
            "stale_pedestrians", "invalid_goal", "no_goal", "goal_reached", "non_finite_action")
"""Every status of a `Command`, the stop conditions in the order they are checked."""
REQUIRED_INPUTS = ("odometry", "pedestrians", "goal")
"""Inputs without which the robot stops; a refused message of one stops it too (status invalid_<input>)."""
OPTIONAL_INPUTS = ("walls", "companion")
"""Inputs the robot does without; a refused message of one is dropped and the last valid value stands."""
PEDESTRIAN_INPUTS = ("pose_array", "tracks")
"""Where pedestrians come from: untracked positions (velocities estimated here) or tracks with IDs and velocities."""
POLICY_FIELDS = ("guidance", "guided_sampler", "guidance_samples", "torch_threads")
"""Config fields that shape the rollout policy around the loaded checkpoint: a change rebuilds it."""
CONFIGURE_FIELDS = ("policy", "period", "seed", "pedestrian_input")
"""Config fields a running navigator cannot take: the node reads them at configure."""


def read_guidance(text, policy: str | None = None) -> tuple[tuple[str, float | None], ...]:
    """Guidance terms from the `guidance` parameter, e.g. ``"wall companion:60"`` -> (("wall", 300.0),
    ("companion", 60.0)) for qsm-a.

    The node's one use of colson's guidance-term parser (`colson.guidance.parse_guidance`): the terms mean here
    what they mean to `colson eval --guidance`, and a bare NAME takes the policy's tuned weight.

    Args:
        text: NAME[:WEIGHT] terms separated by spaces or commas; "" for none.
        policy: the policy whose tuned weights a bare NAME takes; None checks the form only (weight None).

    Raises:
        ValueError: naming the parameter and the allowed values: an unknown name, a weight that is not a finite
            number >= 0, a bare name the policy has no tuned weight for, or a name given twice.
    """
    from colson.api import guidance_weights
    from colson.guidance import parse_guidance

    allowed = (f"guidance must be NAME[:WEIGHT] terms separated by spaces, NAME one of {', '.join(GUIDANCE_NAMES)} "
               f"and WEIGHT a finite number >= 0 (a bare NAME takes the policy's tuned weight; \"\" for none)")
    if not isinstance(text, str):
        raise ValueError(f"{allowed}; got {text!r}")
    terms = text.replace(",", " ").split()
    try:
        parsed = parse_guidance(terms, None if policy is None else guidance_weights(policy), policy=policy,
                                field="guidance")
    except ValueError as exc:
        raise ValueError(f"{allowed}; {exc}") from None
    names = [name for name, _ in parsed]
    for name in names:
        if names.count(name) > 1:
            raise ValueError(f"{allowed}, each NAME once; got {name!r} {names.count(name)} times in {text!r}")
    return tuple(parsed)


def _check_number(cfg, name: str, minimum: float, strict: bool, what: str) -> None:
    value = getattr(cfg, name)
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
          and (value > minimum if strict else value >= minimum))
    if not ok:
        raise ValueError(f"{name} must be {what}; got {value!r}")


@dataclass
class NavigatorConfig:
    """Node parameters that shape the command (topics and frames live in the node)."""

    policy: str = "qsm-a-crowd"
    """Shipped policy name (qsm-a-crowd, the default for deployment; qsm-a, qsm, qsm-a-unicycle) or path of a
    .safetensors checkpoint of a diffusion policy."""
    v_pref: float = 1.0
    """Speed bound (m/s) of the command; the policy's own bound (its training v_pref) applies as well."""
    guidance: str = ""
    """Guidance terms, NAME[:WEIGHT] separated by spaces (`read_guidance`), e.g. "wall:300 companion:60"; a bare
    NAME takes the policy's tuned weight; "" samples unguided."""
    period: float = 0.25
    """Control period (s); the simulator's dt, which the policies were trained at."""
    stale_timeout: float = 0.5
    """Odometry or pedestrians older than this (s) stop the robot."""
    goal_tolerance: float = 0.3
    """Distance (m) at which the goal counts as reached (the simulator's: the robot radius)."""
    max_pedestrian_speed: float = 2.0
    """Gate (m/s) of the frame-to-frame matching that estimates pedestrian velocities from PoseArrays."""
    pedestrian_input: str = "pose_array"
    """pose_array (positions; velocities estimated) or tracks (one message per pedestrian: ID and velocity)."""
    track_timeout: float = 1.0
    """A track not updated for this long (s) is dropped: the pedestrian has left the tracker's view."""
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
        if not (isinstance(self.policy, str) and self.policy):
            raise ValueError(f"policy must be a shipped name (qsm-a-crowd, qsm-a, qsm, qsm-a-unicycle) or a "
                             f".safetensors path; got {self.policy!r}")
        for name in ("v_pref", "period", "stale_timeout", "goal_tolerance", "max_pedestrian_speed", "track_timeout"):
            _check_number(self, name, 0.0, True, "a finite number > 0")
        read_guidance(self.guidance)
        if self.pedestrian_input not in PEDESTRIAN_INPUTS:
            raise ValueError(f"pedestrian_input must be one of {', '.join(PEDESTRIAN_INPUTS)}; got "
                             f"{self.pedestrian_input!r}")
        if not isinstance(self.align_to_goal, bool):
            raise ValueError(f"align_to_goal must be true or false; got {self.align_to_goal!r}")
        for name, minimum in (("seed", 0), ("torch_threads", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
        if self.guided_sampler not in GUIDED_SAMPLERS:
            raise ValueError(f"guided_sampler must be one of {', '.join(GUIDED_SAMPLERS)}; got {self.guided_sampler!r}")
        check_samples(self.guidance_samples)


class Command(NamedTuple):
    """One control step's output."""

    vx: float
    """Body frame, forward (m/s)."""
    vy: float
    """Body frame, left (m/s)."""
    status: str
    """One of STATUSES; anything but "ok" comes with a zero command."""
    reason: str = ""
    """What was wrong (the refused field and value, or the action), or which goal was reached."""
    wz: float = 0.0
    """Body frame, turn rate (rad/s); non-zero only for a unicycle policy."""

    def status_line(self) -> str:
        """The status with its reason, e.g. ``invalid_goal: pose.position.x is nan, not a finite number``."""
        return f"{self.status}: {self.reason}" if self.reason else self.status


class _Crowd(NamedTuple):
    """What a rollout policy reads from the simulator: only its parameters (dt, robot radius) for guidance."""

    params: object


def load_robot(cfg: NavigatorConfig):
    """The rollout policy and the simulator parameters it was trained with, control period applied.

    Raises:
        ValueError: a built-in policy (they need the simulator's state), guidance the policy cannot take, or
            kinematics the node does not know.
        FileNotFoundError: an unknown name or a missing checkpoint.
    """
    from colson import api

    if cfg.policy in api.BUILTIN_POLICIES:
        raise ValueError(f"{cfg.policy!r} needs the simulator's state; the node runs diffusion policies: a shipped "
                         f"name or a .safetensors checkpoint path")
    # make_policy gives bare names the policy's tuned weights, once it has found the policy
    terms = tuple(name if weight is None else f"{name}:{weight!r}" for name, weight in read_guidance(cfg.guidance))
    robot = api.make_policy(cfg.policy, terms, cfg.torch_threads, cfg.guided_sampler, cfg.guidance_samples)
    sim = robot.policy.config.sim
    if sim.kinematics not in KINEMATICS:
        raise ValueError(f"{cfg.policy!r} was trained with {sim.kinematics} kinematics; the node commands "
                         f"{' or '.join(KINEMATICS)} bases")
    return robot, sim.replace(dt=float(cfg.period))


def policy_observation(robot: RobotState, goal, human_pos, human_vel, wall_point, target_prev, angle: float,
                       heading: float = HOLONOMIC_HEADING, kinematics: str = "holonomic"):
    """One-row observation in the policy frame, with the simulator's feature layout.

    Args:
        robot: world-frame pose and velocity.
        goal: (2,) world frame.
        human_pos, human_vel: (N, 2) world frame.
        wall_point: (2,) nearest wall point, world frame; NaN without walls.
        target_prev: (2,) companion target one step ago, world frame; NaN without a target.
        angle: world -> policy frame rotation (`goal_frame_angle`).
        heading: the robot's heading, policy frame (rad).
        kinematics: the policy's; a unicycle policy's heading feature is taken relative to the goal's direction
            (`colson.sim.state.heading_feature`), as the simulator gives it.

    Returns:
        `colson.sim.state.Observation` with B = 1.
    """
    # act_one() takes no wall point or companion target, so guidance needs the observation itself.
    from colson.policy import world_observation

    p = rotate((robot.px, robot.py), angle)  # (2,)
    v = rotate((robot.vx, robot.vy), angle)
    hp = rotate(np.asarray(human_pos, float).reshape(-1, 2), angle)  # (N, 2)
    hv = rotate(np.asarray(human_vel, float).reshape(-1, 2), angle)
    return world_observation((*p, *v, *rotate(goal, angle), heading), np.concatenate([hp, hv], axis=-1),
                             rotate(wall_point, angle), rotate(target_prev, angle), kinematics=kinematics)


class _Tracks:
    """The latest message per pedestrian ID; tracks and refusals older than the timeout are dropped."""

    def __init__(self):
        self.latest: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}  # id -> (pos (2,), vel (2,), time)
        self.refused: dict[str, tuple[str, float]] = {}  # id -> (reason, time) of a refused latest message

    def prune(self, now: float, timeout: float) -> None:
        for table in (self.latest, self.refused):
            for track_id in [k for k, v in table.items() if now - v[-1] > timeout]:
                del table[track_id]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        rows = list(self.latest.values())
        pos = np.array([r[0] for r in rows]).reshape(-1, 2)  # (N, 2)
        return pos, np.array([r[1] for r in rows]).reshape(-1, 2)


class Navigator:
    """Holds the latest inputs and turns them into commands.

    Args:
        cfg: the parameters.
        robot: a rollout policy (`act(obs, state, crowd, rngs)`); built from `cfg.policy` when None.
        sim: the simulator parameters that guidance and the kinematics read (dt, robot radius, kinematics,
            max_rotation); taken with `robot` when None, holonomic when `robot` is given without them.
    """

    def __init__(self, cfg: NavigatorConfig, robot=None, sim=None):
        self.cfg = cfg
        self._owns_robot = robot is None
        if robot is None:
            robot, sim = load_robot(cfg)
        self.robot = robot
        self._crowd = _Crowd(sim)
        self.kinematics = getattr(sim, "kinematics", "holonomic")
        self._max_rotation = getattr(sim, "max_rotation", math.inf)
        self._rng = np.random.default_rng(cfg.seed)
        self._state: RobotState | None = None
        self._state_t = -math.inf
        self._peds = np.zeros((0, 2))
        self._ped_vel = np.zeros((0, 2))
        self._ped_t = -math.inf
        self._ped_clock: float | None = None
        self._tracks = _Tracks()
        self._goal: np.ndarray | None = None
        self.goal_id = 0
        """Counts the distinct goals received; a status names the goal it is about by this number."""
        self._angle: float | None = None
        self._reached = False
        self._walls = np.zeros((0, 2, 2))
        self._target: np.ndarray | None = None
        self._target_t = -math.inf
        self._target_last_step: np.ndarray | None = None
        self._refused: dict[str, str] = {}  # required input -> why its latest message was refused

    def reconfigure(self, cfg: NavigatorConfig) -> None:
        """Take new parameters while running; a change of guidance, sampler or chain count rebuilds the rollout
        policy around the same checkpoint (its compiled code is reused, so this takes milliseconds).

        Raises:
            ValueError: a change of a field in CONFIGURE_FIELDS (the node reconfigures for those), or guidance the
                policy cannot take; the navigator is left as it was.
        """
        changed = [f.name for f in fields(cfg) if getattr(cfg, f.name) != getattr(self.cfg, f.name)]
        fixed = [name for name in changed if name in CONFIGURE_FIELDS]
        if fixed:
            raise ValueError(f"{', '.join(fixed)} cannot change while the navigator runs; configure it anew")
        if self._owns_robot and any(name in POLICY_FIELDS for name in changed):
            self.robot, _ = load_robot(cfg)
        self.cfg = cfg

    def warm_up(self) -> None:
        """Run the policy on a made-up scene, so that loading, numba compilation and torch's first-call setup
        happen now and not in the first control step after a goal (seconds, against milliseconds after).

        With the compiled guided sampler every guidance term is run too, so that turning guidance on later
        compiles nothing. The inputs and the noise generator are left as they were: the first real step draws
        the same noise as without a warm-up.
        """
        robots = [self.robot]
        if self._owns_robot and self.cfg.guided_sampler == "compiled":
            every_term = " ".join(f"{name}:1" for name in GUIDANCE_NAMES)
            try:
                robots.append(load_robot(replace(self.cfg, guidance=every_term))[0])
            except ValueError:  # a policy that takes no guidance: nothing more to compile
                pass
        robot = RobotState(0.0, -4.0, 0.0, 0.5, math.pi / 2)
        peds, vel = np.array([[1.0, 0.0], [-1.5, 1.0]]), np.array([[0.0, -0.5], [0.5, 0.0]])
        obs = policy_observation(robot, (0.0, 4.0), peds, vel, (-1.0, -4.0), (0.5, -3.5), 0.0)
        for r in robots:
            np.asarray(r.act(obs, None, self._crowd, [np.random.default_rng(0)]))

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
        """Latest detections (N, 2), world frame (pedestrian_input pose_array); velocities come from the previous
        message.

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

    def update_track(self, track: Track | None, now: float) -> None:
        """One pedestrian's latest position and velocity, world frame (pedestrian_input tracks); None is a
        heartbeat, which only marks the input fresh (so that an empty crowd is not stale).

        Raises:
            InvalidInput: a coordinate or velocity NaN or infinite, or beyond its bound; use `refuse_track`.
        """
        self._ped_t, self._ped_clock = now, now
        if track is None:
            return
        pos = checked_points(f"track {track.id!r} position", np.reshape(track.position, 2))
        vel = checked_array(f"track {track.id!r} velocity", np.reshape(track.velocity, 2), MAX_SPEED, "m/s")
        self._tracks.latest[track.id] = (pos, vel, now)
        self._tracks.refused.pop(track.id, None)

    def refuse_track(self, track_id: str, reason: str, now: float) -> None:
        """The latest message of track `track_id` was refused: the robot stops (invalid_pedestrians) until a valid
        message of that ID arrives, or until `track_timeout` passes without one and the track is dropped, as a
        crowd seen with a pedestrian missing is no safer; its last valid position is not used meanwhile."""
        self._tracks.refused[track_id] = (f"track {track_id!r}: {reason}", now)
        self._tracks.latest.pop(track_id, None)
        self._ped_t, self._ped_clock = now, now

    def set_goal(self, goal) -> bool:
        """A goal (2,), world frame; the same goal again changes nothing (publishers may repeat it) but ends a
        refusal. A different goal clears goal_reached, resets the policy frame and increments `goal_id`.

        Returns:
            Whether this was a new goal.

        Raises:
            InvalidInput: a coordinate NaN or infinite, or a goal farther than MAX_COORDINATE from the origin; the
                robot stops (invalid_goal) until a valid goal arrives, rather than drive on to the goal this one
                was meant to replace.
        """
        with self._checking("goal"):
            goal = checked_points("goal", np.reshape(goal, 2))
        if self._goal is not None and np.allclose(goal, self._goal, rtol=0, atol=1e-6):
            return False
        self._goal, self._angle, self._reached = goal, None, False
        self.goal_id += 1
        return True

    @property
    def goal(self) -> np.ndarray | None:
        """The current goal (2,), world frame, or None."""
        return None if self._goal is None else self._goal.copy()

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
        return self.check(now).status

    def check(self, now: float) -> Command:
        """The first stop condition, in the order of STATUSES, that holds now, as a zero command ("ok": none)."""
        refused, timeout = dict(self._refused), self.cfg.stale_timeout
        if self.cfg.pedestrian_input == "tracks":
            self._tracks.prune(now, self.cfg.track_timeout)
            if self._tracks.refused:
                refused["pedestrians"] = max(self._tracks.refused.values(), key=lambda r: r[1])[0]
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
            gx, gy = self._goal
            return Command(0.0, 0.0, "goal_reached", f"goal {self.goal_id} at ({gx:g}, {gy:g})")
        return Command(0.0, 0.0, "ok")

    def step(self, now: float) -> Command:
        """One control step at time `now` (s); its command is always finite."""
        stop = self.check(now)
        target_prev = self._companion_prev(now)
        if stop.status != "ok":
            return stop
        s = self._state
        p = np.array([s.px, s.py])
        if self._angle is None:  # fixed per goal, like an episode's frame
            self._angle = goal_frame_angle(p, self._goal) if self.cfg.align_to_goal else 0.0
        # A unicycle policy saw its real heading; a holonomic one only ever pi/2.
        heading = (s.yaw + self._angle) % (2 * math.pi) if self.kinematics == "unicycle" else HOLONOMIC_HEADING
        peds, ped_vel = self._tracks.arrays() if self.cfg.pedestrian_input == "tracks" else (self._peds, self._ped_vel)
        obs = policy_observation(s, self._goal, peds, ped_vel, nearest_wall_point(p, self._walls), target_prev,
                                 self._angle, heading, self.kinematics)
        action = np.asarray(self.robot.act(obs, None, self._crowd, [self._rng]), dtype=np.float64)[0]  # (2,)
        if not np.isfinite(action).all():  # the inputs were checked, so this is the policy's own overflow
            return Command(0.0, 0.0, "non_finite_action", f"the policy returned {action.tolist()}")
        twist = action_to_body_twist(action, self.kinematics, s.yaw, self.cfg.v_pref, self.cfg.period, self._angle,
                                     self._max_rotation)
        return Command(twist.vx, twist.vy, "ok", wz=twist.wz)

    def _companion_prev(self, now: float) -> np.ndarray:
        """p^i_{t-1}: the target as it was at the previous step (its current position on the first step)."""
        if self._target is None or now - self._target_t > self.cfg.stale_timeout:
            self._target_last_step = None
            return np.full(2, np.nan)
        prev = self._target if self._target_last_step is None else self._target_last_step
        self._target_last_step = self._target
        return prev
