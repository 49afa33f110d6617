import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import colson.envs  # noqa: F401  (registers the environments)
from colson.envs import ENV_IDS
from colson.grid import parse_grid
from colson.sim.state import SCENARIO_HUMANS


@pytest.mark.parametrize("env_id", list(ENV_IDS.values()))
def test_check_env(env_id):
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)


def test_test_case_option_and_orca_episode():
    env = gym.make("colson/CircleCrossing-v0", human_model="sf").unwrapped
    obs, info = env.reset(options={"case": 0, "split": "test"})
    assert info["case"] == 0 and info["split"] == "test"
    np.testing.assert_allclose(obs["humans"][0, :2] + info["robot_pos"], (-2.6626, -2.8380), atol=1e-4)
    steps = 0
    while True:
        obs, r, term, trunc, info = env.step(env.orca_action())
        steps += 1
        if term or trunc:
            break
    assert info["outcome"] == "success" and steps == 45  # the original environment: 11.25 s


def test_corridor_info_has_wall_point():
    env = gym.make("colson/Corridor-v0").unwrapped
    _, info = env.reset(seed=0)
    assert np.isfinite(info["wall_point"]).all()
    with pytest.raises(ValueError, match="split"):
        env.reset(options={"split": "dev"})


def test_gym_ids_and_grid_play_the_scenario_crowd():
    assert gym.make("colson/Corridor-v0").unwrapped.params.num_humans == SCENARIO_HUMANS["corridor"] == 3
    cells = parse_grid({"methods": ["orca"], "scenarios": ["corridor", "companion"]}).cells
    assert sorted((c.scenario, c.humans) for c in cells) == [("companion", 5), ("corridor", 3)]
