from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

from colson.algos.common import (ObsSpec, ObsTensors, ReplayBuffer, action_to_velocity, make_batch,
                                 transition_columns, velocity_to_action)
from colson.algos.common import LearnerConfig
from colson.algos.qsm import QSM, QSMConfig
from colson.nets.critic import CriticConfig
from colson.nets.denoiser import DenoiserConfig
from colson.nets.gnn import GNNConfig

torch.set_num_threads(1)  # two intra-op threads on the shared 2-core machine are erratic

TINY = LearnerConfig(gnn=GNNConfig(hidden=16, embed=8), denoiser=DenoiserConfig(hidden=(32, 32), num_steps=20),
                     critic=CriticConfig(hidden=(32, 32)), batch_size=32, target_sampling_steps=5)


def _obs(b, n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return ObsTensors(torch.randn(b, 5, generator=g), torch.randn(b, n, 4, generator=g),
                      torch.ones(b, n, dtype=torch.bool))


def _batch(b=32, seed=0):
    rng = np.random.default_rng(seed)
    rows = {
        "robot": rng.normal(size=(b, 5)).astype(np.float32), "humans": rng.normal(size=(b, 3, 4)).astype(np.float32),
        "mask": np.ones((b, 3), bool), "action": rng.uniform(-1, 1, (b, 2)).astype(np.float32),
        "reward": rng.normal(size=b).astype(np.float32), "next_robot": rng.normal(size=(b, 5)).astype(np.float32),
        "next_humans": rng.normal(size=(b, 3, 4)).astype(np.float32), "next_mask": np.ones((b, 3), bool),
        "terminated": rng.random(b) < 0.2, "truncated": np.zeros(b, bool), "episode_id": np.zeros(b, np.int64),
        "step_idx": np.zeros(b, np.int32),
    }
    return make_batch(rows)


class _KnownQ(nn.Module):
    """Q(s, a) = -c |a - a*|^2, independent of s, with the Critic interface QSM uses.

    c is small, like the action-flatness of a learned one-step Q (|grad_a Q| ~ 0.01 in CrowdNav); the QSM target
    -alpha grad Q ignores the noise level, so the chain is only stable while alpha * 2c * max_k beta_k /
    sqrt(1 - abar_k) < 2, i.e. alpha * c < 10 for the T = 100 VP chain.
    """

    def __init__(self, a_star, c=0.01):
        super().__init__()
        self.a_star, self.c = a_star, c

    def encode(self, robot, humans, mask):
        return robot[:, :0]

    def q_from_embedding(self, c, action):
        return -self.c * ((action - self.a_star) ** 2).sum(-1)


class _KnownTwin(nn.Module):
    def __init__(self, a_star):
        super().__init__()
        self.q1, self.q2 = _KnownQ(a_star), _KnownQ(a_star)


def test_qsm_sign_convention_concentrates_actions_at_the_q_maximum():
    """eps_theta is regressed onto -alpha grad Q, so the reverse chain climbs Q; more alpha, tighter at a*."""
    cfg = LearnerConfig(gnn=GNNConfig(hidden=16, embed=8), denoiser=DenoiserConfig(hidden=(64, 64), num_steps=100),
                        critic=CriticConfig(hidden=(8,)), actor_lr=3e-3)
    a_star = torch.tensor([0.5, -0.3])
    obs = _obs(128, seed=1)
    spreads = []
    for alpha in (1.0, 30.0, 300.0):
        algo = QSM(cfg, QSMConfig(), ObsSpec(), seed=0)
        algo.critic = _KnownTwin(a_star)
        algo.alpha = alpha
        g = torch.Generator().manual_seed(0)
        for _ in range(300):
            replay_actions = torch.rand(128, 2, generator=g) * 2 - 1
            algo.score_update(obs, replay_actions)
        actions = algo.act(obs, deterministic=True, generator=torch.Generator().manual_seed(5))
        spreads.append(float(np.linalg.norm(actions - a_star.numpy(), axis=-1).mean()))
    assert spreads[0] > spreads[1] > spreads[2], spreads
    assert spreads[2] < 0.15, spreads


def test_alpha_is_annealed_linearly_over_episodes():
    cfg = QSMConfig(alpha_start=1.0, alpha_end=400.0, alpha_anneal_episodes=1000)
    assert cfg.alpha_at(0) == 1.0
    assert cfg.alpha_at(500) == pytest.approx(200.5)
    assert cfg.alpha_at(1000) == cfg.alpha_at(5000) == 400.0
    fixed = QSMConfig(alpha_start=400.0, alpha_end=400.0)
    assert fixed.alpha_at(0) == fixed.alpha_at(10**6) == 400.0


def test_updates_stay_finite_and_lower_the_critic_loss_on_a_fixed_batch():
    algo = QSM(replace(TINY, critic_lr=3e-3), QSMConfig(), ObsSpec(), seed=0)
    batch = _batch()
    losses = [algo.update(batch)["critic_loss"] for _ in range(60)]
    assert all(np.isfinite(losses))
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:5])


def test_same_seed_gives_identical_updates_and_actions():
    runs = []
    for _ in range(2):
        algo = QSM(TINY, QSMConfig(), ObsSpec(), seed=7)
        metrics = [algo.update(_batch(seed=i)) for i in range(3)]
        runs.append((metrics, algo.act(_obs(4))))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_state_dict_round_trip_gives_identical_actions():
    a = QSM(TINY, QSMConfig(), ObsSpec(), seed=1)
    a.update(_batch())
    b = QSM(TINY, QSMConfig(), ObsSpec(), seed=2)
    b.load_state_dict(a.state_dict())
    np.testing.assert_array_equal(a.act(_obs(8)), b.act(_obs(8)))
    assert a.update(_batch(seed=3)) == b.update(_batch(seed=3))


def test_target_uses_the_discount_and_mask():
    algo = QSM(TINY, QSMConfig(), ObsSpec(dt=0.25, v_pref=1.0), seed=0)
    assert algo.discount == pytest.approx(0.9 ** 0.25)
    with pytest.raises(ValueError, match="target_sampling_steps"):
        LearnerConfig(target_sampling_steps=101)


def test_action_mapping_scales_then_clips_to_the_disc():
    a = np.array([[0.5, 0.0], [1.0, 1.0], [-1.0, 0.0], [0.0, 0.0]])
    v = action_to_velocity(a, v_pref=1.5)
    np.testing.assert_allclose(v[0], [0.75, 0.0])
    np.testing.assert_allclose(np.linalg.norm(v[1]), 1.5)
    np.testing.assert_allclose(v[1, 0], v[1, 1])
    np.testing.assert_allclose(v[2], [-1.5, 0.0])
    np.testing.assert_allclose(v[3], [0.0, 0.0])
    torch.testing.assert_close(action_to_velocity(torch.tensor(a, dtype=torch.float64), 1.5),
                               torch.tensor(v))
    np.testing.assert_allclose(velocity_to_action(v, 1.5)[[0, 2]], a[[0, 2]], atol=1e-6)


def test_replay_buffer_wraps_keeps_optional_columns_and_round_trips():
    cols = transition_columns(3, extra={"a_improved": ((2,), "float32")})
    buf = ReplayBuffer(5, cols)
    rows = lambda n, v: {k: np.full((n, *shape), v, dtype=dt) for k, (shape, dt) in cols.items()}  # noqa: E731
    buf.add(**rows(4, 1))
    buf.add(**rows(3, 2))
    assert len(buf) == 5 and buf.total_added == 7
    assert sorted(buf.data["reward"].tolist()) == [1, 1, 2, 2, 2]
    batch = buf.sample(8, np.random.default_rng(0))
    assert batch.extra["a_improved"].shape == (8, 2) and batch.obs.humans.shape == (8, 3, 4)
    other = ReplayBuffer(5, cols)
    other.load_state_arrays(buf.state_arrays())
    assert all(np.array_equal(other.data[k], buf.data[k]) for k in cols) and other.pos == buf.pos
    with pytest.raises(KeyError, match="missing"):
        buf.add(reward=np.zeros(1, np.float32))


def test_returns_to_go_on_interleaved_episodes():
    from colson.algos.common import returns_to_go

    # two episodes written in turn by two environments: ep 7 = rewards (0, 0, 1), ep 9 = (0, -0.25)
    reward = np.array([0.0, 0.0, 0.0, -0.25, 1.0])
    episode = np.array([7, 9, 7, 9, 7])
    step = np.array([0, 0, 1, 1, 2])
    g = returns_to_go(reward, episode, step, 0.5)
    np.testing.assert_allclose(g, [0.25, -0.125, 0.5, -0.25, 1.0])


def test_critic_warm_start_fits_returns_and_syncs_targets():
    from colson.algos.common import ObsSpec, make_batch

    algo = QSM(LearnerConfig(batch_size=32), QSMConfig(), ObsSpec())
    rng = np.random.default_rng(0)
    rows = {"robot": rng.normal(size=(32, 5)).astype(np.float32),
            "humans": rng.normal(size=(32, 3, 4)).astype(np.float32), "mask": np.ones((32, 3), bool),
            "action": rng.uniform(-1, 1, (32, 2)).astype(np.float32), "reward": np.zeros(32, np.float32),
            "next_robot": np.zeros((32, 5), np.float32), "next_humans": np.zeros((32, 3, 4), np.float32),
            "next_mask": np.ones((32, 3), bool), "terminated": np.zeros(32, bool), "truncated": np.zeros(32, bool),
            "episode_id": np.zeros(32, np.int64), "step_idx": np.zeros(32, np.int32)}
    batch = make_batch(rows)
    target = torch.as_tensor(rows["robot"][:, 1] * 0.3, dtype=torch.float32)
    first = algo.critic_warm_start(batch, target)
    for _ in range(150):
        last = algo.critic_warm_start(batch, target)
    assert last < 0.2 * first
    for p, q in zip(algo.critic.parameters(), algo.critic_targ.parameters()):
        assert torch.equal(p, q)


def test_averaged_actor_follows_eq_9_and_leaves_training_unchanged():
    plain = QSM(TINY, QSMConfig(), ObsSpec(), seed=3)
    avg = QSM(replace(TINY, actor_ema_tau=0.25), QSMConfig(), ObsSpec(), seed=3)
    assert plain.eval_actor is plain.actor and avg.eval_actor is avg.actor_avg
    expected = [p.detach().clone() for p in avg.actor.parameters()]
    for i in range(3):
        assert plain.update(_batch(seed=i)) == avg.update(_batch(seed=i))  # same online learner, step for step
        expected = [0.75 * e + 0.25 * p.detach() for e, p in zip(expected, avg.actor.parameters())]
    for e, p in zip(expected, avg.actor_avg.parameters()):
        torch.testing.assert_close(p, e)
    gen = lambda: torch.Generator().manual_seed(5)  # noqa: E731
    np.testing.assert_array_equal(plain.act(_obs(4), generator=gen()), avg.act(_obs(4), generator=gen()))
    assert not np.array_equal(avg.act(_obs(4), generator=gen()), avg.act(_obs(4), generator=gen(), averaged=True))
    restored = QSM(replace(TINY, actor_ema_tau=0.25), QSMConfig(), ObsSpec(), seed=9)
    restored.load_state_dict(avg.state_dict())
    np.testing.assert_array_equal(restored.act(_obs(4), generator=gen(), averaged=True),
                                  avg.act(_obs(4), generator=gen(), averaged=True))
    with pytest.raises(ValueError, match="actor_ema_tau must be a number in"):
        replace(TINY, actor_ema_tau=2.0)
