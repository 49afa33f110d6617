import pytest
import torch

from colson.algos.common import ObsSpec
from colson.algos.qvpo import QVPO, QVPOConfig, best_of_n, candidates
from tests.algos.test_qsm import TINY, _obs

torch.set_num_threads(1)

SMALL = QVPOConfig(train_samples=8, eval_samples=6, entropy_samples=2)


class _KnownQ:
    """Q = -|a - a*|^2 through the encode / q_from_embedding interface of `colson.nets.critic.Critic`."""

    def __init__(self, a_star):
        self.a_star = a_star

    def encode(self, robot, humans, mask):
        return torch.zeros(robot.shape[0], 1)

    def q_from_embedding(self, c, action):
        return -(action - self.a_star).square().sum(-1)


class _KnownCritic(torch.nn.Module):
    """Twin critics with Q = -|a - a*|^2, standing in for TwinCritic."""

    def __init__(self, a_star):
        super().__init__()
        self.q1 = self.q2 = _KnownQ(a_star)

    def forward(self, robot, humans, mask, action):
        q = self.q1.q_from_embedding(None, action)
        return q, q


def test_best_of_n_picks_each_states_candidate_with_the_highest_q():
    learner = QVPO(TINY, SMALL, ObsSpec(), seed=0)
    critic = _KnownCritic(torch.tensor([0.5, -0.5]))
    s = _obs(5)
    a, q = candidates(learner.actor, critic, s, 7, generator=torch.Generator().manual_seed(1))
    assert a.shape == (5, 7, 2) and q.shape == (5, 7)
    torch.testing.assert_close(q, -(a - torch.tensor([0.5, -0.5])).square().sum(-1))
    best = best_of_n(learner.actor, critic, s, 7, generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(best, a[torch.arange(5), q.argmax(1)])
    # Rows are state-major: the candidates of state b are the chains b*n .. b*n + n - 1 of one batched draw.
    rep = s.robot.repeat_interleave(7, 0)
    flat = learner.actor.sample(rep, s.humans.repeat_interleave(7, 0), s.mask.repeat_interleave(7, 0),
                                generator=torch.Generator().manual_seed(1))
    torch.testing.assert_close(flat.reshape(5, 7, 2), a)


def test_the_policy_step_pulls_the_chain_toward_the_critics_best_action():
    a_star = torch.tensor([0.6, -0.5])
    learner = QVPO(TINY, QVPOConfig(train_samples=16, entropy_samples=0, actor_lr=3e-3), ObsSpec(), seed=0)
    learner.critic = _KnownCritic(a_star)
    s = _obs(64, seed=2)
    gen = torch.Generator().manual_seed(3)
    before = learner.actor.sample(s.robot, s.humans, s.mask, generator=gen)
    for _ in range(300):
        metrics = learner.policy_update(s)
    gen = torch.Generator().manual_seed(3)
    after = learner.actor.sample(s.robot, s.humans, s.mask, generator=gen)
    d = lambda a: float((a.detach() - a_star).norm(dim=-1).mean())  # noqa: E731
    assert d(after) < 0.5 * d(before) and metrics["q_weight"] >= 0


def test_entropy_weight_anneals_linearly_to_its_floor():
    cfg = QVPOConfig(entropy_weight=0.02, entropy_weight_min=0.002, entropy_anneal_episodes=1000)
    assert cfg.entropy_weight_at(0) == 0.02
    assert cfg.entropy_weight_at(500) == pytest.approx(0.01)
    assert cfg.entropy_weight_at(950) == cfg.entropy_weight_at(10_000) == 0.002
    learner = QVPO(TINY, cfg, ObsSpec(), seed=0)
    learner.set_progress(500)
    assert learner.entropy_weight == pytest.approx(0.01)


def test_guidance_is_refused_and_bad_config_names_the_field():
    learner = QVPO(TINY, SMALL, ObsSpec(), seed=0)
    with pytest.raises(ValueError, match="guidance is not available for QVPO"):
        learner.act(_obs(2), guidance=[(lambda x, k: x.sum(-1), 1.0)])
    for field, value in [("train_samples", 0), ("entropy_samples", -1), ("actor_lr", 0.0),
                         ("entropy_weight_min", 0.5), ("actor_target_tau", 0.0)]:
        with pytest.raises(ValueError, match=f"qvpo.{field}"):
            QVPOConfig(**{field: value})
