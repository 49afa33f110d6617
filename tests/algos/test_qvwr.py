from dataclasses import replace

import numpy as np
import pytest
import torch

from colson.algos.common import ObsSpec, ReplayBuffer, transition_columns
from colson.algos.qvwr import BEHAVIOUR, QVWR, QVWRConfig, soft_value
from colson.nets.gaussian import GaussianConfig
from tests.algos.test_qsm import TINY, _KnownQ, _batch, _obs

torch.set_num_threads(1)

SMALL = QVWRConfig(actor=GaussianConfig(hidden=(32, 32), tanh_mean=False, fixed_std=0.4), actor_lr=3e-3)


def test_soft_value_matches_its_formula_and_spans_mean_to_max():
    q = torch.tensor([[0.1, 0.5, -0.2, 0.3], [0.0, 0.0, 0.4, -0.4]], dtype=torch.float64)
    kappa = np.abs(q.numpy() - q.numpy().mean()).mean()
    scale = kappa * 0.3
    expected = scale * np.log(np.exp(q.numpy() / scale).mean(axis=1))
    np.testing.assert_allclose(soft_value(q, 0.3).numpy(), expected, rtol=1e-12)
    np.testing.assert_allclose(soft_value(q, 1e-4).numpy(), q.max(dim=1).values.numpy(), atol=1e-3)
    np.testing.assert_allclose(soft_value(q, 1e4).numpy(), q.mean(dim=1).numpy(), atol=1e-4)


def test_weights_pull_the_mean_toward_the_better_behaviour_draws():
    """Draws around a behaviour mean of 0, weighted by a known Q peaked at a*, move the policy mean toward a*."""
    a_star = torch.tensor([0.6, -0.5])
    obs = _obs(128, seed=1)
    learner = QVWR(TINY, replace(SMALL, beta=0.3), ObsSpec(), seed=0)
    learner.critic_targ = _KnownQ(a_star, c=1.0)
    behaviour = torch.zeros(128, 2)
    for _ in range(300):
        learner.actor_update(obs, behaviour)
    mean = learner.act(obs, deterministic=True)
    assert np.all(np.sign(mean.mean(0)) == np.sign(a_star.numpy()))
    assert np.linalg.norm(mean - a_star.numpy(), axis=-1).mean() < 0.6 * np.linalg.norm(a_star.numpy())


def test_terminal_rows_target_their_reward():
    learner = QVWR(TINY, SMALL, ObsSpec(), seed=0)
    replay = ReplayBuffer(64, transition_columns(3, ObsSpec(), learner.replay_columns))
    b = _batch(32, seed=4)
    rows = {"robot": b.obs.robot, "humans": b.obs.humans, "mask": b.obs.mask, "action": b.action,
            "reward": torch.full((32,), 0.25), "next_robot": b.next_obs.robot, "next_humans": b.next_obs.humans,
            "next_mask": b.next_obs.mask, "terminated": torch.ones(32, dtype=bool),
            "truncated": torch.zeros(32, dtype=bool), "episode_id": torch.zeros(32, dtype=torch.int64),
            "step_idx": torch.zeros(32, dtype=torch.int32), BEHAVIOUR: b.action}
    replay.add(**{k: v.numpy() for k, v in rows.items()})
    assert learner.train_step(replay, np.random.default_rng(0))["target_q"] == pytest.approx(0.25)


def test_replay_rows_hold_the_acting_mean_and_demonstrations_hold_their_action():
    learner = QVWR(TINY, SMALL, ObsSpec(), seed=0)
    obs = _obs(5)
    action = learner.act(obs)
    mean = learner.act(obs, deterministic=True)
    np.testing.assert_array_equal(learner.replay_rows(action)[BEHAVIOUR], mean)
    assert not np.array_equal(action, mean)
    demo = np.full((5, 2), 0.3, np.float32)
    np.testing.assert_array_equal(learner.replay_rows(demo)[BEHAVIOUR], demo)


@pytest.mark.parametrize("field,value", [("samples", 0), ("temperature", 0.0), ("beta", -1.0),
                                         ("target_sync_every", 0), ("grad_clip", 0.0)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"qvwr.{field}"):
        QVWRConfig(**{field: value})
