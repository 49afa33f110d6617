"""The node's controller without ROS: stop conditions, frames, bounds, observations equal to the simulator's, and
refusal of non-finite or absurd inputs."""

import math
from types import SimpleNamespace as NS

import numpy as np
import pytest

from colson_ros2.conversions import InvalidInput, RobotState, Track, odometry_to_state, rotate
from colson_ros2.navigator import STATUSES, Command, Navigator, NavigatorConfig, read_guidance

NAN, INF = float("nan"), float("inf")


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
    assert nav.step(0.0) == Command(0.0, 0.0, "no_goal")
    nav.set_goal((0.0, 4.0))
    cmd = nav.step(0.1)
    assert cmd.status == "ok" and math.hypot(cmd.vx, cmd.vy) > 0
    assert nav.step(0.6) == Command(0.0, 0.0, "stale_odometry")
    nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), 0.6)
    assert nav.step(0.6).status == "stale_pedestrians"
    nav.update_pedestrians(np.zeros((0, 2)), 0.6)
    nav.update_robot(RobotState(0.1, 3.8, 0.0, 0.0, 0.0), 0.6)  # within 0.3 m
    assert nav.step(0.6) == Command(0.0, 0.0, "goal_reached", "goal 1 at (0, 4)")
    nav.update_robot(RobotState(0.0, 3.0, 0.0, 0.0, 0.0), 0.7)  # drifted away: still done
    assert nav.step(0.7).status == "goal_reached"
    assert not nav.set_goal((0.0, 4.0))  # the same goal repeated
    assert nav.step(0.7).status_line() == "goal_reached: goal 1 at (0, 4)"
    assert nav.set_goal((0.0, -4.0))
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

    plain, guided = run(), run(guidance="wall:1 companion:2")
    for v in (plain, guided):
        assert np.isfinite(v).all() and (np.linalg.norm(v, axis=1) <= 0.5 + 1e-9).all()
    np.testing.assert_array_equal(plain, run())  # the seed fixes the sampling noise
    assert not np.allclose(plain, guided)
    torch_sampler = run(guidance="wall:1 companion:2", guided_sampler="torch")  # the oracle, to rounding
    np.testing.assert_allclose(guided, torch_sampler, atol=1e-5)
    best_of_4 = run(guidance="wall:1, companion:2", guidance_samples=4)
    assert np.isfinite(best_of_4).all() and (np.linalg.norm(best_of_4, axis=1) <= 0.5 + 1e-9).all()
    np.testing.assert_array_equal(best_of_4, run(guidance="wall:1 companion:2", guidance_samples=4))


def test_policies_the_node_cannot_run_are_refused(tmp_path):
    with pytest.raises(ValueError, match="simulator's state"):
        Navigator(NavigatorConfig(policy="orca"))
    with pytest.raises(FileNotFoundError, match="no policy"):
        Navigator(NavigatorConfig(policy=str(tmp_path / "missing.safetensors")))
    with pytest.raises(ValueError, match="v_pref must be a finite number > 0"):
        NavigatorConfig(v_pref=0.0)
    with pytest.raises(ValueError, match="v_pref must be a finite number > 0; got True"):
        NavigatorConfig(v_pref=True)
    with pytest.raises(ValueError, match="guided_sampler must be one of compiled, torch"):
        NavigatorConfig(guided_sampler="jit")
    with pytest.raises(ValueError, match="guidance_samples must be an integer >= 1"):
        NavigatorConfig(guidance_samples=0)


def _moving(cmd):
    return cmd.status == "ok" and math.hypot(cmd.vx, cmd.vy) > 0 and cmd.reason == ""


ROBOT = (0.0, -4.0, 0.0, 0.0, 0.3)
BAD_ROBOTS = [  # (RobotState fields, reason)
    ((NAN, -4.0, 0.0, 0.0, 0.3), "robot position[0] is nan, not a finite number"),
    ((0.0, INF, 0.0, 0.0, 0.3), "robot position[1] is inf, not a finite number"),
    ((0.0, -4.0, -INF, 0.0, 0.3), "robot velocity[0] is -inf, not a finite number"),
    ((0.0, -4.0, 0.0, 0.0, NAN), "robot yaw is nan, not a finite number"),
    ((1e30, -4.0, 0.0, 0.0, 0.3), "|robot position[0]| = 1e+30 m exceeds the bound of 10000 m"),
    ((9e3, -9e3, 0.0, 0.0, 0.3), "robot position (9000, -9000) is 12727.9 m from the origin, beyond the bound of "
                                 "10000 m"),
    ((0.0, -4.0, 0.0, 1e3, 0.3), "|robot velocity[1]| = 1000 m/s exceeds the bound of 100 m/s"),
]


@pytest.mark.parametrize("bad, reason", BAD_ROBOTS)
def test_invalid_odometry_stops_the_robot_until_valid_odometry_arrives(bad, reason):
    nav = Navigator(NavigatorConfig(), robot=Capture())
    _ready(nav, robot=ROBOT[:2], yaw=ROBOT[4])
    assert _moving(nav.step(0.0))
    with pytest.raises(InvalidInput, match="robot"):
        nav.update_robot(RobotState(*bad), 0.1)
    assert nav.step(0.1) == Command(0.0, 0.0, "invalid_odometry", reason)
    assert nav.step(0.2).status == "invalid_odometry"  # lasts: the valid odometry before it is not used
    nav.update_pedestrians(np.array([[1.0, 0.0]]), 0.3)
    nav.update_robot(RobotState(*ROBOT), 0.3)  # recovers by itself
    assert _moving(nav.step(0.3))


@pytest.mark.parametrize("bad, reason", [
    ([[1.0, 0.0], [NAN, 2.0]], "pedestrians[1, 0] is nan, not a finite number"),
    ([[1.0, INF]], "pedestrians[0, 1] is inf, not a finite number"),
    ([[1.0, 0.0], [0.0, -1e30]], "|pedestrians[1, 1]| = 1e+30 m exceeds the bound of 10000 m"),
    ([[8e3, 8e3], [1.0, 0.0]], "pedestrians[0] (8000, 8000) is 11313.7 m from the origin, beyond the bound of "
                               "10000 m")])
def test_invalid_pedestrians_stop_the_robot_until_valid_ones_arrive(bad, reason):
    nav = Navigator(NavigatorConfig(), robot=Capture())
    _ready(nav, peds=((1.0, 0.0),))
    with pytest.raises(InvalidInput):
        nav.update_pedestrians(np.array(bad), 0.1)
    nav.update_robot(RobotState(*ROBOT), 0.1)
    assert nav.step(0.1) == Command(0.0, 0.0, "invalid_pedestrians", reason)
    nav.update_pedestrians(np.array([[1.1, 0.0]]), 0.25)
    assert _moving(nav.step(0.25))
    # the refused message left no trace: the velocity is differenced against the last valid one, at t = 0
    np.testing.assert_allclose(nav.robot.obs.humans[0, 0, 2:], rotate((0.1 / 0.25, 0.0), nav._angle), atol=1e-6)


@pytest.mark.parametrize("bad, reason", [((NAN, 4.0), "goal[0] is nan, not a finite number"),
                                         ((0.0, -INF), "goal[1] is -inf, not a finite number"),
                                         ((1e30, 1e30), "|goal[0]| = 1e+30 m exceeds the bound of 10000 m"),
                                         ((-8e3, 7e3), "goal (-8000, 7000) is 10630.1 m from the origin")])
def test_an_invalid_goal_stops_the_robot_until_a_valid_goal_arrives(bad, reason):
    nav = Navigator(NavigatorConfig(), robot=Capture())
    _ready(nav)
    assert _moving(nav.step(0.0))
    angle = nav._angle
    with pytest.raises(InvalidInput, match="goal"):
        nav.set_goal(bad)
    cmd = nav.step(0.1)
    assert cmd[:3] == (0.0, 0.0, "invalid_goal") and cmd.reason.startswith(reason)  # not to the goal it replaced
    nav.set_goal((0.0, 4.0))  # the same goal again ends the refusal and changes nothing else
    assert _moving(nav.step(0.2)) and nav._angle == angle


def test_a_refused_first_message_reads_invalid_not_missing():
    nav = Navigator(NavigatorConfig(), robot=Capture())
    with pytest.raises(InvalidInput):
        nav.update_robot(RobotState(NAN, 0.0, 0.0, 0.0, 0.0), 0.0)
    assert nav.step(0.0).status == "invalid_odometry"
    assert nav.step(5.0).status == "invalid_odometry"  # until valid odometry arrives, however long
    nav.update_robot(RobotState(*ROBOT), 5.0)
    assert nav.step(5.0).status == "no_pedestrians"
    with pytest.raises(InvalidInput):
        nav.set_goal((INF, 0.0))
    nav.update_pedestrians(np.zeros((0, 2)), 5.0)
    assert nav.step(5.0).status == "invalid_goal"


def test_refusals_are_reported_in_the_order_of_statuses():
    nav = Navigator(NavigatorConfig(), robot=Capture())
    _ready(nav)
    for call in (lambda: nav.set_goal((NAN, 0.0)), lambda: nav.update_pedestrians([[INF, 0.0]], 0.0),
                 lambda: nav.update_robot(RobotState(NAN, 0.0, 0.0, 0.0, 0.0), 0.0)):
        with pytest.raises(InvalidInput):
            call()
    statuses = []
    for fix in (lambda: nav.update_robot(RobotState(*ROBOT), 0.0), lambda: nav.update_pedestrians([[1.0, 0.0]], 0.1),
                lambda: nav.set_goal((0.0, 4.0))):
        statuses.append(nav.step(0.1).status)
        fix()
    statuses.append(nav.step(0.1).status)
    assert statuses == ["invalid_odometry", "invalid_pedestrians", "invalid_goal", "ok"]
    assert [STATUSES.index(s) for s in statuses[:3]] == sorted(STATUSES.index(s) for s in statuses[:3])


def test_refuse_takes_a_conversion_failure_upstream():
    """The node's path: the conversion of the message raises, and the navigator is told."""
    nav = Navigator(NavigatorConfig(), robot=Capture())
    _ready(nav)
    msg = NS(pose=NS(pose=NS(position=NS(x=0.0, y=-4.0, z=0.0), orientation=NS(x=0.0, y=0.0, z=0.0, w=0.0))),
             twist=NS(twist=NS(linear=NS(x=0.0, y=0.0, z=0.0), angular=NS(x=0.0, y=0.0, z=0.0))))
    with pytest.raises(InvalidInput) as exc:
        odometry_to_state(msg)
    nav.refuse("odometry", str(exc.value))
    cmd = nav.step(0.0)
    assert (cmd.vx, cmd.vy, cmd.status) == (0.0, 0.0, "invalid_odometry") and "zero norm" in cmd.reason
    assert cmd.status_line() == f"invalid_odometry: {cmd.reason}"
    nav.refuse("walls", "walls[3] is nan, not a finite number")  # optional: the last valid walls stand
    nav.refuse("companion", "point.x is nan, not a finite number")
    nav.update_robot(RobotState(*ROBOT), 0.0)
    assert _moving(nav.step(0.0)) and nav.step(0.0).status_line() == "ok"
    with pytest.raises(ValueError, match="source must be one of odometry, pedestrians, goal, walls, companion"):
        nav.refuse("lidar", "?")


def test_invalid_walls_and_companion_are_refused_and_the_last_valid_ones_stand():
    nav = Navigator(NavigatorConfig(), robot=Capture())
    _ready(nav)
    walls = np.array([[[-1.0, -5.0], [-1.0, 5.0]]])
    nav.set_walls(walls)
    nav.update_companion((0.5, -3.0), 0.0)
    with pytest.raises(InvalidInput, match=r"walls\[0, 1, 0\] is nan"):
        nav.set_walls(np.array([[[-1.0, -5.0], [NAN, 5.0]]]))
    with pytest.raises(InvalidInput, match=r"companion target\[1\] is inf"):
        nav.update_companion((0.5, INF), 0.1)
    with pytest.raises(InvalidInput, match="exceeds the bound"):
        nav.update_companion((1e30, 0.0), 0.1)
    assert _moving(nav.step(0.1))
    obs = nav.robot.obs
    assert np.isfinite(obs.wall_point).all() and np.isfinite(obs.target_prev_pos).all()
    np.testing.assert_allclose(obs.wall_point[0], rotate((-1.0, -4.0), nav._angle), atol=1e-9)
    np.testing.assert_allclose(obs.target_prev_pos[0], rotate((0.5, -3.0), nav._angle), atol=1e-9)


@pytest.mark.parametrize("v", [(NAN, 0.5), (0.0, INF), (-INF, NAN)])
def test_a_nan_or_inf_action_stops_the_robot(v):
    policy = Capture(v)
    nav = Navigator(NavigatorConfig(), robot=policy)
    _ready(nav)
    cmd = nav.step(0.0)
    assert (cmd.vx, cmd.vy, cmd.status) == (0.0, 0.0, "non_finite_action") and "the policy returned" in cmd.reason
    policy.v = np.array([0.0, 0.5])
    assert _moving(nav.step(0.1))


def test_tiny_policy_is_finite_up_to_the_coordinate_bound_and_absurd_inputs_never_reach_it(tiny_policy):
    """Up to the bound the policy works; coordinates of 1e30 made it return NaN before they were refused."""
    nav = Navigator(NavigatorConfig(policy=str(tiny_policy)))
    for scale in (1.0, 1e2, 7e3):  # (7000, -7000) is 9900 m from the origin
        nav.update_robot(RobotState(scale, -scale, 0.0, 0.0, 0.0), 0.0)
        nav.update_pedestrians(np.array([[scale - 1, -scale + 1], [-scale, scale]]), 0.0)
        nav.set_goal((-scale, scale))
        nav.set_walls(np.array([[[-scale, -scale], [scale, scale]]]))
        cmd = nav.step(0.0)
        assert cmd.status == "ok" and np.isfinite([cmd.vx, cmd.vy]).all() and math.hypot(cmd.vx, cmd.vy) > 0
    with pytest.raises(InvalidInput):
        nav.update_robot(RobotState(1e30, -1e30, 0.0, 0.0, 0.0), 0.1)
    assert nav.step(0.1)[:3] == (0.0, 0.0, "invalid_odometry")


def test_a_new_goal_ends_the_last_goals_goal_reached_at_once():
    nav = Navigator(NavigatorConfig(), robot=Capture())
    _ready(nav, robot=(0.0, 3.9), goal=(0.0, 4.0))
    assert nav.step(0.0).status_line() == "goal_reached: goal 1 at (0, 4)" and nav.goal_id == 1
    assert nav.set_goal((2.0, 1.0))
    assert nav.check(0.0) == Command(0.0, 0.0, "ok") and nav.goal_id == 2  # before any step
    nav.update_robot(RobotState(2.0, 1.1, 0.0, 0.0, 0.3), 0.1)
    assert nav.step(0.1).status_line() == "goal_reached: goal 2 at (2, 1)"
    np.testing.assert_array_equal(nav.goal, [2.0, 1.0])


def _tracked(**cfg):
    nav = Navigator(NavigatorConfig(pedestrian_input="tracks", **cfg), robot=Capture())
    nav.set_goal((0.0, 4.0))
    return nav


def test_tracks_keep_the_latest_message_per_id_and_drop_old_ones():
    nav = _tracked(track_timeout=1.0)
    nav.update_robot(RobotState(0.0, -4.0, 0.1, 0.2, 0.0), 0.0)
    assert nav.step(0.0).status == "no_pedestrians"
    nav.update_track(Track("a", (1.0, 0.0), (0.5, 0.0)), 0.0)
    nav.update_track(Track("b", (-1.0, 1.0), (0.0, -0.5)), 0.0)
    nav.update_track(Track("a", (1.1, 0.0), (0.4, 0.0)), 0.1)  # a newer message of a replaces the older
    assert _moving(nav.step(0.1))
    np.testing.assert_allclose(nav.robot.obs.humans[0], [[1.1, 4.0, 0.3, -0.2], [-1.0, 5.0, -0.1, -0.7]],
                               atol=1e-6)  # relative to the robot, velocities as the tracker gave them
    nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), 1.05)
    nav.update_track(Track("a", (1.2, 0.0), (0.4, 0.0)), 1.05)
    assert _moving(nav.step(1.05))
    assert nav.robot.obs.humans.shape == (1, 1, 4)  # b, not heard of for over a second, has left
    nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), 1.6)
    assert nav.step(1.6).status == "stale_pedestrians"  # no message of any track for 0.55 s
    nav.update_track(None, 1.6)  # the tracker's heartbeat: the update is complete
    assert _moving(nav.step(1.6))
    nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), 2.2)
    nav.update_track(None, 2.2)
    assert _moving(nav.step(2.2)) and nav.robot.obs.humans.shape == (1, 0, 4)  # nobody around, and fresh


def test_a_refused_track_stops_the_robot_until_that_id_is_valid_again_or_gone():
    nav = _tracked(track_timeout=1.0)
    nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), 0.0)
    nav.update_track(Track("a", (1.0, 0.0), (0.0, 0.0)), 0.0)
    nav.update_track(Track("b", (2.0, 0.0), (0.0, 0.0)), 0.0)
    with pytest.raises(InvalidInput, match=r"track 'a' velocity\[1\] is nan"):
        nav.update_track(Track("a", (1.0, 0.0), (0.0, NAN)), 0.1)
    nav.refuse_track("a", "twist.twist.linear.y is nan, not a finite number", 0.1)
    cmd = nav.step(0.1)
    assert cmd.status_line() == "invalid_pedestrians: track 'a': twist.twist.linear.y is nan, not a finite number"
    assert (cmd.vx, cmd.vy) == (0.0, 0.0)
    nav.update_track(Track("b", (2.0, 0.1), (0.0, 0.0)), 0.2)  # another track's valid message is not enough
    assert nav.step(0.2).status == "invalid_pedestrians"
    nav.update_track(Track("a", (1.0, 0.1), (0.0, 0.4)), 0.3)
    assert _moving(nav.step(0.3))
    nav.refuse_track("b", "pose.pose.position.x is inf, not a finite number", 0.4)
    assert nav.step(0.4).status == "invalid_pedestrians"
    for t in (0.8, 1.2, 1.5):  # b is never heard of again: after track_timeout it is gone, refusal and all
        nav.update_robot(RobotState(0.0, -4.0, 0.0, 0.0, 0.0), t)
        nav.update_track(Track("a", (1.0, 0.1), (0.0, 0.4)), t)
    assert _moving(nav.step(1.5)) and nav.robot.obs.humans.shape == (1, 1, 4)


def test_a_unicycle_policy_sees_its_heading_and_commands_speed_and_turn_rate():
    sim = NS(kinematics="unicycle", max_rotation=math.pi / 4, dt=0.25)
    nav = Navigator(NavigatorConfig(), robot=Capture((0.6, 0.1)), sim=sim)
    _ready(nav, robot=(1.0, 1.0), goal=(4.0, 1.0), yaw=0.3)  # the goal lies along +x: the policy frame turns by pi/2
    cmd = nav.step(0.0)
    assert nav.robot.obs.robot[0, 4] == pytest.approx(0.3)  # heading 0.3 + pi/2 less the goal's pi/2
    assert cmd.status == "ok" and (cmd.vx, cmd.vy, cmd.wz) == pytest.approx((0.6, 0.0, 0.4))
    holonomic = Navigator(NavigatorConfig(), robot=Capture((0.0, 0.6)))
    _ready(holonomic, robot=(1.0, 1.0), goal=(4.0, 1.0), yaw=0.3)
    assert holonomic.step(0.0).wz == 0.0 and holonomic.robot.obs.robot[0, 4] == pytest.approx(math.pi / 2)


def test_a_unicycle_checkpoint_is_driven_with_its_kinematics(tiny_unicycle_policy):
    nav = Navigator(NavigatorConfig(policy=str(tiny_unicycle_policy)))
    assert nav.kinematics == "unicycle"
    _ready(nav)
    cmd = nav.step(0.0)
    assert cmd.status == "ok" and cmd.vy == 0.0 and abs(cmd.vx) <= 1.0 and abs(cmd.wz) <= math.pi / 4 / 0.25 + 1e-9


def test_the_shipped_unicycle_policy_heads_for_its_goal():
    nav = Navigator(NavigatorConfig(policy="qsm-a-unicycle"))
    assert nav.kinematics == "unicycle"
    _ready(nav, robot=(0.0, 0.0), goal=(4.0, 0.0), yaw=math.pi / 2)  # facing +y, the goal along +x
    cmd = nav.step(0.0)
    assert cmd.status == "ok" and cmd.vy == 0.0 and 0.0 <= cmd.vx <= 1.0
    assert -math.pi / 4 / 0.25 - 1e-9 <= cmd.wz < 0.0  # turns right, toward the goal


def test_warm_up_runs_the_policy_and_leaves_the_first_real_step_as_it_was(tiny_policy):
    cfg = NavigatorConfig(policy=str(tiny_policy), guidance="wall:1")
    cold, warm = Navigator(cfg), Navigator(cfg)
    warm.warm_up()
    assert warm.status(0.0) == "no_odometry" and warm.goal is None
    for nav in (cold, warm):
        _ready(nav)
        nav.set_walls(np.array([[[-1.0, -5.0], [-1.0, 5.0]]]))
    assert cold.step(0.0) == warm.step(0.0) and cold.step(0.25) == warm.step(0.25)


def test_reconfigure_rebuilds_the_policy_for_new_guidance_and_refuses_configure_fields(tiny_policy):
    nav = Navigator(NavigatorConfig(policy=str(tiny_policy)))
    unguided = nav.robot
    nav.reconfigure(NavigatorConfig(policy=str(tiny_policy), v_pref=0.4))
    assert nav.robot is unguided and nav.cfg.v_pref == 0.4
    nav.reconfigure(NavigatorConfig(policy=str(tiny_policy), v_pref=0.4, guidance="companion:2"))
    assert nav.robot is not unguided and nav.robot.terms == (("companion", 2.0),)
    for change in ({"policy": "qsm"}, {"period": 0.1}, {"pedestrian_input": "tracks"}):
        with pytest.raises(ValueError, match=f"{next(iter(change))} cannot change while the navigator runs"):
            nav.reconfigure(NavigatorConfig(**{"policy": str(tiny_policy), **change}))
    assert nav.cfg.guidance == "companion:2"


@pytest.mark.parametrize("text, want", [
    ("", ()), ("wall:2", (("wall", 2.0),)), ("wall companion:60", (("wall", 300.0), ("companion", 60.0))),
    (" companion, wall:0 ", (("companion", 60.0), ("wall", 0.0)))])
def test_guidance_terms_read_as_colson_reads_them(text, want):
    """A bare name takes the shipped qsm-a's tuned weight, as `colson eval --guidance wall` does."""
    assert read_guidance(text, "qsm-a") == want


@pytest.mark.parametrize("text, message", [
    ("walls", "unknown term 'walls'"), ("wall:x", "guidance weight must be a number"),
    ("wall:-1", "finite number >= 0"), ("wall:inf", "finite number >= 0"), ("wall wall:2", "each NAME once"),
    (3.0, "got 3.0")])
def test_bad_guidance_terms_are_refused_naming_the_allowed_ones(text, message):
    with pytest.raises(ValueError, match=r"^guidance must be NAME\[:WEIGHT\] terms separated by spaces, NAME one of "
                                         r"wall, companion and WEIGHT a finite number >= 0") as info:
        NavigatorConfig(guidance=text)
    assert message in str(info.value)
