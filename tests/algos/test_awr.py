import numpy as np
import pytest
import torch

from colson.algos.awr import AWR, AWRConfig, td_lambda_returns
from colson.algos.common import ObsSpec, returns_to_go
from colson.nets.gaussian import GaussianConfig
from tests.algos.test_learners import replay_for
from tests.algos.test_qsm import TINY, _obs

torch.set_num_threads(1)

SMALL = AWRConfig(actor=GaussianConfig(hidden=(32, 32), tanh_mean=False, fixed_std=0.4), refresh_every=10,
                  window=48)


def _lambda_return_by_n_step_sums(r, v_next, not_done, discount, lam):
    """One episode's TD(lambda) returns as the lambda-weighted average of n-step returns (the forward view)."""
    T = len(r)
    out = np.zeros(T)
    for t in range(T):
        g, disc, total, alive = 0.0, 1.0, 0.0, 1.0
        for n in range(1, T - t + 1):
            k = t + n - 1
            g += disc * alive * r[k]
            alive *= not_done[k]
            disc *= discount
            g_n = g + disc * alive * v_next[k]  # n-step return, bootstrapped at s'_k
            total += (1 - lam) * lam ** (n - 1) * g_n if n < T - t else lam ** (n - 1) * g_n
        out[t] = total
    return out


def test_td_lambda_matches_the_forward_view_on_interleaved_episodes():
    rng = np.random.default_rng(0)
    episodes = [(0, 6, True), (1, 4, False), (2, 5, True)]  # (id, length, ends terminated)
    rows = []
    for eid, length, term in episodes:
        for t in range(length):
            rows.append((eid, t, rng.normal(), rng.normal(), 0.0 if (term and t == length - 1) else 1.0))
    perm = rng.permutation(len(rows))  # the replay interleaves the environments' rows
    eid, step, r, v_next, m = (np.array(c) for c in zip(*[rows[i] for i in perm]))
    got = td_lambda_returns(r, v_next, m, eid, step, discount=0.9, lam=0.8)
    for e, length, _ in episodes:
        sel = np.flatnonzero(eid == e)
        sel = sel[np.argsort(step[sel])]
        want = _lambda_return_by_n_step_sums(r[sel], v_next[sel], m[sel], 0.9, 0.8)
        np.testing.assert_allclose(got[sel], want, rtol=1e-12, atol=1e-12)
    # lambda = 1 on terminated episodes is the Monte Carlo return; lambda = 0 the one-step target.
    done = np.isin(eid, [0, 2])
    np.testing.assert_allclose(td_lambda_returns(r, v_next, m, eid, step, 0.9, 1.0)[done],
                               returns_to_go(r, eid, step, 0.9)[done], rtol=1e-12)
    np.testing.assert_allclose(td_lambda_returns(r, v_next, m, eid, step, 0.9, 0.0), r + 0.9 * m * v_next,
                               rtol=1e-12)


def test_refresh_covers_the_newest_window_and_caps_the_weights():
    learner = AWR(TINY, SMALL, ObsSpec(), seed=0)
    replay = replay_for(learner, n=64)
    learner.refresh(replay)
    np.testing.assert_array_equal(learner.rows, np.arange(16, 64))
    assert learner.weights.shape == learner.returns.shape == (48,)
    assert np.all(learner.weights > 0) and np.all(learner.weights <= SMALL.max_weight)


def test_advantage_weights_pull_the_mean_toward_the_better_actions():
    a_star = torch.tensor([0.6, -0.5])
    obs = _obs(128, seed=1)
    g = torch.Generator().manual_seed(0)
    awr, bc = (AWR(TINY, AWRConfig(actor=SMALL.actor, actor_lr=3e-3), ObsSpec(), seed=0) for _ in range(2))
    for _ in range(300):
        actions = torch.rand(128, 2, generator=g) * 2 - 1
        w = torch.exp(-5 * (actions - a_star).square().sum(-1))  # what Eq. (2) gives a critic that knows a*
        awr.actor_update(obs, actions, w / w.mean())
        bc.actor_update(obs, actions, torch.ones(128))
    dist = {name: float(np.linalg.norm(learner.act(obs, deterministic=True) - a_star.numpy(), axis=-1).mean())
            for name, learner in (("awr", awr), ("bc", bc))}
    assert dist["awr"] < 0.5 * dist["bc"], dist
    assert dist["awr"] < 0.25, dist


def test_the_bound_penalty_pulls_a_mean_outside_the_box_back():
    learner = AWR(TINY, AWRConfig(actor=SMALL.actor, actor_lr=1e-2), ObsSpec(), seed=0)
    obs = _obs(64, seed=2)
    outside = torch.full((64, 2), 3.0)  # demonstrations the linear mean would follow out of the box
    for _ in range(200):
        learner.actor_update(obs, outside, torch.ones(64))
    mean = learner.actor.mean(obs.robot, obs.humans, obs.mask).detach()
    # Stationary point of (3 - mu)^2 / (2 sigma^2) + c_b (mu - 1)^2 / 2: mu = (3 / sigma^2 + c_b) / (1 / sigma^2 + c_b).
    inv_var = 1 / 0.4**2
    np.testing.assert_allclose(mean.numpy(), (3 * inv_var + 10) / (inv_var + 10), atol=0.01)
    assert np.abs(learner.act(obs, deterministic=True)).max() <= 1.0


@pytest.mark.parametrize("field,value", [("beta", 0.0), ("lam", 1.5), ("momentum", 1.0), ("window", 0),
                                         ("refresh_every", 0), ("actor_steps", 0), ("bound_weight", -1.0)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"awr.{field}"):
        AWRConfig(**{field: value})
    with pytest.raises(ValueError, match="awr.actor.fixed_std"):
        AWRConfig(actor=GaussianConfig(fixed_std=0.0))
