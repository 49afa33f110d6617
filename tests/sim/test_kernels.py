import dataclasses
import math

import numba
import numpy as np
import pytest

from colson.sim import kernels
from colson.sim.crowd import Crowd
from colson.sim.scenarios import generate
from colson.sim.state import SimParams
from tests.sim import reference

P = SimParams()
OUTCOME_NAMES = {0: "running", 1: "success", 2: "collision", 3: "timeout"}


def _one_env_state(robot_pos, human_pos, human_vel, time=0.0, goal=(0.0, 4.0)):
    crowd = Crowd(P)
    e = generate(P.replace(num_humans=len(human_pos)), "test", 0)
    e.robot_pos = np.asarray(robot_pos, float)
    e.robot_goal = np.asarray(goal, float)
    e.human_pos = np.asarray(human_pos, float).reshape(-1, 2)
    e.human_goal = -e.human_pos
    state = crowd.initial_state([e], np.array([0]))
    state.human_vel[0] = np.asarray(human_vel, float).reshape(-1, 2)
    state.time[0] = time
    return crowd, state


# (name, robot_pos, action, human_pos, human_vel, time, expected outcome)
REWARD_CASES = [
    ("free", (0, -4), (0, 1), [(3, 0)], [(0, 0)], 0.0, "running"),
    ("danger", (0, 0), (0, 0), [(0.7, 0)], [(0, 0)], 0.0, "danger"),
    ("collision", (0, 0), (0, 0), [(0.5, 0)], [(0, 0)], 0.0, "collision"),
    ("swept collision", (0, 0), (1, 0), [(1.0, 0)], [(-1, 0)], 0.0, "collision"),
    ("success", (0, 3.8), (0, 1), [(3, 0)], [(0, 0)], 0.0, "success"),
    ("timeout beats collision", (0, 0), (0, 0), [(0.5, 0)], [(0, 0)], 29.0, "timeout"),
    ("collision beats success", (0, 3.8), (0, 1), [(0.3, 3.9)], [(0, 0)], 0.0, "collision"),
    ("success beats danger", (0, 3.8), (0, 1), [(0.75, 4.0)], [(0, 0)], 0.0, "success"),
    ("last step before timeout runs", (0, -4), (0, 1), [(3, 0)], [(0, 0)], 28.75, "running"),
]


@pytest.mark.parametrize("name,robot,action,hpos,hvel,time,expected", REWARD_CASES, ids=[c[0] for c in REWARD_CASES])
def test_reward_order_matches_crowdnav(name, robot, action, hpos, hvel, time, expected):
    crowd, state = _one_env_state(robot, hpos, hvel, time)
    out = crowd.step(state, np.array([action], float))
    ref_reward, ref_kind = reference.reward_and_outcome(time, np.array(robot, float), np.array(action, float),
                                                        np.array([0.0, 4.0]), np.array(hpos, float),
                                                        np.array(hvel, float), P)
    got = "danger" if out.danger[0] else OUTCOME_NAMES[int(out.outcome[0])]
    assert got == ref_kind == expected
    assert out.reward[0] == pytest.approx(ref_reward, abs=1e-15)


def test_discomfort_without_dt_factor_follows_eq1():
    crowd = Crowd(P.replace(discomfort_dt_factor=False))
    _, state = _one_env_state((0, 0), [(0.7, 0)], [(0, 0)])
    out = crowd.step(state, np.zeros((1, 2)))
    assert out.reward[0] == pytest.approx((0.1 - 0.2) * 0.5)


def test_reward_kernel_matches_reference_on_random_states():
    rng = np.random.default_rng(3)
    crowd = Crowd(P.replace(num_humans=6))
    for _ in range(200):
        robot = rng.uniform(-2, 2, 2)
        hpos = rng.uniform(-2, 2, (6, 2))
        hvel = rng.uniform(-1, 1, (6, 2))
        action = rng.uniform(-0.7, 0.7, 2)
        t = float(rng.choice([0.0, 10.0, 29.0]))
        _, state = _one_env_state(robot, hpos, hvel, t, goal=rng.uniform(-2, 2, 2))
        goal = state.robot_goal[0].copy()
        out = crowd.step(state, action[None])
        r, kind = reference.reward_and_outcome(t, robot, action, goal, hpos, hvel, P)
        assert out.reward[0] == pytest.approx(r, abs=1e-12)
        assert ("danger" if out.danger[0] else OUTCOME_NAMES[int(out.outcome[0])]) == kind


def test_observe_matches_reference():
    crowd = Crowd(P)
    e = generate(P, "test", 7)
    state = crowd.initial_state([e], np.array([7]))
    state.robot_vel[0] = (0.3, 0.4)
    state.human_vel[0] = np.arange(10).reshape(5, 2) / 10
    obs = crowd.observe(state)
    robot, humans = reference.observe(state.robot_pos[0], state.robot_vel[0], state.robot_theta[0],
                                      state.robot_goal[0], state.human_pos[0], state.human_vel[0])
    np.testing.assert_allclose(obs.robot[0], robot, rtol=1e-6)
    np.testing.assert_allclose(obs.humans[0], humans, rtol=1e-6, atol=1e-6)
    assert np.isnan(obs.wall_point).all()


def test_segment_distances():
    assert kernels.point_to_segment_dist(0, 0, 2, 0, 1, 1) == pytest.approx(1.0)
    assert kernels.point_to_segment_dist(0, 0, 2, 0, 3, 0) == pytest.approx(1.0)
    assert kernels.point_to_segment_dist(0, 0, 0, 0, 3, 4) == pytest.approx(5.0)
    assert kernels.segment_segment_dist(0, 0, 2, 2, 0, 2, 2, 0) == 0.0
    assert kernels.segment_segment_dist(0, 0, 1, 0, 0, 1, 1, 1) == pytest.approx(1.0)
    x, y = kernels.nearest_wall_point(0.0, 0.0, np.array([[[1.0, -1.0], [1.0, 1.0]], [[3.0, -1.0], [3.0, 1.0]]]))
    assert (x, y) == (1.0, 0.0)


def test_actions_clipped_radially_or_to_the_box_and_nan_rejected():
    out = np.empty((3, 2))
    actions = np.array([[3.0, 4.0], [0.3, 0.4], [0.9, -0.9]])
    kernels.clip_actions(actions, 1.0, math.pi / 4, True, False, out)
    np.testing.assert_allclose(out, [[0.6, 0.8], [0.3, 0.4], [2 ** -0.5, -(2 ** -0.5)]])
    kernels.clip_actions(actions, 1.0, math.pi / 4, True, True, out)  # each component to +-v_pref
    np.testing.assert_allclose(out, [[1.0, 1.0], [0.3, 0.4], [0.9, -0.9]])
    with pytest.raises(ValueError, match="finite"):
        kernels.clip_actions(np.array([[np.nan, 0.0]]), 1.0, math.pi / 4, True, False, np.empty((1, 2)))


def test_unicycle_kinematics():
    crowd = Crowd(P.replace(kinematics="unicycle"))
    _, state = _one_env_state((0, -4), [(3, 0)], [(0, 0)])
    out = crowd.step(state, np.array([[1.0, 2.0]]))  # rotation clipped to pi/4
    theta = math.pi / 2 + math.pi / 4
    assert state.robot_theta[0] == pytest.approx(theta)
    np.testing.assert_allclose(out.robot_step_vel[0], [math.cos(theta), math.sin(theta)])
    np.testing.assert_allclose(state.robot_pos[0], [0.25 * math.cos(theta), -4 + 0.25 * math.sin(theta)])


def test_kernels_compile_once():
    from colson.sim.crowd import PARALLEL_MIN_BATCH
    from colson.sim.env import BatchedCrowdEnv
    from colson.sim.orca import orca_velocity
    from colson.sim.social_force import sf_velocities

    for hm in ("orca", "sf"):
        for scenario, n in (("circle_crossing", 5), ("corridor", 3)):
            for B in (3, PARALLEL_MIN_BATCH):
                env = BatchedCrowdEnv(P.replace(scenario=scenario, num_humans=n, human_model=hm), B)
                env.reset()
                for _ in range(5):
                    env.step(env.orca_actions())
    compiled = [kernels.human_velocities, kernels.reward_and_outcome, kernels.transition, kernels.observe,
                kernels.orca_robot_actions]
    if numba.get_num_threads() > 1:
        compiled.append(kernels.human_velocities_parallel)
    for k in compiled:
        # one each: with walls or without, ORCA or social force, from Python or from another kernel
        assert len(k.signatures) == 1, (k, k.signatures)
    for k in (orca_velocity, sf_velocities):
        # callees: none when their callers came from numba's cache, else one (no Literal[int] variant)
        assert len(k.signatures) <= 1, (k, k.signatures)


def test_crowd_arrays_are_the_state_arrays():
    """The kernels see every CrowdState array but the case bookkeeping, the arrays themselves (no copies)."""
    _, state = _one_env_state((0, -4), [(3, 0)], [(0, 0)])
    assert set(kernels.CrowdArrays._fields) == {f.name for f in dataclasses.fields(state)} - {"case"}
    for name, a in zip(kernels.CrowdArrays._fields, kernels.crowd_arrays(state)):
        assert a is getattr(state, name), name


def test_step_advances_the_state_in_place():
    crowd, state = _one_env_state((0, -4), [(3, 0)], [(0, 0)])
    before = state.copy()
    arrays = [getattr(state, f.name) for f in dataclasses.fields(state)]
    crowd.step(state, np.array([[0.0, 1.0]]))
    assert all(a is getattr(state, f.name) for a, f in zip(arrays, dataclasses.fields(state)))
    np.testing.assert_allclose(state.robot_pos[0], before.robot_pos[0] + (0.0, 0.25))
    assert state.time[0] == before.time[0] + P.dt
