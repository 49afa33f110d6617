"""What every entry of `colson.guidance.COSTS` keeps, parametrised over the registry, so that a new cost is held to
it with no test of its own: its compiled gradient equals autograd of its torch cost, the compiled guided chain
equals the torch sampler, weight 0 gives exactly the unguided actions, rows without its input are left alone,
and the scenarios it names are the ones whose observations have that input; under both kinematics, holonomic
(Eq. (0) of `colson.guidance.costs`) and unicycle ((0u), steered from each row's world heading)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from colson.algos.common import action_to_command, obs_to_tensors
from colson.config import TrainConfig
from colson.guidance import COSTS
from colson.guidance.costs import ActionMap, build_guidance, world_heading
from colson.guidance.kernel import cost_gradient, guided_chain
from colson.guidance.rollout import GuidedDiffusionRobot, row_noise
from colson.policy import DiffusionPolicy
from colson.sim.env import BatchedCrowdEnv
from colson.sim.state import SCENARIOS, Observation, SimParams
from tests.guidance.test_guided_sampling import CROWD, PARAMS, K, directions, make_obs, rngs
from tests.guidance.test_guided_sampling import make_policy as holonomic_policy
from tests.guidance.test_kernel import steep_actor

NAMES = list(COSTS)
KINEMATICS = ["holonomic", "unicycle"]
ROBOTS = [("holonomic", "disc"), ("holonomic", "box"), ("unicycle", "disc")]  # (kinematics, holonomic_limit)


def make_policy(actor, kinematics: str = "holonomic", v_pref: float = 1.0) -> DiffusionPolicy:
    if kinematics == "holonomic":
        return holonomic_policy(actor, v_pref)
    return DiffusionPolicy(actor, TrainConfig(sim=SimParams(robot_v_pref=v_pref, kinematics="unicycle")))


def both_chains(actor, obs, terms, kinematics: str, v_pref: float = 1.0, noise_seed: int = 3, limit: str = "disc"):
    """(compiled, torch) guided chains of the same noise, the costs mapping actions by `kinematics` (and a
    holonomic robot's `limit`)."""
    t = obs_to_tensors(obs)
    guidance = build_guidance(terms, obs, SimParams(robot_v_pref=v_pref, holonomic_limit=limit), v_pref=v_pref,
                              kinematics=kinematics)
    noise = torch.randn(K + 1, obs.batch_size, 2, generator=torch.Generator().manual_seed(noise_seed))
    with torch.no_grad():
        ref = actor.sample(t.robot, t.humans, t.mask, noise=noise, guidance=guidance)
        got = actor.sample(t.robot, t.humans, t.mask, noise=noise, guidance=guidance, sampler=guided_chain)
    return got, ref


def with_input(name: str, b: int, seed: int, none=(), near=(0.2, 1.5)) -> Observation:
    """make_obs's rows with this cost's input 0.2-1.5 m from the robot in random directions, NaN in rows `none`."""
    obs = make_obs(b, seed=seed)
    dist = np.random.default_rng(seed).uniform(*near, (b, 1))
    point = obs.robot_pos + dist * directions(b, seed + 1)
    point[list(none)] = np.nan
    return dataclasses.replace(obs, **{COSTS[name].input: point})


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("v_pref", [1.0, 0.7])
@pytest.mark.parametrize("kinematics,limit", ROBOTS)
def test_compiled_gradient_equals_autograd_of_the_torch_cost(name, v_pref, kinematics, limit):
    b, none = 40, range(0, 40, 5)
    obs = with_input(name, b, seed=1, none=none)
    guidance = build_guidance([(name, 2.5)], obs, PARAMS.replace(holonomic_limit=limit), v_pref=v_pref,
                              kinematics=kinematics)
    # x0_hat inside and outside the unit disc and the box (Eqs. (0) and (0u) clip there), as QSM's often lies;
    # then exactly on the box's edges, where the clip's derivative is taken as torch.clamp's
    x0 = np.random.default_rng(2).uniform(-1.8, 1.8, (b, 2))
    x0[1:b:7, 0], x0[2:b:7, 1], x0[3:b:7] = 1.0, -1.0, (-1.0, 1.0)
    x = torch.tensor(x0, requires_grad=True)
    (want,) = torch.autograd.grad(sum(w * fn(x, 0) for fn, w in guidance).sum(), x)
    got = cost_gradient(guidance, x0)
    np.testing.assert_allclose(got, want.numpy(), rtol=1e-9, atol=1e-12)
    rows = np.setdiff1d(np.arange(b), list(none))
    assert (got[list(none)] == 0).all() and (want.numpy()[list(none)] == 0).all()  # no input, no gradient
    assert (np.abs(got[rows]).sum(axis=1) > 0).sum() >= 5  # while rows with it are steered


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("kinematics,limit", ROBOTS)
def test_compiled_chain_equals_the_torch_sampler(name, kinematics, limit):
    obs = with_input(name, 12, seed=3, none=(4,))
    got, ref = both_chains(steep_actor(), obs, ((name, 20.0),), kinematics, limit=limit)
    assert torch.allclose(got, ref, atol=1e-3), (got - ref).abs().max()
    assert (got - ref).abs().median() < 1e-5
    unguided, _ = both_chains(steep_actor(), obs, (), kinematics)
    assert (got - unguided).abs().max() > 0.05


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("sampler", ["compiled", "torch"])
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_weight_zero_is_exactly_unguided(name, sampler, kinematics):
    b = 6
    policy = make_policy(steep_actor(), kinematics)
    obs = with_input(name, b, seed=4)
    base = policy.act(obs, noise=row_noise(rngs(b), K))
    for samples in (1, 3):
        robot = GuidedDiffusionRobot(policy, [(name, 0.0)], sampler=sampler, samples=samples)
        np.testing.assert_array_equal(robot.act(obs, None, CROWD, rngs(b)), base)
    assert not np.allclose(GuidedDiffusionRobot(policy, [(name, 50.0)], sampler=sampler)
                           .act(obs, None, CROWD, rngs(b)), base, atol=1e-3)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("kinematics", KINEMATICS)
def test_rows_without_the_input_are_left_alone(name, kinematics):
    b, none = 8, [1, 2, 6]
    policy = make_policy(steep_actor(), kinematics)
    robot = GuidedDiffusionRobot(policy, [(name, 50.0)])
    guided = robot.act(with_input(name, b, seed=5, none=none), None, CROWD, rngs(b))
    alone = robot.act(with_input(name, b, seed=5, none=range(b)), None, CROWD, rngs(b))
    plain = policy.act(make_obs(b, seed=5), noise=row_noise(rngs(b), K))
    # Rows without the input: the same bits as in a batch where no row has it, and the unguided actions to the
    # rounding of the guided chain's unfused steps; the other rows move.
    np.testing.assert_array_equal(guided[none], alone[none])
    np.testing.assert_allclose(guided[none], plain[none], atol=1e-5)
    others = np.setdiff1d(np.arange(b), none)
    assert np.abs(guided[others] - plain[others]).max() > 1e-2


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("samples", [1, 3])
def test_a_unicycle_policy_is_guided_by_its_own_velocity(name, samples):
    # The unicycle mapping, not Eq. (0): the costs are built with the policy's kinematics whatever the crowd's
    # params say, and best of N ranks its chains by the actions behind the commands.
    b = 6
    obs = with_input(name, b, seed=6)
    policy = make_policy(steep_actor(), "unicycle")
    robot = GuidedDiffusionRobot(policy, [(name, 50.0)], samples=samples)
    got = robot.act(obs, None, CROWD, rngs(b))
    plain = policy.act(obs, noise=row_noise(rngs(b), K))
    assert (got[:, 0] >= 0).all() and (np.abs(got[:, 1]) <= policy.config.sim.max_rotation + 1e-12).all()
    assert np.abs(got - plain).max() > 1e-2
    if samples == 1:
        terms = build_guidance([(name, 50.0)], obs, PARAMS, v_pref=policy.v_pref, kinematics="unicycle")
        want = policy.act(obs, guidance=terms, noise=row_noise(rngs(b), K), row_exact=True)
        np.testing.assert_array_equal(got, want)
        holonomic = build_guidance([(name, 50.0)], obs, PARAMS, v_pref=policy.v_pref)
        assert np.abs(policy.act(obs, guidance=holonomic, noise=row_noise(rngs(b), K), row_exact=True)
                      - got).max() > 1e-3


def test_the_unicycle_velocity_is_the_one_the_simulator_moves_with():
    # Eq. (0u) from the observation alone (world_heading undoes the heading feature) equals the robot's velocity
    # over the next step, for actions inside the box, on its edges and outside it (clipped).
    params = SimParams.for_scenario("corridor").replace(kinematics="unicycle")
    env = BatchedCrowdEnv(params, num_envs=16, seed=0)
    obs = env.reset()
    rs = np.random.default_rng(7)
    for _ in range(3):
        a = rs.uniform(-1.3, 1.3, (16, 2))
        a[::5] = np.sign(a[::5])
        want = ActionMap(params.robot_v_pref, params.max_rotation, world_heading(obs, "unicycle")) \
            .velocity_fn()(torch.tensor(a)).numpy()
        obs, *_ = env.step(action_to_command(a, params))
        np.testing.assert_allclose(env.state.robot_vel, want, atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_its_scenarios_are_those_whose_observations_have_its_input(name):
    cost = COSTS[name]
    assert cost.input in {f.name for f in dataclasses.fields(Observation)}
    assert cost.scenarios and set(cost.scenarios) <= set(SCENARIOS) and cost.needs
    for scenario in SCENARIOS:
        obs = BatchedCrowdEnv(SimParams.for_scenario(scenario), num_envs=3, seed=0).reset()
        has = np.isfinite(getattr(obs, cost.input)).all(axis=1)
        assert has.all() if scenario in cost.scenarios else not has.any(), scenario


def test_the_registry_is_read_only():
    with pytest.raises(TypeError):
        COSTS["other"] = COSTS["wall"]
