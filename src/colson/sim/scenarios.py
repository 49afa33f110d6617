"""Episode generators: where the robot and pedestrians start and where they go.

Every case is generated from numpy's legacy MT19937 stream seeded with `SPLIT_SEED_BASE[split] + case`, and the
draws are consumed in CrowdNav's order (per attempt: angle, noise_x, noise_y), rejected attempts included, so
test case i here is test case i of the paper. The rejection loops run compiled and draw from numba's own
MT19937, which `np.random.seed(seed)` inside a kernel initialises exactly as numpy's legacy seeding, so its
`np.random.random()` sequence equals CrowdNav's (tests/sim/test_scenarios.py checks it against numpy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from colson.sim.state import HALLWAY_SCENARIOS, SPLIT_SEED_BASE, SPLIT_SIZE, SPLITS, SimParams, Walls

_RNG = np.random.RandomState(0)  # reseeded per case: constructing a RandomState costs ~400 us, seed() ~3 us


@dataclass
class Episode:
    """One generated case (world frame, metres)."""

    robot_pos: np.ndarray  # (2,)
    robot_goal: np.ndarray  # (2,)
    human_pos: np.ndarray  # (N, 2)
    human_goal: np.ndarray  # (N, 2)
    human_speed: np.ndarray  # (N,) preferred speeds (m/s)
    target: int = -1


def case_seed(split: str, case: int) -> int:
    """The legacy-RNG seed of a case: test i -> 1000 + i (CrowdNav), val i -> i, train i -> 10^6 + i."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {', '.join(SPLITS)}; got {split!r}")
    if not (0 <= case < SPLIT_SIZE[split]):
        raise ValueError(f"case must be in 0..{SPLIT_SIZE[split] - 1} for split {split!r}; got {case}")
    return SPLIT_SEED_BASE[split] + case


@njit(cache=True)
def _circle_crossing(seed, n, radius, v_pref, min_dist, robot_pos, robot_goal, max_attempts, out_pos, out_goal):
    """Rejection-sample n circle-crossing pedestrians from the legacy stream of `seed`.

    CrowdNav's rule exactly while a pedestrian needs fewer than `max_attempts` draws
    (`SimParams.max_spawn_attempts`, 10^6 by default: every paper case at every crowd size that CrowdNav's
    uncapped loop finishes needs far fewer). Beyond that, where the original would not finish in practice, the
    spacing shrinks by 10% after each further `max_attempts` rejections, so that any crowd size terminates.
    """
    np.random.seed(seed)
    for i in range(n):
        spacing = min_dist
        rejected = 0
        while True:
            angle = np.random.random() * math.pi * 2.0
            nx = (np.random.random() - 0.5) * v_pref
            ny = (np.random.random() - 0.5) * v_pref
            px = radius * math.cos(angle) + nx
            py = radius * math.sin(angle) + ny
            ok = True
            # the robot first, then the pedestrians placed so far; positions and goals both count
            for j in range(-1, i):
                if j < 0:
                    ax, ay, gx, gy = robot_pos[0], robot_pos[1], robot_goal[0], robot_goal[1]
                else:
                    ax, ay, gx, gy = out_pos[j, 0], out_pos[j, 1], out_goal[j, 0], out_goal[j, 1]
                if (math.sqrt((px - ax) * (px - ax) + (py - ay) * (py - ay)) < spacing
                        or math.sqrt((px - gx) * (px - gx) + (py - gy) * (py - gy)) < spacing):
                    ok = False
                    break
            if ok:
                break
            rejected += 1
            if rejected % max_attempts == 0:
                spacing *= 0.9
        out_pos[i, 0] = px
        out_pos[i, 1] = py
        out_goal[i, 0] = -px
        out_goal[i, 1] = -py


@njit(cache=True)
def _square_crossing(seed, n, width, min_dist, robot_pos, robot_goal, max_attempts, out_pos, out_goal):
    """CrowdNav's square crossing: start on one half, goal on the other; starts vs positions, goals vs goals.
    The same cap and fallback as `_circle_crossing`."""
    np.random.seed(seed)
    for i in range(n):
        sign = -1.0 if np.random.random() > 0.5 else 1.0
        for phase in range(2):
            spacing = min_dist
            rejected = 0
            while True:
                x = np.random.random() * width * 0.5 * (sign if phase == 0 else -sign)
                y = (np.random.random() - 0.5) * width
                ok = True
                for j in range(-1, i):
                    if phase == 0:
                        ax = robot_pos[0] if j < 0 else out_pos[j, 0]
                        ay = robot_pos[1] if j < 0 else out_pos[j, 1]
                    else:
                        ax = robot_goal[0] if j < 0 else out_goal[j, 0]
                        ay = robot_goal[1] if j < 0 else out_goal[j, 1]
                    if math.sqrt((x - ax) * (x - ax) + (y - ay) * (y - ay)) < spacing:
                        ok = False
                        break
                if ok:
                    break
                rejected += 1
                if rejected % max_attempts == 0:
                    spacing *= 0.9
            if phase == 0:
                out_pos[i, 0] = x
                out_pos[i, 1] = y
            else:
                out_goal[i, 0] = x
                out_goal[i, 1] = y


def corridor_walls(params: SimParams) -> Walls:
    """Two wall slabs along the robot's straight path, inner faces at x = +-corridor_width / 2 (the route runs at
    x = corridor_offset)."""
    half = params.corridor_width / 2.0
    t = 0.2  # slab thickness (m)
    y0, y1 = -params.corridor_length / 2.0, params.corridor_length / 2.0
    left = np.array([[-half - t, y1], [-half - t, y0], [-half, y0], [-half, y1]])  # counter-clockwise
    right = np.array([[half, y1], [half, y0], [half + t, y0], [half + t, y1]])
    return Walls((left, right))


def scenario_walls(params: SimParams) -> Walls:
    """The static obstacles of a scenario (the corridor's walls in the hallway scenarios, none elsewhere)."""
    return corridor_walls(params) if params.scenario in HALLWAY_SCENARIOS else Walls()


def _legacy(seed: int) -> np.random.RandomState:
    _RNG.seed(seed)
    return _RNG


def generate(params: SimParams, split: str, case: int) -> Episode:
    """Generate case `case` of `split` for the scenario in `params`."""
    seed = case_seed(split, case)
    r = params.circle_radius
    robot_pos = np.array([0.0, -r])
    robot_goal = np.array([0.0, r])
    n = params.num_humans
    pos = np.zeros((n, 2))
    goal = np.zeros((n, 2))
    spacing = params.human_radius + params.robot_radius + params.discomfort_dist
    target = -1
    if params.scenario == "circle_crossing":
        _circle_crossing(seed, n, r, params.human_v_pref, spacing, robot_pos, robot_goal, params.max_spawn_attempts,
                         pos, goal)
    elif params.scenario == "square_crossing":
        _square_crossing(seed, n, params.square_width, spacing, robot_pos, robot_goal, params.max_spawn_attempts,
                         pos, goal)
    elif params.scenario == "corridor":
        robot_pos[0] = robot_goal[0] = params.corridor_offset
        _corridor(_legacy(seed), params, pos, goal)
    elif params.scenario == "companion":
        target = _companion(seed, params, robot_pos, robot_goal, spacing, pos, goal)
    elif params.scenario == "corridor_companion":
        robot_pos[0] = robot_goal[0] = params.corridor_offset
        target = _corridor_companion(seed, params, robot_pos, robot_goal, pos, goal)
    speed = np.full(n, params.human_v_pref)
    if target >= 0:
        speed[target] = params.companion_target_speed
    return Episode(robot_pos, robot_goal, pos, goal, speed, target)


def _corridor(rs: np.random.RandomState, params: SimParams, pos: np.ndarray, goal: np.ndarray) -> None:
    """Pedestrians walk down the corridor toward the robot, staggered in depth, spread across its width.

    Their goals lie 1 m beyond the corridor's far end: they walk through and out. Goals inside it (1 m behind
    the robot's start, as in circle crossing) parked three pedestrians across the corridor, a wall the robot
    could not pass once it had given way to them.
    """
    half = params.corridor_width / 2.0
    lane = max(half - params.human_radius - 0.1, 0.0)
    n = len(pos)
    for i in range(n):
        while True:
            x = rs.uniform(-lane, lane)
            y = params.circle_radius - 1.0 - 1.2 * i + rs.uniform(-0.3, 0.3)
            if all(np.hypot(x - pos[j, 0], y - pos[j, 1]) >= 2 * params.human_radius + 0.2 for j in range(i)):
                break
        pos[i] = (x, y)
        goal[i] = (rs.uniform(-lane, lane), -params.corridor_length / 2.0 - 1.0)


def _companion(seed, params, robot_pos, robot_goal, spacing, pos, goal) -> int:
    """Pedestrian 0 is the target: it starts beside the robot, 0.8-1.2 m to a random side and level with it
    (+-0.2 m), and walks, slower, alongside the robot's route to a point as far to that side, 0.8-1.2 m beyond
    the robot's goal. The other pedestrians are the circle-crossing case of the same seed; the target draws
    from a second stream.
    """
    rs = _legacy((seed + 2**31) % 2**32)
    r = params.circle_radius
    side = 1.0 if rs.uniform() < 0.5 else -1.0
    pos[0] = (side * rs.uniform(0.8, 1.2), -r + rs.uniform(-0.2, 0.2))
    goal[0] = (side * rs.uniform(0.8, 1.2), r + rs.uniform(0.8, 1.2))
    others_pos = np.zeros((len(pos) - 1, 2))
    others_goal = np.zeros((len(pos) - 1, 2))
    if len(pos) > 1:
        _circle_crossing(seed, len(pos) - 1, r, params.human_v_pref, spacing, robot_pos, robot_goal,
                         params.max_spawn_attempts, others_pos, others_goal)
        pos[1:] = others_pos
        goal[1:] = others_goal
    return 0


def _corridor_companion(seed, params, robot_pos, robot_goal, pos, goal) -> int:
    """Both tasks at once, for composed guidance: pedestrian 0, the target, starts and ends beside the robot as
    in the companion scenario, on its left, the open side of the hallway (0.8-1.2 m, kept 0.1 m off the left
    wall); the others are the corridor case of the same seed, walking towards the two of them.
    """
    rs = _legacy((seed + 2**31) % 2**32)
    inner = -params.corridor_width / 2.0 + params.human_radius + 0.1
    pos[0] = (max(robot_pos[0] - rs.uniform(0.8, 1.2), inner), robot_pos[1] + rs.uniform(-0.2, 0.2))
    goal[0] = (max(robot_goal[0] - rs.uniform(0.8, 1.2), inner), robot_goal[1] + rs.uniform(0.8, 1.2))
    if len(pos) > 1:
        _corridor(_legacy(seed), params, pos[1:], goal[1:])
    return 0
