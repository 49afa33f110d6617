"""Non-finite and absurd inputs never reach a robot: policy.act / act_one / world_observation and build_guidance
refuse them with a ValueError naming the argument; the padded pedestrian slots and the NaN "no wall / no target"
rows stay legal; a non-finite action never leaves a policy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from colson.guidance.costs import build_guidance
from colson.policy import check_observation, load_policy, world_observation
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import MAX_COORD, SimParams

ROBOT = (0.0, -4.0, 0.0, 0.0, 0.0, 4.0, 0.0)
HUMANS = [[1.0, 0.0, 0.0, 0.5], [-1.0, 1.0, 0.2, 0.0]]


@pytest.fixture(scope="module")
def policy():
    return load_policy("qsm-a")


@pytest.mark.parametrize("robot,humans,match", [
    ((np.nan, -4.0, 0.0, 0.0, 0.0, 4.0, 0.0), HUMANS, r"robot_state\[0\] \(px\) must be finite; got nan"),
    ((0.0, -4.0, 0.0, 0.0, np.inf, 4.0, 0.0), HUMANS, r"robot_state\[4\] \(gx\) must be finite; got inf"),
    ((1e30, -4.0, 0.0, 0.0, 0.0, 4.0, 0.0), HUMANS, r"robot_state\[0\] \(px\) must be at most 10000 in magnitude"),
    ((0.0, -4.0, 0.0, 0.0, 0.0, 4.0, -np.inf), HUMANS, r"robot_state\[6\] \(theta\) must be finite"),
    (ROBOT, [[np.nan, 0.0, 0.0, 0.0]], r"human_states must be finite; got nan at index \(0, 0\)"),
    (ROBOT, [[0.0, 0.0, 0.0, 1e30]], r"human_states must be at most 10000 in magnitude; got 1e\+30"),
    (ROBOT[:6], HUMANS, r"robot_state must be the 7 numbers \(px, py, vx, vy, gx, gy, theta\); got shape \(6,\)"),
    (ROBOT, [[1.0, 2.0, 3.0]], r"human_states must have shape \(N, 4\)"),
    ((0.0, -4.0, 0.0, 0.0, 0.0, 4.0, 1j), HUMANS, "robot_state must hold real numbers; got complex numbers"),
    (ROBOT, np.ones((1, 4), bool), "human_states must hold real numbers, not booleans"),
    (("a",) * 7, HUMANS, "robot_state must hold real numbers"),
])
def test_act_one_refuses_non_finite_and_absurd_inputs(policy, robot, humans, match):
    with pytest.raises(ValueError, match=match):
        policy.act_one(robot, humans)


def test_act_one_at_the_bounds_is_finite(policy):
    big = MAX_COORD
    vx, vy = policy.act_one((big, big, big, -big, -big, -big, big), [[-big, big, big, -big]])
    assert np.isfinite([vx, vy]).all() and np.hypot(vx, vy) <= policy.v_pref + 1e-9
    vx, vy = policy.act_one(ROBOT, [])  # no pedestrians
    assert np.isfinite([vx, vy]).all()


def test_world_observation_guidance_inputs():
    obs = world_observation(ROBOT, HUMANS)
    assert np.isnan(obs.wall_point).all() and np.isnan(obs.target_prev_pos).all()  # none, by design
    world_observation(ROBOT, HUMANS, wall_point=(3.0, -4.0), target_prev=(1.0, -4.0))
    with pytest.raises(ValueError, match=r"wall_point must be finite \(or a whole row of NaN for none\); got inf"):
        world_observation(ROBOT, HUMANS, wall_point=(np.inf, 0.0))
    with pytest.raises(ValueError, match="wall_point must be finite"):
        world_observation(ROBOT, HUMANS, wall_point=(np.nan, 0.0))  # half a point is not "none"
    with pytest.raises(ValueError, match="target_prev must be at most 10000 in magnitude"):
        world_observation(ROBOT, HUMANS, target_prev=(1e30, 0.0))
    with pytest.raises(ValueError, match=r"wall_point must have shape \(2,\)"):
        world_observation(ROBOT, HUMANS, wall_point=(1.0, 2.0, 3.0))


def test_act_checks_only_the_real_pedestrians_and_the_real_guidance_rows(policy):
    env = BatchedCrowdEnv(SimParams.for_scenario("corridor"), 3, split="test")
    obs = env.reset()
    obs.mask[:, 1:] = False
    obs.humans[:, 1:] = np.nan  # padding may hold anything
    obs.wall_point[1] = np.nan  # a row without a wall
    check_observation(obs)
    assert np.isfinite(policy.act(obs)).all()
    bad = env.reset()
    bad.humans[2, 0, 1] = np.inf
    with pytest.raises(ValueError, match=r"obs.humans must be finite; got inf at index \(2, 0, 1\)"):
        policy.act(bad)
    bad = env.reset()
    bad.robot[0, 0] = np.nan
    with pytest.raises(ValueError, match=r"obs.robot must be finite; got nan at index \(0, 0\)"):
        policy.act(bad)
    bad = env.reset()
    bad.robot_pos[1, 1] = 1e30
    with pytest.raises(ValueError, match="obs.robot_pos must be at most 10000 in magnitude"):
        policy.act(bad)
    bad = env.reset()
    bad.mask = bad.mask.astype(float) * 0.5
    with pytest.raises(ValueError, match="obs.mask must be booleans"):
        policy.act(bad)
    with pytest.raises(TypeError, match="a dict with keys robot, humans and mask"):
        policy.act({"robot": obs.robot})  # a Gymnasium observation lacking keys
    with pytest.raises(TypeError, match="obs must be a colson.sim.state.Observation"):
        policy.act([obs.robot])


def test_build_guidance_refuses_non_finite_inputs_but_not_the_none_rows():
    params = SimParams.for_scenario("corridor")
    env = BatchedCrowdEnv(params, 2, split="test")
    obs = env.reset()
    obs.wall_point[0] = np.nan  # no wall: allowed, costs 0
    assert len(build_guidance([("wall", 1.0), ("companion", 1.0)], obs, params)) == 2
    obs.wall_point[1, 0] = np.inf
    with pytest.raises(ValueError, match=r"obs.wall_point must be finite \(or a whole row of NaN for none\)"):
        build_guidance([("wall", 1.0)], obs, params)
    assert build_guidance([("wall", 0.0)], obs, params) == []  # a dropped term reads nothing
    obs = env.reset()
    obs.robot_pos[0, 0] = np.nan
    with pytest.raises(ValueError, match="obs.robot_pos must be finite"):
        build_guidance([("companion", 1.0)], obs, params)
    obs = env.reset()
    obs.target_prev_pos[1] = (1e30, 0.0)
    with pytest.raises(ValueError, match="obs.target_prev_pos must be at most 10000"):
        build_guidance([("companion", 1.0)], obs, params)
    with pytest.raises(ValueError, match=r"v_pref must be a finite number in \(0, 100\]"):
        build_guidance([("wall", 1.0)], env.reset(), params, v_pref=float("nan"))
    with pytest.raises(ValueError, match="guidance weight must be a number; got 'heavy'"):
        build_guidance([("wall", "heavy")], env.reset(), params)


def test_nan_weights_never_give_a_silent_nan_action():
    broken = load_policy("qsm-a")
    with torch.no_grad():
        next(broken.actor.parameters()).fill_(float("nan"))
    with pytest.raises(RuntimeError, match="non-finite action .* from policy qsm-a"):
        broken.act_one(ROBOT, HUMANS)


def test_act_one_rng_must_be_a_generator(policy):
    with pytest.raises(TypeError, match="rng must be a numpy.random.Generator"):
        policy.act_one(ROBOT, HUMANS, rng=0)
    a = policy.act_one(ROBOT, HUMANS, rng=np.random.default_rng([0, 0]))
    assert a == policy.act_one(ROBOT, HUMANS, rng=np.random.default_rng([0, 0]))
