import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import colson.envs  # noqa: F401  (registers the environments)
from colson.envs import ENV_IDS, FRAME_SIZE, CrowdNavEnv, observation_from_gym
from colson.grid import parse_grid
from colson.policy import load_policy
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


# ---------------------------------------------------------------- registration without an import (Gymnasium 1.x)
def test_module_prefix_registers_without_an_import():
    """Gymnasium 1.x loads no plugin entry points: in a fresh interpreter the plain id is unknown, and the
    documented `module:` prefix makes both make and make_vec work with no import of ours (nor of torch)."""
    code = """
import gymnasium as gym
try:
    gym.make("colson/CircleCrossing-v0")
except gym.error.NamespaceNotFound:
    print("plain-id-needs-import")
env = gym.make("colson.envs:colson/CircleCrossing-v0")
vec = gym.make_vec("colson.envs:colson/Corridor-v0", num_envs=2)
print(type(env.unwrapped).__name__, type(vec).__name__, gym.make("colson/Companion-v0").unwrapped.params.scenario)
import sys
assert "torch" not in sys.modules, "the environments loaded torch"
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["plain-id-needs-import", "CrowdNavEnv", "CrowdNavVectorEnv", "companion"]


# ---------------------------------------------------------------- rendering
@pytest.fixture
def agg():
    """Headless matplotlib, so that render_mode="human" opens no window."""
    import matplotlib

    matplotlib.use("Agg")


def _near(frame, rgb, tol=12):
    return (np.abs(frame.astype(int) - rgb) <= tol).all(axis=-1).sum()


def test_check_env_with_render_modes(agg):
    env = gym.make("colson/Corridor-v0").unwrapped
    assert env.metadata["render_modes"] == ["human", "rgb_array"] and env.metadata["render_fps"] == 4.0
    check_env(env)  # makes one env per declared render mode through the spec and renders it


def test_rgb_array_frames_show_the_state():
    env = gym.make("colson/Corridor-v0", render_mode="rgb_array", dt=0.2)
    assert env.metadata["render_fps"] == pytest.approx(5.0)  # 1 / dt
    env.reset(seed=0)
    f0 = env.render()
    assert f0.shape == (*FRAME_SIZE, 3) and f0.dtype == np.uint8
    assert _near(f0, (255, 215, 0)) > 100  # the gold robot and goal
    assert _near(f0, (0, 0, 0), tol=0) > 300  # the corridor's black walls
    frames = [f0]
    for _ in range(4):
        env.step(env.unwrapped.orca_action())
        frames.append(env.render())
    assert {f.shape for f in frames} == {f0.shape}  # a video needs one frame shape
    assert (frames[-1] != f0).any()  # the agents moved
    env.close()


def test_rgb_array_list():
    env = gym.make("colson/CircleCrossing-v0", render_mode="rgb_array_list")  # gym.make adds RenderCollection
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frames = env.render()
    assert len(frames) == 2 and frames[0].shape == (*FRAME_SIZE, 3)


def test_record_video(tmp_path):
    pytest.importorskip("moviepy")  # RecordVideo's encoder
    env = gym.wrappers.RecordVideo(gym.make("colson/CircleCrossing-v0", render_mode="rgb_array"), str(tmp_path),
                                   episode_trigger=lambda e: True)
    env.reset(seed=0)
    for _ in range(5):
        env.step(env.action_space.sample())
    env.close()
    assert list(tmp_path.glob("*.mp4"))


def test_human_render_runs_headless(agg):
    env = gym.make("colson/CircleCrossing-v0", render_mode="human")
    env.reset(seed=0)  # renders, as a human-mode env does on reset and step
    env.step(env.action_space.sample())
    assert env.render() is None
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        CrowdNavEnv(render_mode="ascii")


# ---------------------------------------------------------------- Gymnasium observations to Observation
def test_observation_from_gym_single_and_batched():
    env = gym.make("colson/Companion-v0").unwrapped
    obs, info = env.reset(seed=0)
    o = observation_from_gym(obs)
    assert o.batch_size == 1 and o.mask.dtype == np.bool_ and o.mask.all()
    np.testing.assert_array_equal(o.humans[0], obs["humans"])
    assert (o.robot_pos == 0).all() and np.isnan(o.wall_point).all() and np.isnan(o.target_prev_pos).all()
    o = observation_from_gym(obs, info)
    np.testing.assert_array_equal(o.robot_pos[0], info["robot_pos"])
    np.testing.assert_array_equal(o.target_prev_pos[0], info["target_prev_pos"])
    batched = {k: np.stack([v, v, v]) for k, v in obs.items()}
    o3 = observation_from_gym(batched, {"robot_pos": np.zeros((3, 2))})
    assert o3.batch_size == 3 and o3.humans.shape == (3, 5, 4)
    with pytest.raises(ValueError, match="humans"):
        observation_from_gym({**obs, "humans": batched["humans"]})
    with pytest.raises(ValueError, match="mask"):
        observation_from_gym({**obs, "mask": np.full(5, 2)})
    with pytest.raises(TypeError, match="robot, humans and mask"):
        observation_from_gym({"robot": obs["robot"]})


def test_shipped_policy_acts_on_the_gym_observation():
    policy = load_policy("qsm-a")
    env = gym.make("colson/CircleCrossing-v0")
    obs, info = env.reset(options={"case": 0, "split": "test"})
    policy.reseed(0)
    v = policy.act(obs)
    policy.reseed(0)
    w = policy.act(observation_from_gym(obs, info))  # the Observation path: (1, 2)
    assert v.shape == (2,) and w.shape == (1, 2)
    np.testing.assert_array_equal(v, w[0])
    assert np.linalg.norm(v) <= policy.v_pref + 1e-9
    obs, *_ = env.step(v)
    assert env.observation_space.contains(obs)
