"""Guided sampling through a small random-weight DiffusionActor: gradients, exactness at weight 0, direction."""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from colson.algos.common import obs_to_tensors
from colson.config import TrainConfig
from colson.guidance.costs import build_guidance, companion_cost, wall_cost
from colson.guidance.kernel import guided_chain
from colson.guidance.rollout import GuidedDiffusionRobot, row_noise
from colson.nets.denoiser import DenoiserConfig, DiffusionActor
from colson.nets.gnn import GNNConfig
from colson.nets.schedule import sample
from colson.policy import DiffusionPolicy
from colson.sim.state import Observation, SimParams

K = 20
PARAMS = SimParams()
CROWD = SimpleNamespace(params=PARAMS)  # GuidedDiffusionRobot reads only crowd.params


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    # Autograd at B ~ 100 is dominated by thread hand-offs on a shared 2-core machine (about 80x slower).
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def make_actor(seed: int = 0) -> DiffusionActor:
    torch.manual_seed(seed)
    return DiffusionActor(DenoiserConfig(hidden=(32, 32), num_steps=K), GNNConfig(hidden=16, embed=8, layers=1))


@pytest.fixture(scope="module")
def actor() -> DiffusionActor:
    return make_actor()


def make_policy(actor, v_pref: float = 1.0) -> DiffusionPolicy:
    return DiffusionPolicy(actor, TrainConfig(sim=SimParams(robot_v_pref=v_pref)))


def directions(b: int, seed: int) -> np.ndarray:
    ang = np.random.default_rng(seed).uniform(0, 2 * np.pi, b)
    return np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (B, 2) unit vectors


def make_obs(b: int, seed: int = 0, wall_point=None, target_prev_pos=None) -> Observation:
    rs = np.random.default_rng(seed)
    robot_pos = rs.uniform(-3, 3, (b, 2))
    nan = np.full((b, 2), np.nan)
    return Observation(robot=rs.normal(size=(b, 5)).astype(np.float32),
                       humans=rs.normal(size=(b, 3, 4)).astype(np.float32), mask=np.ones((b, 3), bool),
                       robot_pos=robot_pos,
                       wall_point=nan if wall_point is None else robot_pos + wall_point,
                       target_prev_pos=nan if target_prev_pos is None else robot_pos + target_prev_pos)


def rngs(b: int, seed: int = 7, first: int = 0) -> list[np.random.Generator]:
    return [np.random.default_rng([seed, first + i]) for i in range(b)]


def test_guidance_gradient_through_network_matches_finite_differences(actor):
    # The sampler's guidance gradient is d/dx_k of J(x0_hat(x_k)), through eps_theta. float32 network, so
    # central differences with h = 1e-2 (curvature error ~h^2, rounding ~1e-7 / h). J_w jumps where
    # v_before . v changes sign, so each row's wall is put 40 degrees off its unguided heading: every row sits
    # inside the smooth "approaching" branch.
    b, j = 6, 3
    obs = make_obs(b, seed=1, target_prev_pos=directions(b, 2))
    t = obs_to_tensors(obs)
    with torch.no_grad():
        eps_fn = actor.eps_net.bind(actor.encoder(t.robot, t.humans, t.mask), actor.schedule)
    abar = float(actor.schedule.alphas_bar[j])
    x = (0.4 * torch.randn(b, 2, generator=torch.Generator().manual_seed(3))).requires_grad_(True)

    def x0_hat_of(x: torch.Tensor) -> torch.Tensor:
        return (x - math.sqrt(1 - abar) * eps_fn(x, j)) / math.sqrt(abar)  # (B, 2), step (S1)

    with torch.no_grad():
        heading = x0_hat_of(x).double().numpy()
    heading /= np.linalg.norm(heading, axis=1, keepdims=True)
    rot = np.array([[math.cos(0.7), -math.sin(0.7)], [math.sin(0.7), math.cos(0.7)]])
    wall_point = obs.robot_pos + 0.7 * heading @ rot.T  # (B, 2)
    wall = wall_cost(obs.robot_pos, wall_point, PARAMS.robot_radius, PARAMS.dt, 1.0)
    terms = [(wall, 2.0), (companion_cost(obs.robot_pos, obs.target_prev_pos, PARAMS.dt, 1.0), 0.5)]

    def total(x: torch.Tensor) -> torch.Tensor:
        x0_hat = x0_hat_of(x)
        return sum(w * fn(x0_hat, j) for fn, w in terms)  # (B,)

    (grad,) = torch.autograd.grad(total(x).sum(), x)
    h = 1e-2
    fd = torch.zeros_like(grad)
    with torch.no_grad():
        assert (wall(x0_hat_of(x), j) > 0).all()
        for a in range(2):
            step = torch.zeros(b, 2)
            step[:, a] = h
            fd[:, a] = (total(x + step) - total(x - step)) / (2 * h)  # rows are independent
    assert grad.abs().max() > 1e-2
    np.testing.assert_allclose(grad.numpy(), fd.numpy(), rtol=2e-2, atol=2e-3)


def test_sampler_applies_the_guided_x0_hat(actor):
    # The chain replayed by hand: x0_hat <- clip(x0_hat) - sigma^g_j w grad_{x_j} J where the gradient is not 0
    # (x0_hat left unclipped where it is), then the posterior mean and the injected noise sigma_j z. Pins the
    # sign, the sigma factors of the guidance step (the last one included) and the clip of the shifted x0_hat.
    b, w = 5, 10.0
    obs = make_obs(b, seed=2, wall_point=0.6 * directions(b, 3))
    t = obs_to_tensors(obs)
    sched = actor.schedule
    noise = torch.randn(K + 1, b, 2, generator=torch.Generator().manual_seed(4))
    fn = wall_cost(obs.robot_pos, obs.wall_point, PARAMS.robot_radius, PARAMS.dt, 1.0)
    with torch.no_grad():
        got = actor.sample(t.robot, t.humans, t.mask, schedule=sched, noise=noise, guidance=[(fn, w)])
        plain = actor.sample(t.robot, t.humans, t.mask, schedule=sched, noise=noise)
        eps_fn = actor.eps_net.bind(actor.encoder(t.robot, t.humans, t.mask), sched)
    def replay(clip: bool) -> tuple[torch.Tensor, int, int]:
        x, clipped, idle = noise[0], 0, 0
        for row, j in enumerate(range(K - 1, -1, -1)):
            abar, sigma = float(sched.alphas_bar[j]), float(sched.sigmas[j])
            sigma_g = float(sched.sigmas[max(j, 1)])  # the last step is guided with sigma_2 (sigma_1 = 0)
            xk = x.detach().clone().requires_grad_(True)
            x0_hat = (xk - math.sqrt(1 - abar) * eps_fn(xk, j)) / math.sqrt(abar)
            (g,) = torch.autograd.grad((w * fn(x0_hat, j)).sum(), xk)
            x0_hat = x0_hat.detach()
            for i in range(b):
                if (g[i] != 0).any():
                    clipped += int((x0_hat[i].abs() > 1).any())
                    if clip:
                        x0_hat[i] = x0_hat[i].clamp(-1, 1)
                else:
                    idle += 1
            x0_hat = x0_hat - sigma_g * g
            mu = float(sched.coef_x0[j]) * x0_hat + float(sched.coef_xk[j]) * xk.detach()
            x = (mu + sigma * noise[row + 1]).clamp(-1, 1)
        return x, clipped, idle

    want, clipped, idle = replay(clip=True)
    np.testing.assert_allclose(got.numpy(), want.numpy(), atol=1e-5)
    assert clipped > 0 and idle > 0  # both branches of the clip were taken
    assert (got - replay(clip=False)[0]).abs().max() > 1e-3
    assert (got - plain).abs().max() > 0.1


def test_zero_weight_or_no_terms_is_exactly_unguided(actor):
    b = 8
    policy = make_policy(actor)
    obs = make_obs(b, seed=3, wall_point=0.5 * directions(b, 4), target_prev_pos=directions(b, 5))
    base = policy.act(obs, noise=row_noise(rngs(b), K))  # the unguided policy under the same noise
    for terms in ([], [("wall", 0.0)], [("wall", 0.0), ("companion", 0.0)]):
        np.testing.assert_array_equal(GuidedDiffusionRobot(policy, terms).act(obs, None, CROWD, rngs(b)), base)
    guided = GuidedDiffusionRobot(policy, [("wall", 5.0)]).act(obs, None, CROWD, rngs(b))
    assert not np.allclose(guided, base, atol=1e-3)


@pytest.mark.parametrize("v_pref", [1.0, 0.5])
def test_guided_speed_never_exceeds_v_pref(actor, v_pref):
    b = 32
    policy = make_policy(actor, v_pref)
    # Walls almost touching and far-away targets: the largest gradients the costs produce.
    obs = make_obs(b, seed=4, wall_point=0.31 * directions(b, 6), target_prev_pos=20.0 * directions(b, 7))
    robot = GuidedDiffusionRobot(policy, [("wall", 1e3), ("companion", 1e3)])
    v = robot.act(obs, None, CROWD, rngs(b))
    assert v.shape == (b, 2) and v.dtype == np.float64 and np.isfinite(v).all()
    assert (np.linalg.norm(v, axis=1) <= v_pref * (1 + 1e-6)).all()


def mean_component(v: np.ndarray, u: np.ndarray) -> float:
    return float((v * u).sum(axis=1).mean())  # mean of v . u over rows


def test_wall_guidance_pushes_away_from_a_wall_ahead(actor):
    # A wall point 0.6 m away in a random direction per row (the robot radius is 0.3 m, one step at most
    # 0.25 m): with a large weight the mean velocity component towards the wall must drop well below the
    # unguided one.
    b = 96
    u = directions(b, 8)
    policy = make_policy(actor)
    obs = make_obs(b, seed=5, wall_point=0.6 * u)
    plain = GuidedDiffusionRobot(policy, []).act(obs, None, CROWD, rngs(b))
    guided = GuidedDiffusionRobot(policy, [("wall", 30.0)]).act(obs, None, CROWD, rngs(b))
    assert mean_component(guided, u) < mean_component(plain, u) - 0.2
    assert mean_component(guided, u) < 0


def test_companion_guidance_pulls_towards_the_target(actor):
    b = 96
    u = directions(b, 9)
    policy = make_policy(actor)
    obs = make_obs(b, seed=6, target_prev_pos=1.5 * u)
    plain = GuidedDiffusionRobot(policy, []).act(obs, None, CROWD, rngs(b))
    guided = GuidedDiffusionRobot(policy, [("companion", 10.0)]).act(obs, None, CROWD, rngs(b))
    assert mean_component(guided, u) > mean_component(plain, u) + 0.3


def test_rows_without_walls_get_finite_unguided_actions(actor):
    b = 12
    policy = make_policy(actor)
    wall = 0.5 * directions(b, 10)
    wall[1::2] = np.nan  # odd rows: no walls
    obs = make_obs(b, seed=7, wall_point=wall)
    robot = GuidedDiffusionRobot(policy, [("wall", 20.0)])
    guided = robot.act(obs, None, CROWD, rngs(b))
    plain = GuidedDiffusionRobot(policy, []).act(obs, None, CROWD, rngs(b))
    assert np.isfinite(guided).all()
    # Wall-less rows equal the unguided actions (to the rounding of the sampler's unfused path), wall rows move.
    np.testing.assert_allclose(guided[1::2], plain[1::2], atol=1e-5)
    assert np.abs(guided[0::2] - plain[0::2]).max() > 1e-2
    # and exactly what they get in a batch without any wall
    obs_none = make_obs(b, seed=7)
    np.testing.assert_array_equal(robot.act(obs_none, None, CROWD, rngs(b))[1::2], guided[1::2])


@pytest.mark.parametrize("sampler", ["compiled", "torch"])
def test_row_actions_do_not_depend_on_the_batch(actor, sampler):
    b = 5
    policy = make_policy(actor)
    obs = make_obs(b, seed=8, wall_point=0.6 * directions(b, 11), target_prev_pos=directions(b, 12))
    robot = GuidedDiffusionRobot(policy, [("wall", 5.0), ("companion", 2.0)], sampler=sampler)
    together = robot.act(obs, None, CROWD, rngs(b))
    alone = np.concatenate([robot.act(obs[i:i + 1], None, CROWD, rngs(1, first=i)) for i in range(b)])
    # Bit for bit: a one-case render must replay the case exactly as a batched evaluation played it.
    np.testing.assert_array_equal(together, alone)
    pairs = np.concatenate([robot.act(obs[i:i + 2], None, CROWD, rngs(2, first=i)) for i in (0, 2)])
    np.testing.assert_array_equal(together[:4], pairs)


def test_constructor_validates_terms(actor):
    policy = make_policy(actor)
    with pytest.raises(ValueError, match="guidance: unknown term 'walls'; allowed: wall, companion"):
        GuidedDiffusionRobot(policy, [("walls", 1.0)])
    with pytest.raises(ValueError, match=">= 0"):
        GuidedDiffusionRobot(policy, [("wall", -2.0)])
    assert GuidedDiffusionRobot(policy, [], name="qsm-a+wall").name == "qsm-a+wall"
    with pytest.raises(ValueError, match="one generator per row"):
        GuidedDiffusionRobot(policy, []).act(make_obs(3), None, CROWD, rngs(2))


def test_rollout_in_the_corridor(actor):
    # The protocol end to end: walls and a companion target come from the simulator's observation.
    from colson.eval.rollouts import run_episodes

    policy = make_policy(actor)
    robot = GuidedDiffusionRobot(policy, [("wall", 2.0), ("companion", 1.0)])
    for scenario in ("corridor", "companion", "corridor_companion"):
        records = run_episodes(robot, SimParams(scenario=scenario, num_humans=3, time_limit=2.0), [0, 1],
                               batch_size=2, seed=0)
        assert [r.case for r in records] == [0, 1]
        assert all(np.isfinite(r.robot_pos).all() and len(r.robot_vel) >= 1 for r in records)


def test_composed_terms_both_steer_where_both_inputs_exist(actor):
    """With a wall and a target in each row, each term moves the actions and the sum differs from either alone."""
    obs = make_obs(6, seed=3, wall_point=0.6 * directions(6, 1), target_prev_pos=-1.0 * directions(6, 2))
    policy = make_policy(actor)
    acts = [GuidedDiffusionRobot(policy, terms).act(obs, None, CROWD, rngs(6))
            for terms in ((), (("wall", 3.0),), (("companion", 3.0),), (("wall", 3.0), ("companion", 3.0)))]
    unguided, wall, companion, both = acts
    for guided in (wall, companion, both):
        assert np.abs(guided - unguided).max() > 1e-2
    assert np.abs(both - wall).max() > 1e-2 and np.abs(both - companion).max() > 1e-2



@pytest.mark.parametrize("sampler", ["compiled", "torch"])
def test_best_of_n_executes_the_chain_of_lowest_weighted_cost(actor, sampler):
    b, n = 4, 3
    policy = make_policy(actor)
    obs = make_obs(b, seed=9, wall_point=0.5 * directions(b, 13), target_prev_pos=directions(b, 14))
    terms = [("wall", 5.0), ("companion", 2.0)]
    chosen = GuidedDiffusionRobot(policy, terms, sampler=sampler, samples=n).act(obs, None, CROWD, rngs(b))
    # Every chain on its own rows: row i n + j is robot i's j-th chain, with that chain's noise.
    rows = np.repeat(np.arange(b), n)
    many = obs[rows]
    chain = functools.partial(guided_chain, live_rows=b * n) if sampler == "compiled" else sample
    chains = policy.act(many, guidance=build_guidance(terms, many, PARAMS), noise=row_noise(rngs(b), K, samples=n),
                        sampler=chain, row_exact=sampler == "compiled")
    a = torch.as_tensor(chains)  # v_pref = 1: velocities are actions
    cost = (5.0 * wall_cost(many.robot_pos, many.wall_point, PARAMS.robot_radius, PARAMS.dt, 1.0)(a, 0)
            + 2.0 * companion_cost(many.robot_pos, many.target_prev_pos, PARAMS.dt, 1.0)(a, 0)).numpy()
    best = cost.reshape(b, n).argmin(axis=1)
    assert np.ptp(cost.reshape(b, n), axis=1).min() > 1e-3  # the chains differ, so the choice is real
    np.testing.assert_array_equal(chosen, chains.reshape(b, n, 2)[np.arange(b), best])
    assert not np.array_equal(best, np.zeros(b))  # not merely the first chain


def test_best_of_n_keeps_zero_weights_exact_and_rows_batch_independent(actor):
    b = 5
    policy = make_policy(actor)
    obs = make_obs(b, seed=10, wall_point=0.6 * directions(b, 15), target_prev_pos=directions(b, 16))
    base = policy.act(obs, noise=row_noise(rngs(b), K))
    np.testing.assert_array_equal(
        GuidedDiffusionRobot(policy, [("wall", 0.0)], samples=4).act(obs, None, CROWD, rngs(b)), base)
    robot = GuidedDiffusionRobot(policy, [("wall", 5.0), ("companion", 2.0)], samples=4)
    together = robot.act(obs, None, CROWD, rngs(b))
    alone = np.concatenate([robot.act(obs[i:i + 1], None, CROWD, rngs(1, first=i)) for i in range(b)])
    np.testing.assert_array_equal(together, alone)


@pytest.mark.parametrize("samples", [0, -1, 2.0, True])
def test_best_of_n_refuses_a_bad_chain_count(actor, samples):
    with pytest.raises(ValueError, match="guidance_samples must be an integer >= 1"):
        GuidedDiffusionRobot(make_policy(actor), [("wall", 1.0)], samples=samples)
