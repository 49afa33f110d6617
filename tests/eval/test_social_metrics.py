import math
from functools import lru_cache

import numpy as np
import pytest

from colson.eval.records import EpisodeRecord
from colson.eval.social_metrics import (
    aggregate_seeds,
    aggregate_social,
    collided_pedestrian,
    companion_frechet,
    episode_social_metrics,
    frechet_distance,
    jerk,
    min_distance,
    path_length,
    personal_space_intrusion,
    shortest_path_length,
    spl,
    time_to_collision,
    wall_clearance,
)
from colson.sim.state import CollisionKind, Outcome, SimParams

DT = 0.25
R = 0.3


def make_record(robot_pos, human_pos=None, outcome=Outcome.SUCCESS, goal=None, robot_vel=None, human_vel=None,
                walls=(), target=-1):
    """Hand-made record; velocities default to the finite differences of the positions."""
    robot_pos = np.asarray(robot_pos, dtype=float)
    t = len(robot_pos) - 1
    human_pos = np.zeros((t + 1, 0, 2)) if human_pos is None else np.asarray(human_pos, dtype=float)
    if robot_vel is None:
        robot_vel = np.diff(robot_pos, axis=0) / DT
    if human_vel is None:
        human_vel = np.concatenate([np.zeros_like(human_pos[:1]), np.diff(human_pos, axis=0) / DT])
    kind = CollisionKind.HUMAN if outcome == Outcome.COLLISION else CollisionKind.NONE
    return EpisodeRecord(
        case=0, outcome=int(outcome), collision_kind=int(kind), time=t * DT, rewards=np.zeros(t),
        robot_pos=robot_pos, robot_vel=np.asarray(robot_vel, dtype=float), human_pos=human_pos,
        human_vel=np.asarray(human_vel, dtype=float), dmin=np.full(t, 1.0),
        goal=np.asarray(robot_pos[-1] if goal is None else goal, dtype=float),
        human_goal=np.zeros((human_pos.shape[1], 2)),
        dt=DT, robot_radius=R, human_radius=R, v_pref=1.0, discount=0.9**0.25, wall_polygons=tuple(walls),
        target=target,
    )


def straight(start, velocity, steps):
    return np.asarray(start, float) + np.arange(steps + 1)[:, None] * np.asarray(velocity, float) * DT


# --- path length and SPL -------------------------------------------------------------------------------------


def test_straight_line_path_length_and_spl():
    pos = straight([0.0, -4.0], [0.0, 1.0], 31)  # ends at (0, 3.75), inside the 0.3 m success disc
    rec = make_record(pos, goal=[0.0, 4.0])
    assert path_length(rec) == pytest.approx(7.75)
    assert shortest_path_length(rec) == pytest.approx(7.7)
    assert spl(rec) == pytest.approx(7.7 / 7.75)


def test_spl_is_one_on_the_shortest_path_and_zero_on_failure():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.7, 0.0]])
    assert spl(make_record(pos, goal=[3.0, 0.0])) == pytest.approx(1.0)
    assert spl(make_record(pos, goal=[3.0, 0.0], outcome=Outcome.COLLISION)) == 0.0
    assert spl(make_record(pos, goal=[3.0, 0.0], outcome=Outcome.TIMEOUT)) == 0.0


def test_spl_of_a_detour():
    # An L-shaped 3 + 4 m path to a goal 5 m away: SPL = (5 - 0.3) / 7.
    pos = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 4.0]])
    rec = make_record(pos, goal=[3.0, 4.0])
    assert path_length(rec) == pytest.approx(7.0)
    assert spl(rec) == pytest.approx(4.7 / 7.0)


# --- jerk ----------------------------------------------------------------------------------------------------


def test_constant_velocity_has_zero_jerk():
    rec = make_record(straight([0.0, 0.0], [0.6, -0.8], 20))
    assert jerk(rec) == pytest.approx(0.0, abs=1e-12)


def test_constant_acceleration_has_zero_jerk_and_quadratic_velocity_has_known_jerk():
    t = np.arange(12) * DT
    accel = np.stack([0.5 * t, 0 * t], axis=1)  # v = a t: jerk 0
    assert jerk(make_record(np.zeros((13, 2)), robot_vel=accel)) == pytest.approx(0.0, abs=1e-9)
    k = 0.8  # v = k t^2 / 2 has constant jerk k (m/s^3) along x
    quad = np.stack([0.5 * k * t**2, 0 * t], axis=1)
    assert jerk(make_record(np.zeros((13, 2)), robot_vel=quad)) == pytest.approx(k)


def test_jerk_needs_three_steps():
    assert math.isnan(jerk(make_record(straight([0, 0], [1, 0], 2))))


# --- distances, intrusion ------------------------------------------------------------------------------------


def test_min_distance_and_personal_space_intrusion():
    # Robot at rest at the origin; one pedestrian on the x axis at these surface distances in states 0..5.
    gaps = np.array([0.1, 1.0, 0.4, 0.3, 0.6, 0.2])
    human = np.zeros((6, 1, 2))
    human[:, 0, 0] = gaps + 2 * R
    rec = make_record(np.zeros((6, 2)), human)
    assert min_distance(rec) == pytest.approx(0.1)  # the start state counts for the minimum...
    assert personal_space_intrusion(rec) == pytest.approx(3 / 5)  # ...but not for the per-step fraction
    assert personal_space_intrusion(rec, threshold=0.25) == pytest.approx(1 / 5)


def test_closest_of_several_pedestrians_counts():
    human = np.zeros((3, 2, 2))
    human[:, 0] = [5.0, 0.0]
    human[:, 1] = [[0.0, 3.0], [0.0, 1.0], [0.0, 0.9]]  # surface gaps 2.4, 0.4, 0.3
    rec = make_record(np.zeros((3, 2)), human)
    assert min_distance(rec) == pytest.approx(0.3)
    assert personal_space_intrusion(rec) == pytest.approx(1.0)


def test_no_pedestrians():
    rec = make_record(straight([0, 0], [1, 0], 5))
    assert min_distance(rec) == math.inf
    assert personal_space_intrusion(rec) == 0.0
    assert time_to_collision(rec) == math.inf


# --- time to collision ---------------------------------------------------------------------------------------


def one_state_record(robot, robot_v, human, human_v):
    """A one-step record whose final state (the only one TTC looks at) has the given positions and velocities."""
    robot, robot_v, human, human_v = (np.asarray(x, float) for x in (robot, robot_v, human, human_v))
    robot_pos = np.stack([robot - robot_v * DT, robot])
    human_pos = np.stack([human - human_v * DT, human])[:, None, :]
    human_vel = np.stack([human_v, human_v])[:, None, :]
    return make_record(robot_pos, human_pos, robot_vel=robot_v[None], human_vel=human_vel)


def test_ttc_head_on():
    rec = one_state_record([0, 0], [1, 0], [5, 0], [-1, 0])
    assert time_to_collision(rec) == pytest.approx((5 - 2 * R) / 2)


def test_ttc_perpendicular_crossing():
    # Both 3 m from the crossing point at 1 m/s: relative distance sqrt(2) (3 - tau) reaches 2R at tau below.
    rec = one_state_record([-3, 0], [1, 0], [0, -3], [0, 1])
    assert time_to_collision(rec) == pytest.approx(3 - 2 * R / math.sqrt(2))


def test_ttc_miss_parallel_and_overlap():
    assert time_to_collision(one_state_record([0, 0], [1, 0], [5, 2], [-1, 0])) == math.inf  # passes 2 m apart
    assert time_to_collision(one_state_record([0, 0], [1, 0], [0, 2], [1, 0])) == math.inf  # side by side
    assert time_to_collision(one_state_record([0, 0], [1, 0], [-3, 0], [0.5, 0])) == math.inf  # falls behind
    assert time_to_collision(one_state_record([0, 0], [0, 0], [0.5, 0], [0, 0])) == 0.0  # overlapping


def test_ttc_is_the_minimum_over_the_episode():
    robot = straight([0, 0], [1, 0], 4)
    human = straight([6, 0], [-1, 0], 4)[:, None, :]
    human_vel = np.full((5, 1, 2), [-1.0, 0.0])
    rec = make_record(robot, human, human_vel=human_vel)
    # Last state: centres 6 - 2 m apart, closing at 2 m/s.
    assert time_to_collision(rec) == pytest.approx((4.0 - 2 * R) / 2)


# --- walls ---------------------------------------------------------------------------------------------------


def test_wall_clearance():
    box = np.array([[1.0, -1.0], [3.0, -1.0], [3.0, 1.0], [1.0, 1.0]])
    thin = np.array([[-2.0, 5.0], [2.0, 5.0]])
    rec = make_record(straight([0, -2], [0, 1], 16), walls=(box, thin))  # x = 0 passes 1 m left of the box
    assert wall_clearance(rec) == pytest.approx(1.0 - R)
    assert wall_clearance(make_record(straight([0, 0], [1, 0], 3))) == math.inf


# --- Fréchet -------------------------------------------------------------------------------------------------


def recursive_frechet(P, Q):
    """Eiter and Mannila's recursive definition, memoised: the textbook version, for small curves."""

    @lru_cache(maxsize=None)
    def c(i, j):
        d = float(np.linalg.norm(P[i] - Q[j]))
        if i == 0 and j == 0:
            return d
        if i == 0:
            return max(c(0, j - 1), d)
        if j == 0:
            return max(c(i - 1, 0), d)
        return max(min(c(i - 1, j), c(i - 1, j - 1), c(i, j - 1)), d)

    return c(len(P) - 1, len(Q) - 1)


@pytest.mark.parametrize("seed", range(10))
def test_frechet_matches_the_recursive_definition(seed):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(rng.integers(1, 30), 2)).cumsum(axis=0)
    Q = rng.normal(size=(rng.integers(1, 30), 2)).cumsum(axis=0)
    assert frechet_distance(P, Q) == pytest.approx(recursive_frechet(P, Q), rel=1e-12)
    assert frechet_distance(Q, P) == pytest.approx(frechet_distance(P, Q), rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_frechet_matches_frechetdist(seed):
    frdist = pytest.importorskip("frechetdist").frdist
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 40))  # frechetdist needs curves of equal length
    P = rng.uniform(-5, 5, size=(n, 2))
    Q = rng.uniform(-5, 5, size=(n, 2))
    assert frechet_distance(P, Q) == pytest.approx(frdist(P, Q), rel=1e-12)


def test_frechet_known_values():
    x = np.linspace(0, 10, 11)
    line = np.stack([x, 0 * x], axis=1)
    assert frechet_distance(line, line + [0, 1]) == pytest.approx(1.0)
    assert frechet_distance(line, line[::-1]) == pytest.approx(10.0)  # walking against each other
    assert frechet_distance([[0, 0]], [[3, 4]]) == pytest.approx(5.0)
    # The same segment sampled half as densely: the discrete distance sees the 1 m gaps between vertices.
    assert frechet_distance(line, line[::2]) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        frechet_distance(np.zeros((0, 2)), line)
    with pytest.raises(ValueError):
        frechet_distance(line, np.zeros((3, 3)))


def test_frechet_handles_long_curves_quickly():
    t = np.linspace(0, 1, 600)[:, None]
    P = np.hstack([t, np.sin(6 * t)])
    assert frechet_distance(P, P + [0.0, 0.5]) == pytest.approx(0.5)


def test_companion_frechet():
    robot = straight([0, 0], [1, 0], 10)
    human = np.stack([robot + [0.0, 3.0], robot + [0.0, -1.0]], axis=1)  # target 1 is 1 m beside the robot
    rec = make_record(robot, human, target=1)
    assert companion_frechet(rec) == pytest.approx(1.0)
    assert episode_social_metrics(rec)["frechet_distance"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="no companion target"):
        companion_frechet(make_record(robot, human))


def test_collided_pedestrian_by_hand():
    # The robot walks +x at 1 m/s; pedestrian 0 keeps 1 m to its side, pedestrian 1 comes head-on at 2 m/s. The
    # last step starts with them 1.0 m apart centre to centre and closes 0.75 m: inside the two radii (0.6 m).
    robot = straight([0, 0], [1, 0], 4)
    beside = robot + [0.0, 1.0]
    head_on = np.array([[3.25 - 0.5 * k, 0.0] for k in range(5)])
    rec = make_record(robot, np.stack([beside, head_on], axis=1), outcome=Outcome.COLLISION, target=1)
    assert collided_pedestrian(rec) == 1
    assert episode_social_metrics(rec)["target_collision"] == 1.0
    assert aggregate_social([rec, make_record(robot, np.stack([beside, beside], axis=1), target=1)])[
        "target_collision_rate"] == pytest.approx(0.5)
    assert collided_pedestrian(make_record(robot, np.stack([beside, head_on], axis=1))) == -1  # not a collision
    rec.human_pos[:, [0, 1]] = rec.human_pos[:, [1, 0]]  # the same pedestrians, swapped
    rec.human_vel[:, [0, 1]] = rec.human_vel[:, [1, 0]]
    assert collided_pedestrian(rec) == 0 and episode_social_metrics(rec)["target_collision"] == 0.0


def test_collided_pedestrian_agrees_with_the_simulator():
    """Every pedestrian collision of the simulator's ORCA robot among pedestrians that ignore it is found again
    from the record by the independent swept test, inside the two radii."""
    from colson.eval.rollouts import OrcaRobot, run_episodes

    records = run_episodes(OrcaRobot(), SimParams(robot_visible=False, num_humans=10), range(40), batch_size=40,
                           seed=0)
    hits = [r for r in records if r.collision_kind == CollisionKind.HUMAN]
    assert len(hits) >= 10
    for r in records:
        i = collided_pedestrian(r)
        assert (i >= 0) == (r in hits)
        if i >= 0:
            t = r.steps - 1
            a = r.human_pos[t, i] - r.robot_pos[t]
            b = a + (r.human_vel[t, i] - r.robot_vel[t]) * r.dt
            s = np.linspace(0.0, 1.0, 2001)[:, None]
            assert np.linalg.norm(a + s * (b - a), axis=1).min() < 2 * R + 1e-3  # sampled closest approach


# --- aggregation ---------------------------------------------------------------------------------------------


def test_aggregate_social_subsets():
    ok = make_record(straight([0, 0], [1, 0], 8), goal=[2.3, 0])  # 2 m path to a 2 m shortest path
    failed = make_record(straight([0, 0], [1, 0], 20), goal=[9, 0], outcome=Outcome.COLLISION)
    agg = aggregate_social([ok, failed])
    assert agg["path_length"] == pytest.approx(2.0)  # successes only
    assert agg["spl"] == pytest.approx(0.5)  # all episodes, the failure counting 0
    assert agg["jerk"] == pytest.approx(0.0)
    assert "frechet_distance" not in agg and "target_collision_rate" not in agg
    with pytest.raises(ValueError):
        aggregate_social([])


def test_aggregate_seeds_population_std():
    seeds = [{"success_rate": 0.9, "nav_time": 10.0, "config": {"seed": 0}, "method": "QSM"},
             {"success_rate": 0.7, "nav_time": 12.0, "config": {"seed": 1}, "method": "QSM"}]
    agg = aggregate_seeds(seeds)
    assert set(agg) == {"success_rate", "nav_time"}
    assert agg["success_rate"] == pytest.approx((0.8, 0.1))
    assert agg["nav_time"] == pytest.approx((11.0, 1.0))
    assert aggregate_seeds(seeds[:1])["nav_time"] == (10.0, 0.0)
