"""The node's controller without ROS: stop conditions, frames, bounds, and observations equal to the simulator's."""

import math

import numpy as np
import pytest

from colson_ros2.conversions import RobotState, rotate
from colson_ros2.navigator import Navigator, NavigatorConfig


class Capture:
    """Rollout-policy stand-in: records the observation, returns a fixed policy-frame velocity."""

    def __init__(self, v=(0.0, 0.5)):
        self.v = np.asarray(v, float)
        self.obs = None

    def act(self, obs, state, crowd, rngs):
        self.obs = obs
        return self.v[None]


def _ready(nav, now=0.0, robot=(0.0, -4.0), goal=(0.0, 4.0), yaw=0.3, peds=((1.0, 0.0),)):
    nav.update_robot(RobotState(*robot, 0.0, 0.0, yaw), now)
    nav.update_pedestrians(np.array(peds), now)
    nav.set_goal(goal)


def test_stops_until_every_input_is_there_and_fresh_then_at_the_goal():
    nav = Navigator(NavigatorConfig(), robot=Capture())
    assert nav.step(0.0).status == "no_odometry"
    nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), 0.0)
    assert nav.step(0.0).status == "no_pedestrians"
    nav.update_pedestrians(np.zeros((0, 2)), 0.0)  # an empty crowd is a valid message
    assert nav.step(0.0) == (0.0, 0.0, "no_goal")
    nav.set_goal((0.0, 4.0))
    cmd = nav.step(0.1)
    assert cmd.status == "ok" and math.hypot(cmd.vx, cmd.vy) > 0
    assert nav.step(0.6) == (0.0, 0.0, "stale_odometry")
    nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), 0.6)
    assert nav.step(0.6).status == "stale_pedestrians"
    nav.update_pedestrians(np.zeros((0, 2)), 0.6)
    nav.update_robot(RobotState(0.1, 3.8, 0.0, 0.0, 0.0), 0.6)  # within 0.3 m
    assert nav.step(0.6) == (0.0, 0.0, "goal_reached")
    nav.update_robot(RobotState(0.0, 3.0, 0.0, 0.0, 0.0), 0.7)  # drifted away: still done
    assert nav.step(0.7).status == "goal_reached"
    nav.set_goal((0.0, 4.0))  # the same goal repeated
    assert nav.step(0.7).status == "goal_reached"
    nav.set_goal((0.0, -4.0))
    assert nav.step(0.7).status == "ok"


@pytest.mark.parametrize("goal", [(0.0, 4.0), (5.0, -1.0), (-3.0, -3.0)])
@pytest.mark.parametrize("yaw", [0.0, 1.2, -2.8])
def test_policy_frame_and_body_frame(goal, yaw):
    """'Straight ahead' in the policy frame drives at the goal in the world, whatever the goal and the yaw."""
    nav = Navigator(NavigatorConfig(), robot=Capture((0.0, 0.5)))
    start = np.array([1.0, -1.0])
    _ready(nav, robot=start, goal=goal, yaw=yaw)
    cmd = nav.step(0.0)
    v_world = rotate((cmd.vx, cmd.vy), yaw)  # body -> world
    to_goal = (np.asarray(goal) - start) / np.linalg.norm(np.asarray(goal) - start)
    np.testing.assert_allclose(v_world, 0.5 * to_goal, atol=1e-9)
    np.testing.assert_allclose(nav.robot.obs.robot[0, :2], [0.0, np.linalg.norm(np.asarray(goal) - start)],
                               atol=1e-5)  # the policy sees its goal along +y


def test_turning_the_whole_world_leaves_the_observation_unchanged():
    obs = []
    for angle in (0.0, 0.9):
        nav = Navigator(NavigatorConfig(), robot=Capture())
        turn = lambda p: rotate(p, angle)  # noqa: E731
        peds0, peds1 = np.array([[1.0, 0.0], [-2.0, 1.0]]), np.array([[1.1, 0.0], [-2.0, 0.9]])
        nav.update_robot(RobotState(*turn((0.0, -4.0)), *turn((0.1, 0.3)), 0.0), 0.0)
        nav.update_pedestrians(turn(peds0), 0.0)
        nav.update_pedestrians(turn(peds1), 0.25)
        nav.set_goal(turn((0.5, 4.0)))
        nav.set_walls(turn(np.array([[[-1.0, -5.0], [-1.0, 5.0]]])))
        nav.update_companion(turn((0.3, -3.0)), 0.25)
        nav.step(0.25)
        obs.append(nav.robot.obs)
    for name in ("robot", "humans", "wall_point", "target_prev_pos"):
        np.testing.assert_allclose(getattr(obs[0], name), getattr(obs[1], name), atol=1e-5, err_msg=name)


def test_speed_is_bounded_by_v_pref():
    nav = Navigator(NavigatorConfig(v_pref=0.4), robot=Capture((3.0, 4.0)))
    _ready(nav)
    cmd = nav.step(0.0)
    assert math.hypot(cmd.vx, cmd.vy) == pytest.approx(0.4)


@pytest.mark.parametrize("scenario", ["corridor", "companion"])
def test_observation_equals_the_simulators(scenario):
    """Fed the simulator's world state step by step, the navigator builds the simulator's own observation."""
    from colson.sim.crowd import Crowd
    from colson.sim.scenarios import generate, scenario_walls
    from colson.sim.state import SimParams

    p = SimParams(scenario=scenario, num_humans=3)
    crowd = Crowd(p)
    state = crowd.initial_state([generate(p, "test", 7)], np.array([7]))
    nav = Navigator(NavigatorConfig(align_to_goal=False), robot=Capture())
    nav.set_walls(scenario_walls(p).segments)
    nav.set_goal(state.robot_goal[0])
    for k in range(6):
        t = k * p.dt
        nav.update_robot(RobotState(*state.robot_pos[0], *state.robot_vel[0], 0.0), t)
        nav.update_pedestrians(state.human_pos[0][state.human_mask[0]], t)
        if state.target[0] >= 0:
            nav.update_companion(state.human_pos[0, state.target[0]], t)
        assert nav.step(t).status == "ok"
        got, want = nav.robot.obs, crowd.observe(state)
        for name in ("robot", "humans", "robot_pos", "wall_point", "target_prev_pos"):
            np.testing.assert_allclose(getattr(got, name), getattr(want, name), atol=2e-5,
                                       err_msg=f"{name}, step {k}")
        crowd.step(state, np.array([[0.2, 0.6]]))
    if scenario == "companion":
        assert np.isfinite(got.target_prev_pos).all()
    else:
        assert np.isfinite(got.wall_point).all()


def test_tiny_policy_with_guidance_gives_bounded_finite_commands(tiny_policy):
    def run(**weights):
        nav = Navigator(NavigatorConfig(policy=str(tiny_policy), v_pref=0.5, **weights))
        _ready(nav, peds=((1.0, -2.0), (-1.0, 0.0)))
        nav.set_walls(np.array([[[-0.6, -5.0], [-0.6, 5.0]]]))
        cmds = []
        for k in range(3):
            nav.update_robot(RobotState(0.0, -4.0 + 0.1 * k, 0.0, 0.1, 0.0), 0.25 * k)
            nav.update_pedestrians(np.array([[1.0, -2.0], [-1.0, 0.0]]), 0.25 * k)
            nav.update_companion((1.0, -3.0), 0.25 * k)
            cmds.append(nav.step(0.25 * k))
        return np.array([(c.vx, c.vy) for c in cmds])

    plain, guided = run(), run(wall_weight=1.0, companion_weight=2.0)
    for v in (plain, guided):
        assert np.isfinite(v).all() and (np.linalg.norm(v, axis=1) <= 0.5 + 1e-9).all()
    np.testing.assert_array_equal(plain, run())  # the seed fixes the sampling noise
    assert not np.allclose(plain, guided)
    torch_sampler = run(wall_weight=1.0, companion_weight=2.0, guided_sampler="torch")  # the oracle, to rounding
    np.testing.assert_allclose(guided, torch_sampler, atol=1e-5)
    best_of_4 = run(wall_weight=1.0, companion_weight=2.0, guidance_samples=4)
    assert np.isfinite(best_of_4).all() and (np.linalg.norm(best_of_4, axis=1) <= 0.5 + 1e-9).all()
    np.testing.assert_array_equal(best_of_4, run(wall_weight=1.0, companion_weight=2.0, guidance_samples=4))


def test_policies_the_node_cannot_run_are_refused(tmp_path):
    with pytest.raises(ValueError, match="simulator's state"):
        Navigator(NavigatorConfig(policy="orca"))
    with pytest.raises(FileNotFoundError, match="no policy"):
        Navigator(NavigatorConfig(policy=str(tmp_path / "missing.safetensors")))
    with pytest.raises(ValueError, match="v_pref must be a finite number > 0"):
        NavigatorConfig(v_pref=0.0)
    with pytest.raises(ValueError, match="wall_weight"):
        NavigatorConfig(wall_weight=-1.0)
    assert NavigatorConfig(wall_weight=1.5).guidance == ("wall:1.5",)
    with pytest.raises(ValueError, match="guided_sampler must be one of compiled, torch"):
        NavigatorConfig(guided_sampler="jit")
    with pytest.raises(ValueError, match="guidance_samples must be an integer >= 1"):
        NavigatorConfig(guidance_samples=0)
