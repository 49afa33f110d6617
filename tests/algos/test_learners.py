"""Contracts every learner of the training loop keeps (QSM and the baselines)."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from colson.algos import REGISTRY
from colson.algos.awac import AWACConfig
from colson.algos.awr import AWRConfig
from colson.algos.bc import BCConfig
from colson.algos.cawr import CAWRConfig
from colson.algos.common import ObsSpec, ReplayBuffer, transition_columns
from colson.algos.dipo import DIPOConfig
from colson.algos.qsm import QSMConfig
from colson.algos.qvpo import QVPOConfig
from colson.algos.qvwr import QVWRConfig
from colson.nets.gaussian import GaussianConfig
from tests.algos.test_qsm import TINY, _batch, _obs

torch.set_num_threads(1)

SMALL = GaussianConfig(hidden=(32, 32))
PARAMS = {
    "qsm": QSMConfig(alpha_start=400.0),
    "qsm-a": QSMConfig(),
    "dipo": DIPOConfig(action_gradient_steps=3),
    "awac": AWACConfig(actor=SMALL),
    "awr": AWRConfig(actor=GaussianConfig(hidden=(32, 32), tanh_mean=False, fixed_std=0.4), refresh_every=10),
    "qvpo": QVPOConfig(train_samples=4, eval_samples=3, entropy_samples=2),
    "bc": BCConfig(actor=SMALL),
    "qvwr": QVWRConfig(actor=GaussianConfig(hidden=(32, 32), tanh_mean=False, fixed_std=0.4), target_sync_every=5),
    "cawr": CAWRConfig(actor=SMALL),
}
"""Each registered learner's own config, small enough for a test: the one entry a new learner adds here."""


def make(name: str, seed: int, shared=TINY):
    """The registered learner `name` on the tiny shared config."""
    return REGISTRY[name].learner_class(shared, PARAMS[name], ObsSpec(), seed=seed)


LEARNERS = list(REGISTRY)


def test_every_registered_learner_has_a_test_entry_and_its_config_class():
    assert set(PARAMS) == set(REGISTRY)
    for name, spec in REGISTRY.items():
        assert type(PARAMS[name]) is spec.config_class, name


WITH_CRITIC = [name for name, spec in REGISTRY.items() if spec.critic]


def replay_for(learner, n=64, seed=0) -> ReplayBuffer:
    """A small replay of random transitions with the learner's extra columns."""
    replay = ReplayBuffer(256, transition_columns(3, ObsSpec(), learner.replay_columns))
    b = _batch(n, seed=seed)
    rows = {"robot": b.obs.robot, "humans": b.obs.humans, "mask": b.obs.mask, "action": b.action,
            "reward": b.reward, "next_robot": b.next_obs.robot, "next_humans": b.next_obs.humans,
            "next_mask": b.next_obs.mask, "terminated": b.not_done == 0, "truncated": torch.zeros(n, dtype=bool),
            "episode_id": torch.zeros(n, dtype=torch.int64), "step_idx": torch.zeros(n, dtype=torch.int32)}
    rows = {k: v.numpy() for k, v in rows.items()}
    replay.add(**rows, **learner.replay_rows(rows["action"]))
    return replay


@pytest.mark.parametrize("name", LEARNERS)
def test_same_seed_gives_identical_steps_and_actions(name):
    runs = []
    for _ in range(2):
        learner = make(name, 7)
        replay, rng = replay_for(learner), np.random.default_rng(0)
        metrics = [learner.train_step(replay, rng) for _ in range(3)]
        runs.append((metrics, learner.act(_obs(4))))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


@pytest.mark.parametrize("name", LEARNERS)
def test_state_round_trip_gives_identical_actions_and_steps(name):
    a = make(name, 1)
    replay = replay_for(a)
    a.train_step(replay, np.random.default_rng(0))
    b = make(name, 2)
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(a.act(_obs(8)), b.act(_obs(8)))
    np.testing.assert_array_equal(a.act(_obs(8), deterministic=True), b.act(_obs(8), deterministic=True))
    replay_a, replay_b = replay_for(a, seed=3), replay_for(b, seed=3)
    assert a.train_step(replay_a, np.random.default_rng(5)) == b.train_step(replay_b, np.random.default_rng(5))


@pytest.mark.parametrize("name", WITH_CRITIC)
def test_steps_on_a_fixed_replay_stay_finite_and_lower_the_critic_loss(name):
    learner = make(name, 0, replace(TINY, critic_lr=3e-3))
    replay, rng = replay_for(learner, n=32), np.random.default_rng(0)
    steps = [learner.train_step(replay, rng) for _ in range(100)]
    assert all(np.isfinite(v) for m in steps for v in m.values())
    losses = [m["critic_loss"] for m in steps]
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:5])
    actions = learner.act(_obs(16))
    assert actions.shape == (16, 2) and np.abs(actions).max() <= 1.0


def test_replay_put_overwrites_only_the_given_rows_of_one_column_and_checks_its_arguments():
    learner = make("dipo", 0)
    replay = replay_for(learner, n=16)
    before = {k: v[:16].copy() for k, v in replay.data.items()}
    replay.put("memory_action", np.array([2, 5]), np.full((2, 2), 0.5))
    np.testing.assert_array_equal(replay.data["memory_action"][[2, 5]], np.full((2, 2), 0.5, np.float32))
    keep = np.setdiff1d(np.arange(16), [2, 5])
    np.testing.assert_array_equal(replay.data["memory_action"][keep], before["memory_action"][keep])
    for k in before:
        if k != "memory_action":
            np.testing.assert_array_equal(replay.data[k][:16], before[k], err_msg=k)
    with pytest.raises(KeyError, match="no replay column 'improved'"):
        replay.put("improved", np.array([0]), np.zeros((1, 2)))
    with pytest.raises(IndexError, match=r"0\.\.15"):
        replay.put("memory_action", np.array([16]), np.zeros((1, 2)))
