"""The holonomic robot's velocity bound, SimParams.holonomic_limit: the disc |v| <= v_pref (default) or the box
|v_x|, |v_y| <= v_pref of a linear action map, the same in the simulator, the action mapping, the guidance costs and
every command that builds episodes for a trained policy."""

import math

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from colson import api
from colson.algos.common import action_to_command, action_to_velocity, command_to_action
from colson.cli import main
from colson.policy import load_policy
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import SimParams

BOX = SimParams(holonomic_limit="box")


def test_the_limit_is_checked():
    with pytest.raises(ValueError, match="holonomic_limit must be one of disc, box; got 'square'"):
        SimParams(holonomic_limit="square")
    with pytest.raises(ValueError, match="holonomic_limit must be disc with unicycle kinematics"):
        SimParams(kinematics="unicycle", holonomic_limit="box")


def test_actions_map_onto_the_disc_or_the_box():
    a = np.array([[1.0, 1.0], [0.3, -0.4], [-2.0, 0.5], [0.9, 0.9]], np.float32)
    disc = action_to_command(a, SimParams())
    box = action_to_command(a, BOX)
    np.testing.assert_allclose(box, [[1.0, 1.0], [0.3, -0.4], [-1.0, 0.5], [0.9, 0.9]], rtol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(disc, axis=1), [1.0, 0.5, 1.0, 1.0], rtol=1e-7)
    assert np.linalg.norm(box[0]) == pytest.approx(math.sqrt(2))  # the box's corner: sqrt(2) v_pref
    for limit, want in (("disc", disc), ("box", box)):
        np.testing.assert_array_equal(action_to_velocity(torch.tensor(a, dtype=torch.float64), 1.0, limit).numpy(),
                                      want)
    np.testing.assert_allclose(command_to_action(box, BOX), np.clip(a, -1, 1), rtol=1e-7)


@pytest.mark.parametrize("limit,speed", [("disc", 1.0), ("box", math.sqrt(2))])
def test_the_simulator_moves_a_diagonal_command_as_the_limit_allows(limit, speed):
    env = BatchedCrowdEnv(SimParams(num_humans=0, holonomic_limit=limit), 2, seed=0)
    env.reset()
    start = env.state.robot_pos.copy()
    env.step(np.array([[3.0, 3.0], [0.2, -0.1]]))
    moved = env.state.robot_pos - start
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), [speed * 0.25, math.hypot(0.2, 0.1) * 0.25])
    np.testing.assert_allclose(env.state.robot_vel[0], [speed / math.sqrt(2)] * 2)


@pytest.fixture(scope="module")
def box_policy(tmp_path_factory):
    from tests.test_training import train_tiny

    return train_tiny(tmp_path_factory.mktemp("box"), **{"sim.holonomic_limit": "box"})


def test_a_box_policy_runs_on_its_own_robot_only(box_policy):
    policy = load_policy(box_policy)
    assert policy.config.sim.holonomic_limit == "box" and api.trained_holonomic_limit(str(box_policy)) == "box"
    assert api.trained_holonomic_limit(str(box_policy), "unicycle") == "disc"
    assert api.trained_holonomic_limit("qsm-a") == "disc" and api.trained_holonomic_limit("orca") == "disc"
    vx, vy = policy.act_one((0, -4, 0, 0, 0, 4, math.pi / 2), [[1.0, 0.0, 0.0, 0.0]])
    assert max(abs(vx), abs(vy)) <= 1.0
    result, _ = api.evaluate(api.EvalSpec(policy=str(box_policy), sim=BOX.replace(time_limit=6.0), episodes=2))
    assert 0.0 <= result["success_rate"] <= 1.0
    with pytest.raises(ValueError, match="holonomic_limit must be box for"):
        api.evaluate(api.EvalSpec(policy=str(box_policy), episodes=1))
    with pytest.raises(ValueError, match="holonomic_limit must be disc for"):
        api.evaluate(api.EvalSpec(policy="qsm-a", sim=BOX, episodes=1))
    r = CliRunner().invoke(main, ["eval", "--policy", str(box_policy), "--episodes", "1", "--no-progress"])
    assert r.exit_code == 0 and "| robot visible | box robot (|vx|, |vy| <= v_pref) |" in r.output, r.output
    r = CliRunner().invoke(main, ["eval", "--policy", str(box_policy), "--episodes", "1", "--no-progress",
                                  "--scenario", "corridor", "--guidance", "wall:300"])
    assert r.exit_code == 0, r.output  # guidance maps its actions onto the box too
