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
TARGET_SCENARIOS = ("companion", "corridor_companion")
"""Scenarios whose pedestrian 0 is a companion target."""
HUMAN_MODELS = ("orca", "sf")
KINEMATICS = ("holonomic", "unicycle")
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


def _check_positive(obj, names: tuple[str, ...], allow_zero: bool = False) -> None:
    for name in names:
        value = getattr(obj, name)
        ok = value >= 0 if allow_zero else value > 0
        if not (isinstance(value, (int, float)) and math.isfinite(value) and ok):
            bound = ">= 0" if allow_zero else "> 0"
            raise ValueError(f"{name} must be a finite number {bound}; got {value!r}")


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
        if not (isinstance(self.max_neighbors, int) and self.max_neighbors >= 1):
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
    dt: float = 0.25
    """Time step (s)."""
    time_limit: float = 30.0
    """Episode time limit (s); CrowdNav's rule ends the episode once time >= time_limit - 1."""
    circle_radius: float = 4.0
    """Radius (m) of the circle-crossing circle; the robot goes from (0, -r) to (0, r)."""
    square_width: float = 20.0
    """Side (m) of the square-crossing square (RGL's value)."""
    corridor_width: float = 6.0
    """Corridor scenario: distance (m) between the inner wall faces (chosen by scripts/corridor_layout.sh)."""
    corridor_offset: float = 1.5
    """Corridor scenario: how far (m) the robot's route runs right of the centre line (+x, the robot's right as
    it walks +y): it keeps to the right of the hallway, 1.2 m clear of the wall (scripts/corridor_layout.sh)."""
    corridor_length: float = 12.0
    """Corridor scenario: length (m) of the walls, centred on the robot's route."""
    robot_radius: float = 0.3
    """Robot radius (m)."""
    human_radius: float = 0.3
    """Pedestrian radius (m)."""
    robot_v_pref: float = 1.0
    """Robot's maximum speed (m/s); actions are clipped radially to it."""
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
        if not (isinstance(self.num_humans, int) and 0 <= self.num_humans <= 200):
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
        clear = self.corridor_width / 2.0 - self.robot_radius
        if self.scenario in HALLWAY_SCENARIOS and not abs(float(self.corridor_offset)) < clear:
            raise ValueError(f"corridor_offset must lie strictly between -{clear:g} and {clear:g} m (the route must "
                             f"clear both walls: corridor_width / 2 - robot_radius); got {self.corridor_offset!r}")
        if self.time_limit <= 1.0:
            raise ValueError(f"time_limit must be > 1 s (the timeout fires at time_limit - 1); got {self.time_limit}")
        if not (isinstance(self.max_spawn_attempts, int) and self.max_spawn_attempts >= 1):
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
"""Robot features: goal minus position (2), velocity (2), heading (1)."""
HUMAN_DIM = 4
"""Pedestrian features: position minus robot position (2), velocity minus robot velocity (2)."""


@dataclass
class Observation:
    """What a policy sees, batched. Feature frames are world-aligned and centred on the robot."""

    robot: np.ndarray
    """(B, 5) float32: goal - robot position, robot velocity, heading."""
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
