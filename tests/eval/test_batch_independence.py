"""A case's record is the same bits whatever its batch, its worker and the cases beside it, for every policy kind."""

import dataclasses
import functools

import numpy as np
import pytest
import torch

from colson.algos.qvpo import QVPOConfig
from colson.api import make_policy
from colson.config import TrainConfig
from colson.eval.rollouts import TrainedRobot, evaluate, run_episodes
from colson.guidance.rollout import GuidedDiffusionRobot
from colson.nets.critic import CriticConfig, TwinCritic
from colson.nets.gaussian import GaussianActor, GaussianConfig
from colson.policy import BestOfNPolicy, DiffusionPolicy, GaussianPolicy, load_policy
from colson.sim.state import SimParams

CASES = list(range(6))


def _assert_same(a, b, label):
    a, b = (sorted(x, key=lambda r: r.case) for x in (a, b))
    assert [r.case for r in a] == [r.case for r in b]
    for ra, rb in zip(a, b):
        assert ra.case == rb.case
        for field in ("outcome", "collision_kind", "time"):
            assert getattr(ra, field) == getattr(rb, field), (label, ra.case, field)
        assert np.array_equal(ra.robot_pos, rb.robot_pos), (label, ra.case, "robot_pos")
        assert np.array_equal(ra.rewards, rb.rewards), (label, ra.case, "rewards")


def _check(policy, params, big=64):
    """Cases 0-5 alone, in batches of 1 and 7, and among `big` cases at once."""
    ref = run_episodes(policy, params, CASES, batch_size=len(CASES))
    _assert_same(run_episodes(policy, params, CASES, batch_size=1), ref, "batch 1")
    _assert_same(run_episodes(policy, params, list(range(3, -1, -1)) + [4, 5], batch_size=7), ref, "batch 7")
    among = run_episodes(policy, params, range(big), batch_size=big)
    _assert_same(among[:len(CASES)], ref, f"batch {big}")
    return ref


def test_orca_robot():
    _check(make_policy("orca"), SimParams(num_humans=10), big=256)


def test_diffusion_unguided_among_256_and_over_two_workers():
    params = SimParams(num_humans=10)
    ref = _check(make_policy("qsm-a"), params, big=256)
    recs, _ = evaluate(functools.partial(make_policy, "qsm-a"), params, CASES, batch_size=7, workers=2)
    _assert_same(recs, ref, "2 workers")


@pytest.mark.parametrize("scenario,guidance,samples", [("corridor", ("wall:300",), 1),
                                                        ("companion", ("companion:60",), 4)])
def test_diffusion_guided(scenario, guidance, samples):
    _check(make_policy("qsm-a", guidance, guidance_samples=samples), SimParams(scenario=scenario, num_humans=5))


def _config():
    return TrainConfig()  # the default nets; random weights are enough to tell rows apart


def test_gaussian_policy():
    torch.manual_seed(0)
    cfg = _config()
    actor = GaussianActor(GaussianConfig(hidden=(64, 64)), cfg.learner.gnn)
    torch.nn.init.normal_(actor.mean_head.weight, std=0.3)
    _check(TrainedRobot(GaussianPolicy(actor, cfg)), SimParams(num_humans=10))


def test_qvpo_best_of_n():
    torch.manual_seed(1)
    cfg = _config()
    base = load_policy("qsm-a")
    critic = TwinCritic(CriticConfig(hidden=(32, 32)), cfg.learner.gnn)
    config = dataclasses.replace(base.config, algo="qvpo", params=QVPOConfig(eval_samples=4))
    policy = BestOfNPolicy(base.actor, critic, config)
    assert policy.samples == 4
    _check(GuidedDiffusionRobot(policy), SimParams(num_humans=5), big=32)


def test_act_one_replays_an_evaluation_case():
    """act_one with the case's generator, one call per step, gives the evaluation's actions bit for bit."""
    from colson.policy import world_observation  # noqa: F401  (the frame act_one reads)

    params = SimParams(num_humans=5)
    policy = load_policy("qsm-a")
    rec = run_episodes(make_policy("qsm-a"), params, [3], batch_size=1)[0]
    assert isinstance(policy, DiffusionPolicy)
    rng = np.random.default_rng([0, 3])  # eval seed 0, case 3
    for t in range(3):
        robot = (*rec.robot_pos[t], *(rec.robot_vel[t - 1] if t else (0.0, 0.0)), *rec.goal, np.pi / 2)
        humans = np.concatenate([rec.human_pos[t], rec.human_vel[t]], axis=1)
        v = policy.act_one(robot, humans, rng=rng)
        assert np.array_equal(np.asarray(v), rec.robot_vel[t]), t
