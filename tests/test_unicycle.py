"""A differential-drive (unicycle) robot end to end: the action mapping, its observation, a policy trained on it."""

import math

import numpy as np
import pytest
from click.testing import CliRunner

from colson import api
from colson.algos.common import action_to_command, action_to_velocity, command_to_action
from colson.cli import main
from colson.policy import load_policy, world_observation
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import SimParams, heading_feature

UNI = SimParams(kinematics="unicycle")


def test_unicycle_actions_map_to_forward_speed_and_bounded_turns_and_back():
    a = np.array([[-1.0, 0.0], [1.0, 1.0], [0.0, -1.0], [0.5, 0.25], [3.0, -7.0]], np.float32)
    c = action_to_command(a, UNI)
    np.testing.assert_allclose(c[:4], [[0.0, 0.0], [1.0, math.pi / 4], [0.5, -math.pi / 4], [0.75, math.pi / 16]])
    np.testing.assert_allclose(c[4], [1.0, -math.pi / 4])  # outside the box: clipped to it
    np.testing.assert_allclose(command_to_action(c[:4], UNI), a[:4], atol=1e-7)
    holo = SimParams()
    np.testing.assert_array_equal(action_to_command(a, holo), action_to_velocity(a, holo.robot_v_pref))


def test_the_unicycle_heading_feature_is_relative_to_the_goal_and_wrapped():
    assert heading_feature(1.0, 3.0, 4.0, "holonomic") == 1.0
    rel = heading_feature(np.array([math.pi / 2, 0.0, 2 * math.pi - 0.1]), 0.0, 1.0, "unicycle")
    np.testing.assert_allclose(rel, [0.0, -math.pi / 2, -math.pi / 2 - 0.1])
    assert -math.pi <= float(heading_feature(math.pi / 2 + math.pi, 0.0, 1.0, "unicycle")) < math.pi


def test_the_simulator_and_world_observation_see_a_unicycle_robot_alike():
    env = BatchedCrowdEnv(UNI, 3, seed=0)
    env.reset()
    for _ in range(6):
        obs, *_ = env.step(np.array([[0.8, 0.5], [0.5, -0.7], [1.0, 0.1]]))
    s = env.state
    for b in range(3):
        humans = np.concatenate([s.human_pos[b], s.human_vel[b]], -1)[s.human_mask[b]]
        w = world_observation((*s.robot_pos[b], *s.robot_vel[b], *s.robot_goal[b], s.robot_theta[b]), humans,
                              kinematics="unicycle")
        np.testing.assert_array_equal(w.robot[0], obs.robot[b])
    with pytest.raises(ValueError, match="kinematics must be one of holonomic, unicycle; got 'diff'"):
        world_observation((0, 0, 0, 0, 0, 4, 0), [], kinematics="diff")


@pytest.fixture(scope="module")
def unicycle_policy(tmp_path_factory):
    from tests.test_training import train_tiny

    return train_tiny(tmp_path_factory.mktemp("uni"), **{"sim.kinematics": "unicycle"})


def test_a_unicycle_policy_trains_acts_with_bounded_commands_and_refuses_holonomic_runs(unicycle_policy):
    policy = load_policy(unicycle_policy)
    assert policy.config.sim.kinematics == "unicycle" and api.trained_kinematics(str(unicycle_policy)) == "unicycle"
    speed, turn = policy.act_one((0, -4, 0, 0, 0, 4, math.pi / 2), [[1.0, 0.0, 0.0, 0.0]])
    assert 0.0 <= speed <= UNI.robot_v_pref and abs(turn) <= UNI.max_rotation + 1e-12
    result, _ = api.evaluate(api.EvalSpec(policy=str(unicycle_policy), sim=SimParams(kinematics="unicycle",
                                                                                       time_limit=6.0), episodes=2))
    assert 0.0 <= result["success_rate"] <= 1.0
    with pytest.raises(ValueError, match="kinematics must be unicycle for"):
        api.evaluate(api.EvalSpec(policy=str(unicycle_policy), episodes=1))
    r = CliRunner().invoke(main, ["eval", "--policy", str(unicycle_policy), "--episodes", "1", "--no-progress"])
    assert r.exit_code == 0 and "| circle_crossing |" in r.output, r.output  # the policy's own kinematics
    assert api.trained_kinematics("qsm-a") == "holonomic" and api.trained_kinematics("orca") == "holonomic"
