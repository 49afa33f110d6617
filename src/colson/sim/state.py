"""Simulator parameters, batched crowd state and observations.

Everything here is plain numpy: arrays carry a leading batch axis B, pedestrians an axis N (padded to the
largest crowd in the batch, with `human_mask` telling which slots are real). Units are metres, seconds and
metres per second; every position and velocity is in the world frame unless a name says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from enum import IntEnum

import numpy as np

SCENARIOS = ("circle_crossing", "square_crossing", "corridor", "companion", "corridor_companion")
HALLWAY_SCENARIOS = ("corridor", "corridor_companion")
"""Scenarios played between the corridor's walls (corridor_width, corridor_offset, corridor_length apply)."""
HALLWAY_MAX_HUMAN_RADIUS = 0.5
"""Pedestrian radius (m) below which the hallway's staggered start rows always leave room (SimParams checks it)."""
TARGET_SCENARIOS = ("companion", "corridor_companion")
"""Scenarios whose pedestrian 0 is a companion target."""
HUMAN_MODELS = ("orca", "sf")
KINEMATICS = ("holonomic", "unicycle")
HOLONOMIC_LIMITS = ("disc", "box")
SPLITS = ("train", "val", "test")
SCENARIO_HUMANS = {"circle_crossing": 5, "square_crossing": 5, "corridor": 3, "companion": 5, "corridor_companion": 4}
"""The crowd each scenario is played with unless told otherwise (`SimParams.for_scenario`): the paper's Table III
hallway has three pedestrians coming towards the robot, the companion task one target among five, and the
hallway with a companion its target beside the robot and the hallway's three coming towards them."""

# CrowdNav seeds: test case i uses RandomState(1000 + i); val uses 0.., train 2000... We keep test and val
# exactly there and move train far away so the three ranges never overlap (CrowdNav's train range does
# overlap its test range after 1000 episodes). Val holds seeds 0..999, all below the test range: CrowdNav's
# 100 val cases are its first 100, and selecting a shipped policy gets 1000 cases to tell 98% from 99%.
SPLIT_SEED_BASE = {"test": 1000, "val": 0, "train": 1_000_000}
SPLIT_SIZE = {"test": 500, "val": 1000, "train": 10**9}

MAX_COORD = 1e4
"""Largest magnitude the library accepts for a position (m), velocity (m/s) or heading (rad) that it is handed
(observations, actions, guidance inputs): far beyond any arena (MAX_ARENA), and it stops absurd numbers (1e30)
before they overflow the networks' float32 features. Relative features (goal minus position) may reach twice it."""
MAX_ARENA = 1000.0
"""Largest arena dimension (m): circle_radius, square_width, corridor_width and corridor_length, so that every
position the simulator produces stays well inside MAX_COORD."""
MAX_SPEED = 100.0
"""Largest preferred speed (m/s) of the robot or a pedestrian."""
MAX_SEED = 2**32 - 1
"""Largest seed of a training run or of an evaluation's sampling noise (numpy's and torch's seeds take it)."""
MAX_EPISODE_STEPS = 100_000
"""Largest time_limit / dt: an episode longer than that would never end in practice (the default is 120)."""


class Outcome(IntEnum):
    """How an episode stands; stored as int8 inside kernels."""

    RUNNING = 0
    SUCCESS = 1
    COLLISION = 2
    TIMEOUT = 3


class CollisionKind(IntEnum):
    NONE = 0
    HUMAN = 1
    WALL = 2


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _check_positive(obj, names: tuple[str, ...], allow_zero: bool = False) -> None:
    for name in names:
        value = getattr(obj, name)
        ok = _is_number(value) and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
        if not ok:
            bound = ">= 0" if allow_zero else "> 0"
            raise ValueError(f"{name} must be a finite number {bound}; got {value!r}")


def _check_at_most(obj, names: tuple[str, ...], bound: float, why: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if value > bound:
            raise ValueError(f"{name} must be at most {bound:g} ({why}); got {value!r}")


def check_array(name: str, value, shape: tuple[int | None, ...] | None = None, bound: float = MAX_COORD,
                mask=None, nan_rows: bool = False) -> np.ndarray:
    """`value` as a float64 array, or a ValueError naming `name`: it must hold real numbers (not booleans,
    complex numbers, strings or objects), have `shape` (None entries free) and be finite with every magnitude at
    most `bound`. One vectorised pass, cheap enough for every step.

    Args:
        name: the argument, as the message names it.
        value: array-like.
        shape: the expected shape, None for any size of that axis; None: any shape.
        bound: the largest magnitude allowed (MAX_COORD by default).
        mask: optional boolean array over the leading axes of `value`: only the True entries are checked
            (padded pedestrian slots may hold anything).
        nan_rows: rows (the last axis) that are all NaN stand for "none" (no wall, no target) and pass.

    Returns:
        the float64 array (a copy only where `value` was not float64 already).
    """
    arr = np.asarray(value)
    if arr.dtype == np.bool_:
        raise ValueError(f"{name} must hold real numbers, not booleans; got dtype bool")
    if arr.dtype.kind not in "iuf":
        kind = "complex numbers" if arr.dtype.kind == "c" else f"dtype {arr.dtype}"
        raise ValueError(f"{name} must hold real numbers; got {kind}")
    if shape is not None and (arr.ndim != len(shape)
                              or any(want is not None and have != want for have, want in zip(arr.shape, shape))):
        want = "(" + ", ".join("N" if w is None else str(w) for w in shape) + ("," if len(shape) == 1 else "") + ")"
        raise ValueError(f"{name} must have shape {want}; got {arr.shape}")
    arr = arr.astype(np.float64, copy=False)
    ok = np.abs(arr) <= bound  # False for NaN and inf too
    if nan_rows and arr.ndim:
        ok |= np.isnan(arr).all(axis=-1, keepdims=True)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        ok |= ~m.reshape(m.shape + (1,) * (arr.ndim - m.ndim))
    if not ok.all():
        index = tuple(int(i) for i in np.argwhere(~ok)[0])
        bad = arr[index]
        where = f" at index {index[0] if len(index) == 1 else index}" if arr.ndim else ""
        if not math.isfinite(bad):
            rule = "finite (or a whole row of NaN for none)" if nan_rows else "finite"
            raise ValueError(f"{name} must be {rule}; got {bad}{where}")
        raise ValueError(f"{name} must be at most {bound:g} in magnitude; got {bad:g}{where}")
    return arr


@dataclass(frozen=True)
class ORCAParams:
    """RVO2 settings of CrowdNav's `policy/orca.py`, used for pedestrians and for the ORCA robot."""

    neighbor_dist: float = 10.0
    """Agents farther than this (m) are ignored."""
    max_neighbors: int = 10
    """Only the nearest agents up to this count enter the linear program."""
    time_horizon: float = 5.0
    """Horizon (s) of the velocity obstacles against other agents."""
    time_horizon_obst: float = 5.0
    """Horizon (s) of the velocity obstacles against static obstacles."""
    radius_margin: float = 0.01
    """Added to every agent's radius inside ORCA (CrowdNav's +0.01)."""
    robot_safety_space: float = 0.0
    """Extra margin (m) of the ORCA robot; the paper's reference rows need 0."""

    def __post_init__(self) -> None:
        _check_positive(self, ("neighbor_dist", "time_horizon", "time_horizon_obst"))
        _check_positive(self, ("radius_margin", "robot_safety_space"), allow_zero=True)
        if not (isinstance(self.max_neighbors, int) and not isinstance(self.max_neighbors, bool)
                and self.max_neighbors >= 1):
            raise ValueError(f"max_neighbors must be an integer >= 1; got {self.max_neighbors!r}")


@dataclass(frozen=True)
class SocialForceParams:
    """Constants of the social-force pedestrians behind the paper's Table II (see docs/DESIGN.md)."""

    tau: float = 0.5
    """Relaxation time (s) of the driving term."""
    desired_speed: float = 1.0
    """Desired walking speed u0 (m/s), the same for every agent."""
    v0: float = 10.0
    """Strength of the pedestrian-pedestrian potential (m^2/s^2)."""
    sigma: float = 0.3
    """Range of the pedestrian-pedestrian potential (m)."""
    speed_cap_factor: float = 1.3
    """Speeds are capped at this multiple of desired_speed."""
    fov_deg: float = 200.0
    """Field of view (degrees); forces from outside it are weighted by out_of_view_weight."""
    out_of_view_weight: float = 0.5
    """Weight of a force from outside the field of view."""
    fd_step: float = 1e-3
    """Forward finite-difference step (m) of the potential gradient."""
    wall_u0: float = 10.0
    """Strength of the wall potential (m^2/s^2)."""
    wall_range: float = 0.2
    """Range of the wall potential (m)."""

    def __post_init__(self) -> None:
        _check_positive(self, ("tau", "desired_speed", "v0", "sigma", "speed_cap_factor", "fov_deg", "fd_step",
                               "wall_range"))
        _check_positive(self, ("out_of_view_weight", "wall_u0"), allow_zero=True)


@dataclass(frozen=True)
class SimParams:
    """Everything that defines an episode distribution. Defaults are the paper's training setting."""

    scenario: str = "circle_crossing"
    """One of circle_crossing, square_crossing, corridor, companion, corridor_companion (both tasks at once)."""
    num_humans: int = 5
    """Pedestrians per episode; `for_scenario` takes the scenario's own (SCENARIO_HUMANS) when not given."""
    human_model: str = "orca"
    """Pedestrian policy: orca or sf (social force)."""
    robot_visible: bool = True
    """Whether pedestrians see and avoid the robot."""
    kinematics: str = "holonomic"
    """Robot kinematics: holonomic (action = world-frame velocity) or unicycle (speed and rotation)."""
    holonomic_limit: str = "disc"
    """Holonomic only: the velocities the robot can execute. disc: |v| <= robot_v_pref (a speed bound, what a
    robot's controller enforces); box: |v_x|, |v_y| <= robot_v_pref each, up to sqrt(2) robot_v_pref on a
    diagonal (the sampler's action box scaled into CrowdNav's unclipped ActionXY, as the diffusion-RL codes the
    paper builds on map actions; the paper states no bound: docs/decisions/025-holonomic-limit.md)."""
    dt: float = 0.25
    """Time step (s)."""
    time_limit: float = 30.0
    """Episode time limit (s); CrowdNav's rule ends the episode once time >= time_limit - 1."""
    circle_radius: float = 4.0
    """Radius (m) of the circle-crossing circle; the robot goes from (0, -r) to (0, r)."""
    square_width: float = 20.0
    """Side (m) of the square-crossing square (RGL's value)."""
    corridor_width: float = 6.0
    """Corridor scenario: distance (m) between the inner wall faces (chosen on val by experiments/guidance.yaml)."""
    corridor_offset: float = 1.5
    """Corridor scenario: how far (m) the robot's route runs right of the centre line (+x, the robot's right as
    it walks +y): it keeps to the right of the hallway, 1.2 m clear of the wall (experiments/guidance.yaml)."""
    corridor_length: float = 12.0
    """Corridor scenario: length (m) of the walls, centred on the robot's route."""
    robot_radius: float = 0.3
    """Robot radius (m)."""
    human_radius: float = 0.3
    """Pedestrian radius (m)."""
    robot_v_pref: float = 1.0
    """Robot's maximum speed (m/s): holonomic velocities are bounded as `holonomic_limit` says."""
    human_v_pref: float = 1.0
    """Pedestrians' preferred speed (m/s)."""
    companion_target_speed: float = 0.6
    """Companion scenario: the target pedestrian's preferred speed (m/s), slower than the robot's, so that
    accompanying it is a choice the robot has to make (ORCA pedestrians; social force uses one desired speed)."""
    max_rotation: float = math.pi / 4
    """Unicycle only: largest heading change per step (rad)."""
    discomfort_dist: float = 0.2
    """Separation (m) below which the discomfort penalty applies."""
    discomfort_penalty_factor: float = 0.5
    """Slope of the discomfort penalty (per metre)."""
    discomfort_dt_factor: bool = True
    """Multiply the discomfort penalty by dt, as the code the paper ran does (its Eq. 1 omits it)."""
    success_reward: float = 1.0
    """Reward on reaching the goal."""
    collision_penalty: float = -0.25
    """Reward on a collision with a pedestrian or a wall."""
    gamma: float = 0.9
    """Discount of the return metric, applied as gamma ** (dt * v_pref) per step."""
    max_spawn_attempts: int = 1_000_000
    """Rejected start draws per pedestrian before its spacing is relaxed by 10% (then again after as many more).
    CrowdNav retries without a cap; 10^6 is far beyond what any case it finishes needs (the paper's test cases
    need at most a few thousand at 20 pedestrians), so the cases are CrowdNav's; only crowds that cannot fit
    (say 200 on the 4 m circle) reach it. A dense benchmark may set it lower to generate faster."""
    orca: ORCAParams = field(default_factory=ORCAParams)
    """ORCA settings."""
    social_force: SocialForceParams = field(default_factory=SocialForceParams)
    """Social-force settings."""

    def __post_init__(self) -> None:
        _check_choice("scenario", self.scenario, SCENARIOS)
        _check_choice("human_model", self.human_model, HUMAN_MODELS)
        _check_choice("kinematics", self.kinematics, KINEMATICS)
        _check_choice("holonomic_limit", self.holonomic_limit, HOLONOMIC_LIMITS)
        if self.kinematics != "holonomic" and self.holonomic_limit != "disc":
            raise ValueError(f"holonomic_limit must be disc with {self.kinematics} kinematics (it bounds holonomic "
                             f"velocities only); got {self.holonomic_limit!r}")
        if not (isinstance(self.num_humans, int) and not isinstance(self.num_humans, bool)
                and 0 <= self.num_humans <= 200):
            raise ValueError(f"num_humans must be an integer in 0..200; got {self.num_humans!r}")
        if self.scenario in TARGET_SCENARIOS and self.num_humans < 1:
            raise ValueError(f"num_humans must be >= 1 in the {self.scenario} scenario (pedestrian 0 is the target); "
                             f"got {self.num_humans}")
        if not isinstance(self.robot_visible, bool):
            raise ValueError(f"robot_visible must be true or false; got {self.robot_visible!r}")
        _check_positive(self, ("dt", "time_limit", "circle_radius", "square_width", "corridor_width",
                               "corridor_length", "robot_radius", "human_radius", "robot_v_pref", "human_v_pref",
                               "companion_target_speed", "max_rotation", "gamma"))
        _check_positive(self, ("discomfort_dist", "discomfort_penalty_factor"), allow_zero=True)
        if not isinstance(self.discomfort_dt_factor, bool):
            raise ValueError(f"discomfort_dt_factor must be true or false; got {self.discomfort_dt_factor!r}")
        for name in ("success_reward", "collision_penalty", "corridor_offset"):
            value = getattr(self, name)
            if not (_is_number(value) and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number; got {value!r}")
        if not self.gamma <= 1:
            raise ValueError(f"gamma must be in (0, 1] (a discount); got {self.gamma!r}")
        _check_at_most(self, ("circle_radius", "square_width", "corridor_width", "corridor_length"), MAX_ARENA,
                       "m, MAX_ARENA")
        _check_at_most(self, ("robot_v_pref", "human_v_pref", "companion_target_speed"), MAX_SPEED, "m/s, MAX_SPEED")
        if self.time_limit / self.dt > MAX_EPISODE_STEPS:
            raise ValueError(f"time_limit must be at most {MAX_EPISODE_STEPS} steps of dt = {self.dt:g} s "
                             f"({MAX_EPISODE_STEPS * self.dt:g} s, MAX_EPISODE_STEPS); got {self.time_limit!r}")
        if self.scenario in HALLWAY_SCENARIOS and not self.corridor_width > 2 * self.robot_radius:
            raise ValueError(f"corridor_width must be more than {2 * self.robot_radius:g} m (2 * robot_radius) in the "
                             f"{self.scenario} scenario: the corridor is too narrow for the robot; "
                             f"got {self.corridor_width!r}")
        # The arena every agent must fit in: radii below its half-size (the circle's radius, half the square's
        # side or half the corridor's width).
        if self.scenario in HALLWAY_SCENARIOS:
            half, arena = self.corridor_width / 2.0, "corridor_width / 2"
        elif self.scenario == "square_crossing":
            half, arena = self.square_width / 2.0, "square_width / 2"
        else:
            half, arena = self.circle_radius, "circle_radius"
        for name in ("robot_radius", "human_radius"):
            if not getattr(self, name) < half:
                raise ValueError(f"{name} must be less than {arena} = {half:g} m in the {self.scenario} scenario "
                                 f"(the agents must fit in the arena); got {getattr(self, name)!r}")
        if self.scenario in HALLWAY_SCENARIOS and not self.human_radius < HALLWAY_MAX_HUMAN_RADIUS:
            # scenarios._corridor redraws a start until it clears the row before by 2 r + 0.2 m; rows are 1.2 m
            # (+-0.3 m) apart, so a larger radius can leave no start at all (an endless redraw).
            raise ValueError(f"human_radius must be less than {HALLWAY_MAX_HUMAN_RADIUS:g} m in the {self.scenario} "
                             f"scenario (its pedestrians start in rows 1.2 m apart, 2 * human_radius + 0.2 m clear); "
                             f"got {self.human_radius!r}")
        clear = self.corridor_width / 2.0 - self.robot_radius
        if self.scenario in HALLWAY_SCENARIOS and not abs(float(self.corridor_offset)) < clear:
            raise ValueError(f"corridor_offset must lie strictly between -{clear:g} and {clear:g} m (the route must "
                             f"clear both walls: corridor_width / 2 - robot_radius = {self.corridor_width / 2:g} - "
                             f"{self.robot_radius:g}); got {self.corridor_offset!r}")
        if self.time_limit <= 1.0:
            raise ValueError(f"time_limit must be > 1 s (the timeout fires at time_limit - 1); got {self.time_limit}")
        if not (isinstance(self.max_spawn_attempts, int) and not isinstance(self.max_spawn_attempts, bool)
                and self.max_spawn_attempts >= 1):
            raise ValueError(f"max_spawn_attempts must be an integer >= 1; got {self.max_spawn_attempts!r}")

    @property
    def discount(self) -> float:
        """Per-step discount gamma ** (dt * v_pref) (0.9 ** 0.25 = 0.974 by default)."""
        return self.gamma ** (self.dt * self.robot_v_pref)

    @classmethod
    def for_scenario(cls, scenario: str, num_humans: int | None = None, **changes) -> "SimParams":
        """The scenario with its own crowd size unless num_humans is given: what the CLI, the gymnasium ids
        and the grid evaluate, so a script gets the hallway of Table III and not a five-pedestrian one."""
        _check_choice("scenario", scenario, SCENARIOS)
        n = SCENARIO_HUMANS[scenario] if num_humans is None else num_humans
        return cls(scenario=scenario, num_humans=n, **changes)

    def replace(self, **changes) -> "SimParams":
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return SimParams(**values)


ROBOT_DIM = 5
"""Robot features: goal minus position (2), velocity (2), heading (1; see `heading_feature`)."""


def heading_feature(theta, goal_dx, goal_dy, kinematics: str):
    """The robot's fifth feature. Holonomic: its heading theta (rad; it never turns, so the feature is constant).
    Unicycle: theta minus the direction of its goal, wrapped to [-pi, pi), what steering needs, and without the
    jump from 2 pi to 0 that the heading itself makes whenever the robot faces +x."""
    if kinematics == "holonomic":
        return theta
    return (np.asarray(theta) - np.arctan2(goal_dy, goal_dx) + np.pi) % (2 * np.pi) - np.pi
HUMAN_DIM = 4
"""Pedestrian features: position minus robot position (2), velocity minus robot velocity (2)."""


@dataclass
class Observation:
    """What a policy sees, batched. Feature frames are world-aligned and centred on the robot."""

    robot: np.ndarray
    """(B, 5) float32: goal - robot position, robot velocity, heading (`heading_feature`)."""
    humans: np.ndarray
    """(B, N, 4) float32: pedestrian position and velocity relative to the robot."""
    mask: np.ndarray
    """(B, N) bool: True for real pedestrians, False for padding."""
    robot_pos: np.ndarray
    """(B, 2) float64: robot position (world), for guidance."""
    wall_point: np.ndarray
    """(B, 2) float64: nearest point on any wall, p^w of Algorithm 2 (NaN where there are no walls)."""
    target_prev_pos: np.ndarray
    """(B, 2) float64: the companion target's position one step ago, p^i_{t-1} (NaN without a target)."""

    def __getitem__(self, index) -> "Observation":
        return Observation(**{f.name: getattr(self, f.name)[index] for f in fields(self)})

    @property
    def batch_size(self) -> int:
        return self.robot.shape[0]


@dataclass
class Walls:
    """Static obstacles shared by every environment of a batch.

    Polygons are counter-clockwise vertex lists (RVO2's convention); a two-vertex polygon is a thin wall
    (a line segment). `segments` lists every polygon edge once, for collision tests, social-force repulsion
    and the nearest wall point.
    """

    polygons: tuple[np.ndarray, ...] = ()
    """Each (K, 2) float64, K >= 2, counter-clockwise."""

    @property
    def segments(self) -> np.ndarray:
        """(S, 2, 2) float64 edge endpoints."""
        segs = []
        for poly in self.polygons:
            k = len(poly)
            if k == 2:
                segs.append((poly[0], poly[1]))
            else:
                segs.extend((poly[j], poly[(j + 1) % k]) for j in range(k))
        return np.asarray(segs, dtype=np.float64).reshape(-1, 2, 2)

    def __post_init__(self) -> None:
        polys = []
        for p in self.polygons:
            p = np.asarray(p, dtype=np.float64)
            if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2 or not np.isfinite(p).all():
                raise ValueError(f"each wall polygon must be a finite (K>=2, 2) array; got shape {p.shape}")
            polys.append(p)
        self.polygons = tuple(polys)


@dataclass
class CrowdState:
    """Batched simulator state: named arrays with a leading batch axis, never columns of one matrix."""

    robot_pos: np.ndarray
    """(B, 2) float64."""
    robot_vel: np.ndarray
    """(B, 2) float64, the last executed velocity."""
    robot_theta: np.ndarray
    """(B,) float64 heading (rad)."""
    robot_goal: np.ndarray
    """(B, 2) float64."""
    human_pos: np.ndarray
    """(B, N, 2) float64."""
    human_vel: np.ndarray
    """(B, N, 2) float64."""
    human_goal: np.ndarray
    """(B, N, 2) float64."""
    human_mask: np.ndarray
    """(B, N) bool: which slots hold a pedestrian."""
    human_speed: np.ndarray
    """(B, N) float64 preferred (ORCA maximum) speed of each pedestrian (m/s)."""
    time: np.ndarray
    """(B,) float64 episode time (s)."""
    case: np.ndarray
    """(B,) int64 case index within the split (the seed offset)."""
    target: np.ndarray
    """(B,) int64 index of the companion target pedestrian, -1 for none."""
    target_prev_pos: np.ndarray
    """(B, 2) float64 target's position one step ago (its start at t = 0; NaN without a target)."""

    @property
    def batch_size(self) -> int:
        return self.robot_pos.shape[0]

    @property
    def num_slots(self) -> int:
        return self.human_pos.shape[1]

    def copy(self) -> "CrowdState":
        return CrowdState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})
