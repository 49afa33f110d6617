"""The compiled guided chain against the torch sampler it replaces (the oracle)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from colson.algos.common import obs_to_tensors
from colson.guidance.costs import ActionMap, build_guidance, companion_cost, wall_cost
from colson.guidance.kernel import guided_chain
from colson.guidance.rollout import GuidedDiffusionRobot
from colson.nets.denoiser import DenoiserConfig, DiffusionActor
from colson.nets.gnn import GNNConfig
from colson.nets.schedule import sample
from colson.sim.state import SimParams
from tests.guidance.test_guided_sampling import CROWD, PARAMS, directions, make_obs, make_policy, rngs

K = 20


def steep_actor(hidden=(32, 32), seed: int = 0) -> DiffusionActor:
    torch.manual_seed(seed)
    actor = DiffusionActor(DenoiserConfig(hidden=tuple(hidden), num_steps=K), GNNConfig(hidden=16, embed=8, layers=1))
    with torch.no_grad():
        actor.eps_net.out.weight.mul_(10.0)  # a steeper score, nearer a trained one's
        actor.eps_net.out.bias.uniform_(-0.5, 0.5)
    return actor


def both_chains(actor, obs, terms, v_pref=1.0, noise_seed=3):
    t = obs_to_tensors(obs)
    guidance = build_guidance(terms, obs, SimParams(robot_v_pref=v_pref), v_pref=v_pref)
    noise = torch.randn(K + 1, obs.batch_size, 2, generator=torch.Generator().manual_seed(noise_seed))
    with torch.no_grad():
        ref = actor.sample(t.robot, t.humans, t.mask, noise=noise, guidance=guidance)
        got = actor.sample(t.robot, t.humans, t.mask, noise=noise, guidance=guidance, sampler=guided_chain)
    return got, ref


@pytest.mark.parametrize("hidden", [(32, 32), (16,), (24, 16, 20)])
@pytest.mark.parametrize("terms", [(("wall", 30.0),), (("companion", 20.0),), (("wall", 30.0), ("companion", 5.0)),
                                   (("wall", 3.0), ("wall", 7.0))])
def test_compiled_guided_chain_equals_torch_sampler(hidden, terms):
    b = 12
    # Walls 0.05-1 m away, some inside the robot's radius: the rows' chains meet all three cases of J_w.
    dist = np.random.default_rng(5).uniform(0.05, 1.0, (b, 1))
    obs = make_obs(b, seed=2, wall_point=dist * directions(b, 4), target_prev_pos=2.0 * directions(b, 6))
    got, ref = both_chains(steep_actor(hidden), obs, terms)
    assert got.dtype == ref.dtype == torch.float32
    # Most rows agree to ~1e-6; a row near a case switch of J_w amplifies float32 rounding: in the one-layer
    # net one row moves by 2e-5 when torch's own chain noise is perturbed by 1e-7, and differs by 1.3e-4 here.
    assert torch.allclose(got, ref, atol=1e-3), (got - ref).abs().max()
    assert (got - ref).abs().median() < 1e-5
    unguided, _ = both_chains(steep_actor(hidden), obs, ())
    assert (got - unguided).abs().max() > 0.05  # the terms do steer these rows


def test_rows_without_inputs_and_a_smaller_v_pref():
    b = 8
    obs = make_obs(b, seed=3, wall_point=0.5 * directions(b, 1), target_prev_pos=directions(b, 2))
    obs.wall_point[::2] = np.nan  # half the rows without walls, one without a target
    obs.target_prev_pos[1] = np.nan
    got, ref = both_chains(steep_actor(), obs, (("wall", 50.0), ("companion", 10.0)), v_pref=0.7)
    assert torch.allclose(got, ref, atol=1e-4), (got - ref).abs().max()


def test_a_row_does_not_depend_on_its_batch():
    # Row 4 among five others, and alone in the same number of rows (copies of itself) with only the first
    # row sampled (live_rows): the same bits. The batch size is the same in both, since torch's encoder and the
    # network's first layer round differently for one row than for six (GuidedDiffusionRobot pads short batches
    # for them, test_guided_rollouts_do_not_depend_on_the_batch_size); the chain itself computes rows alone.
    actor = steep_actor()
    obs = make_obs(6, seed=4, wall_point=0.6 * directions(6, 2))
    noise = torch.randn(K + 1, 6, 2, generator=torch.Generator().manual_seed(1))
    sched = actor.schedule

    def chain(o, z, live=None):
        t = obs_to_tensors(o)
        with torch.no_grad():
            eps_fn = actor.eps_net.bind(actor.encoder(t.robot, t.humans, t.mask), sched)
            return guided_chain(eps_fn, sched, (len(o.robot), 2), noise=z, live_rows=live,
                                guidance=build_guidance((("wall", 40.0),), o, PARAMS))

    full = chain(obs, noise)
    alone = chain(obs[np.full(6, 4)], noise[:, [4] * 6], live=1)
    assert torch.equal(full[4], alone[0])  # bit-identical
    assert alone[1:].isnan().all()


def test_unguided_calls_are_the_torch_sampler_exactly():
    actor = steep_actor()
    t = obs_to_tensors(make_obs(3, seed=1))
    noise = torch.randn(K + 1, 3, 2, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        a = actor.sample(t.robot, t.humans, t.mask, noise=noise, sampler=guided_chain)
        b = actor.sample(t.robot, t.humans, t.mask, noise=noise, sampler=sample)
    assert torch.equal(a, b)


def test_refuses_what_it_cannot_compile():
    actor = steep_actor()
    obs = make_obs(2, seed=1, wall_point=0.5 * directions(2, 1))
    t = obs_to_tensors(obs)
    terms = build_guidance((("wall", 1.0),), obs, PARAMS)
    with torch.no_grad():
        with pytest.raises(ValueError, match="diagnostics"):
            actor.sample(t.robot, t.humans, t.mask, guidance=terms, sampler=guided_chain, return_x0_hats=True)
        with pytest.raises(ValueError, match="BoundNoiseNet"):
            guided_chain(lambda x, j: x, actor.schedule, (2, 2), guidance=terms)
        with pytest.raises(ValueError, match="takes only the costs of colson.guidance.COSTS"):
            actor.sample(t.robot, t.humans, t.mask, sampler=guided_chain,
                         guidance=[(lambda x0, k: x0.square().sum(-1), 1.0)])


def test_guided_robot_compiled_matches_and_keeps_the_speed_bound():
    policy = make_policy(steep_actor(), v_pref=0.8)
    b = 10
    obs = make_obs(b, seed=5, wall_point=0.4 * directions(b, 3), target_prev_pos=directions(b, 7))
    terms = (("wall", 200.0), ("companion", 30.0))
    ref = GuidedDiffusionRobot(policy, terms, sampler="torch").act(obs, None, CROWD, rngs(b))
    got = GuidedDiffusionRobot(policy, terms, sampler="compiled").act(obs, None, CROWD, rngs(b))
    assert np.allclose(got, ref, atol=1e-4)
    assert np.linalg.norm(got, axis=1).max() <= 0.8 + 1e-9
    assert np.array_equal(got, GuidedDiffusionRobot(policy, terms).act(obs, None, CROWD, rngs(b)))  # the default
    with pytest.raises(ValueError, match="guided sampler must be one of compiled, torch"):
        GuidedDiffusionRobot(policy, terms, sampler="jit")


def test_costs_carry_their_kernel_inputs():
    pos, wall, target = np.zeros((2, 2)), np.array([[1.0, 0.0], [np.nan, np.nan]]), np.array([[0.0, 2.0]] * 2)
    name, data, mask, consts, action = wall_cost(pos, wall, 0.3, 0.25, 1.0).kernel_term
    assert (name, consts.tolist(), action) == ("wall", [0.3, 0.25], ActionMap(1.0))
    assert mask.tolist() == [True, False] and data[0].tolist() == [1.0, 0.0]
    name, data, mask, consts, _ = companion_cost(pos, target, 0.25, 1.0).kernel_term
    assert (name, consts.tolist()) == ("companion", [0.25]) and mask.all() and data.tolist() == [[0.0, 2.0]] * 2


def test_an_unknown_cost_kind_is_refused_by_name():
    actor = steep_actor()
    obs = make_obs(2, seed=1, wall_point=0.5 * directions(2, 1))
    (fn, w), = build_guidance((("wall", 1.0),), obs, PARAMS)
    fn.kernel_term = fn.kernel_term._replace(name="walls")
    t = obs_to_tensors(obs)
    with torch.no_grad(), pytest.raises(ValueError, match="unknown guidance cost kind 'walls'.*allowed: wall, "
                                                          "companion"):
        actor.sample(t.robot, t.humans, t.mask, guidance=[(fn, w)], sampler=guided_chain)


def test_guided_rollouts_do_not_depend_on_the_batch_size():
    # Every record bit for bit, whether a case is stepped alone (padded for the encoder) or beside others.
    from colson.eval.rollouts import run_episodes

    robot = GuidedDiffusionRobot(make_policy(steep_actor()), [("wall", 30.0), ("companion", 5.0)])
    params = SimParams(scenario="corridor_companion", num_humans=3, time_limit=3.0)
    alone = [run_episodes(robot, params, [c], split="val", batch_size=1)[0] for c in (0, 1, 2)]
    together = run_episodes(robot, params, range(12), split="val", batch_size=12)  # unpadded, shrinking batch
    for a, b in zip(alone, together):
        assert a.outcome == b.outcome and a.time == b.time
        np.testing.assert_array_equal(a.robot_pos, b.robot_pos)
