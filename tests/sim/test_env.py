import numpy as np
import pytest

from colson.sim.check import check_sim
from colson.sim.crowd import Crowd
from colson.sim.env import BatchedCrowdEnv
from colson.sim.scenarios import generate
from colson.sim.state import Outcome, SimParams, Walls


@pytest.mark.parametrize("scenario,n", [("circle_crossing", 5), ("square_crossing", 5), ("corridor", 3),
                                        ("companion", 5), ("corridor_companion", 4)])
@pytest.mark.parametrize("human_model", ["orca", "sf"])
def test_check_sim_every_scenario(scenario, n, human_model):
    check_sim(SimParams(scenario=scenario, num_humans=n, human_model=human_model))


def test_check_sim_invisible_and_unicycle():
    check_sim(SimParams(robot_visible=False))
    check_sim(SimParams(kinematics="unicycle"))


def test_same_step_autoreset_and_final_obs():
    env = BatchedCrowdEnv(SimParams(), 3, seed=1)
    env.reset()
    ended_seen = False
    for _ in range(60):
        obs, r, term, trunc, info = env.step(env.orca_actions())
        ended = term | trunc
        if ended.any():
            ended_seen = True
            b = int(np.nonzero(ended)[0][0])
            # the returned row is the new episode's start; final_obs is where the old one ended
            assert obs.robot[b, 1] == pytest.approx(8.0) and obs.robot[b, 0] == pytest.approx(0.0)
            assert not np.allclose(info["final_obs"].robot[b], obs.robot[b])
            assert info["outcome"][b] != Outcome.RUNNING
            assert env.episode_steps[b] == 0
    assert ended_seen


def test_training_seeds_give_different_episodes_and_same_seed_same():
    a = BatchedCrowdEnv(SimParams(), 2, seed=0).reset()
    b = BatchedCrowdEnv(SimParams(), 2, seed=0).reset()
    c = BatchedCrowdEnv(SimParams(), 2, seed=1).reset()
    np.testing.assert_array_equal(a.humans, b.humans)
    assert not np.allclose(a.humans, c.humans)


def test_invisible_robot_is_ignored_by_pedestrians():
    """With the robot invisible, pedestrians move exactly as if it were absent."""
    p = SimParams(robot_visible=False)
    crowd = Crowd(p)
    e = generate(p, "test", 4)
    s1 = crowd.initial_state([e], np.array([4]))
    s2 = crowd.initial_state([e], np.array([4]))
    s2.robot_pos[0] = (0.0, 100.0)  # far away
    for _ in range(20):
        crowd.step(s1, np.array([[0.0, 1.0]]))
        crowd.step(s2, np.array([[0.0, 0.0]]))
    np.testing.assert_array_equal(s1.human_pos, s2.human_pos)
    # and a visible robot does change their paths
    pv = p.replace(robot_visible=True)
    cv = Crowd(pv)
    s3 = cv.initial_state([e], np.array([4]))
    for _ in range(20):
        cv.step(s3, np.array([[0.0, 1.0]]))
    assert not np.allclose(s3.human_pos, s1.human_pos)


def test_wall_collision_is_booked_as_wall():
    walls = Walls((np.array([[0.5, 2.0], [0.5, -2.0], [0.7, -2.0], [0.7, 2.0]]),))
    p = SimParams(num_humans=1)
    crowd = Crowd(p, walls)
    e = generate(p, "test", 0)
    e.human_pos[:] = (-3.5, 3.5)
    e.robot_pos = np.array([0.0, 0.0])
    state = crowd.initial_state([e], np.array([0]))
    outcomes = []
    for _ in range(4):
        out = crowd.step(state, np.array([[1.0, 0.0]]))
        outcomes.append((int(out.outcome[0]), int(out.collision_kind[0])))
        if out.outcome[0] != Outcome.RUNNING:
            break
    assert outcomes[-1] == (Outcome.COLLISION, 2)
    obs = crowd.observe(state)
    assert obs.wall_point[0, 0] == pytest.approx(0.5)


def test_orca_pedestrians_avoid_walls():
    p = SimParams(scenario="corridor", num_humans=3)
    env = BatchedCrowdEnv(p, 8, split="test")
    env.reset()
    segs = env.crowd.segments
    from colson.sim.kernels import point_to_segment_dist

    for _ in range(40):
        env.step(np.zeros((8, 2)))
        for b in range(8):
            for i in range(3):
                x, y = env.state.human_pos[b, i]
                d = min(point_to_segment_dist(*s[0], *s[1], x, y) for s in segs)
                assert d > p.human_radius - 0.05


def test_bad_actions_raise_clear_errors():
    env = BatchedCrowdEnv(SimParams(), 2)
    env.reset()
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([[np.nan, 0.0], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="split must be one of train, val, test"):
        BatchedCrowdEnv(SimParams(), 2, split="dev")
    with pytest.raises(RuntimeError, match="reset"):
        BatchedCrowdEnv(SimParams(), 2).step(np.zeros((2, 2)))


def test_variable_crowd_size_is_masked():
    crowd = Crowd(SimParams())
    e3 = generate(SimParams(num_humans=3), "test", 0)
    e5 = generate(SimParams(num_humans=5), "test", 0)
    state = crowd.initial_state([e3, e5], np.array([0, 0]))
    assert state.human_mask.sum(1).tolist() == [3, 5]
    single = crowd.initial_state([e3], np.array([0]))
    for _ in range(10):
        a = crowd.orca_actions(state)
        crowd.step(state, a)
        crowd.step(single, crowd.orca_actions(single))
    np.testing.assert_array_equal(state.human_pos[0, :3], single.human_pos[0])
    np.testing.assert_array_equal(state.human_pos[0, 3:], 0.0)


def test_companion_target_walks_at_its_own_speed():
    p = SimParams(scenario="companion")
    env = BatchedCrowdEnv(p, 4, split="test")
    env.reset()
    assert (env.state.human_speed[:, 0] == p.companion_target_speed).all()
    assert (env.state.human_speed[:, 1:] == p.human_v_pref).all()
    top = 0.0
    for _ in range(12):
        env.step(np.zeros((4, 2)))
        top = max(top, float(np.linalg.norm(env.state.human_vel[:, 0], axis=1).max()))
    assert 0.5 < top <= p.companion_target_speed + 1e-6


def test_corridor_companion_observes_walls_and_target():
    """Both guidance inputs at once: the nearest wall point and the target's previous position."""
    env = BatchedCrowdEnv(SimParams.for_scenario("corridor_companion"), 3, split="test")
    first = env.reset()
    obs, *_ = env.step(np.zeros((3, 2)))
    assert np.isfinite(obs.wall_point).all() and np.isfinite(obs.target_prev_pos).all()
    np.testing.assert_allclose(obs.target_prev_pos, env.state.human_pos[:, 0] - env.state.human_vel[:, 0] * 0.25)
    assert (first.wall_point[:, 0] == 3.0).all()  # the right-hand wall's face is nearest at the start


@pytest.mark.parametrize("actions,match", [
    (np.zeros((2, 2), complex), "actions must hold real numbers; got complex numbers"),
    (np.zeros((2, 2), bool), "actions must hold real numbers, not booleans"),
    (np.full((2, 2), 1e30), r"actions must be at most 10000 in magnitude; got 1e\+30 at index \(0, 0\)"),
    ([[0.0, 0.0], [-np.inf, 0.0]], r"actions must be finite; got -inf at index \(1, 0\)"),
    ([["a", "b"], ["c", "d"]], "actions must hold real numbers"),
    (np.zeros(4), r"actions must have shape \(2, 2\)"),
])
def test_step_refuses_non_real_and_absurd_actions(actions, match):
    env = BatchedCrowdEnv(SimParams(), 2)
    env.reset()
    before = env.state.copy()
    with pytest.raises(ValueError, match=match):
        env.step(actions)
    np.testing.assert_array_equal(env.state.robot_pos, before.robot_pos)  # refused before anything moved
    env.step(np.array([[0, 1], [1, 0]]))  # integer actions are real numbers


def test_constructor_arguments_are_checked():
    with pytest.raises(ValueError, match=r"first_case must be an integer from 0 to 499 \(split 'test' has 500 cases\); "
                                         r"got -5"):
        BatchedCrowdEnv(SimParams(), 2, split="test", first_case=-5)
    with pytest.raises(ValueError, match="first_case must be an integer from 0 to 999"):
        BatchedCrowdEnv(SimParams(), 2, split="val", first_case=1000)
    with pytest.raises(ValueError, match="num_envs must be an integer >= 1; got True"):
        BatchedCrowdEnv(SimParams(), True)
    with pytest.raises(ValueError, match="seed must be an integer >= 0; got -1"):
        BatchedCrowdEnv(SimParams(), 2, seed=-1)
    with pytest.raises(TypeError, match="params must be a SimParams; got dict"):
        BatchedCrowdEnv({"scenario": "corridor"}, 2)
    assert BatchedCrowdEnv(SimParams(), np.int64(2), split="test", first_case=np.int64(499)).reset().batch_size == 2
