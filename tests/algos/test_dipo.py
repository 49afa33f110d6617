from dataclasses import replace

import numpy as np
import pytest
import torch

from colson.algos.common import ObsSpec
from colson.algos.dipo import DIPO, MEMORY, DIPOConfig
from tests.algos.test_learners import replay_for
from tests.algos.test_qsm import TINY, _KnownTwin, _obs

torch.set_num_threads(1)


def _learner(seed=0, **dipo):
    return DIPO(TINY, DIPOConfig(**dipo), ObsSpec(), seed=seed)


def test_action_gradient_climbs_a_known_q_in_clipped_steps_and_stays_in_the_box():
    a_star = torch.tensor([2.0, -0.3])  # outside the box in x: the improved actions must stop at x = 1
    algo = _learner(action_gradient_steps=200)
    algo.critic = _KnownTwin(a_star)
    start = torch.rand(32, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1
    improved, gain = algo.improve_actions(_obs(32), start)
    assert gain > 0
    assert improved.abs().max() <= 1.0
    torch.testing.assert_close(improved, torch.tensor([1.0, -0.3]).expand(32, 2), atol=0.02, rtol=0)
    # Adam's steps are bounded by about lr per coordinate: K steps move an action at most K * lr.
    short = _learner(action_gradient_steps=5)
    short.critic = _KnownTwin(a_star)
    moved, _ = short.improve_actions(_obs(32), start)
    assert (moved - start).abs().max() <= 5 * short.dipo.action_lr * 1.01
    same, gain0 = _learner(action_gradient_steps=0).improve_actions(_obs(32), start)
    torch.testing.assert_close(same, start, rtol=0, atol=0)
    assert gain0 == 0.0


def test_train_step_writes_improved_actions_back_to_the_sampled_memory_rows_only():
    algo = _learner()
    replay = replay_for(algo)
    before = {k: v[: len(replay)].copy() for k, v in replay.data.items()}
    rng = np.random.default_rng(3)
    probe = np.random.default_rng(3)
    probe.integers(0, len(replay), TINY.batch_size)  # the critic batch
    memory_rows = probe.integers(0, len(replay), TINY.batch_size)
    metrics = algo.train_step(replay, rng)
    assert all(np.isfinite(v) for v in metrics.values())
    after = replay.data[MEMORY][: len(replay)]
    changed = np.flatnonzero(np.any(after != before[MEMORY], axis=-1))
    assert len(changed) > 0 and set(changed) <= set(memory_rows)
    for k in before:
        if k != MEMORY:
            np.testing.assert_array_equal(replay.data[k][: len(replay)], before[k], err_msg=k)


def test_without_accumulation_the_memory_stays_the_action_taken_and_improvement_starts_there():
    algo = _learner(accumulate=False)
    replay = replay_for(algo)
    replay.put(MEMORY, np.arange(len(replay)), np.zeros((len(replay), 2)))  # a memory that must be ignored
    before = replay.data[MEMORY][: len(replay)].copy()
    seen = []
    algo.improve_actions = lambda s, actions: (seen.append(actions.clone()), DIPO.improve_actions(algo, s, actions))[1]
    algo.train_step(replay, np.random.default_rng(3))
    np.testing.assert_array_equal(replay.data[MEMORY][: len(replay)], before)
    probe = np.random.default_rng(3)
    probe.integers(0, len(replay), TINY.batch_size)  # the critic batch
    rows = probe.integers(0, len(replay), TINY.batch_size)
    np.testing.assert_array_equal(seen[0].numpy(), replay.data["action"][rows])
    with pytest.raises(ValueError, match="dipo.accumulate"):
        DIPOConfig(accumulate="no")


def test_plain_ascent_moves_the_action_by_the_learning_rate_times_the_clipped_gradient():
    a_star = torch.tensor([0.9, -0.9])
    algo = _learner(action_optimizer="ascent", action_gradient_steps=1, action_lr=0.5, action_grad_ratio=100.0)
    algo.critic = _KnownTwin(a_star)
    start = torch.zeros(4, 2)
    moved, gain = algo.improve_actions(_obs(4), start)
    q_grad = -algo.critic.q1.q_from_embedding(None, start.requires_grad_(True)).sum()  # d(-Q)/da at the start
    (g,) = torch.autograd.grad(q_grad, start)
    torch.testing.assert_close(moved, (torch.zeros(4, 2) - 0.5 * g).clamp(-1, 1))
    assert gain > 0
    with pytest.raises(ValueError, match="dipo.action_optimizer must be one of adam, ascent"):
        DIPOConfig(action_optimizer="lbfgs")


def test_behaviour_cloning_step_concentrates_the_chain_at_the_demonstrated_action():
    a_demo = torch.tensor([0.6, -0.4])
    algo = DIPO(replace(TINY, actor_lr=3e-3), DIPOConfig(), ObsSpec(), seed=0)
    obs = _obs(64, seed=2)
    for _ in range(400):
        algo.bc_update(obs, a_demo.expand(64, 2))
    actions = algo.act(obs, deterministic=True, generator=torch.Generator().manual_seed(1))
    assert np.linalg.norm(actions - a_demo.numpy(), axis=-1).mean() < 0.1


def test_evaluation_uses_the_posterior_mean_chain():
    """deterministic=True runs the chain at eval_noise_scale 0: only x_K is drawn, the per-step noise is not."""
    algo = _learner()
    obs = _obs(4)
    noise = torch.randn(TINY.denoiser.num_steps + 1, 4, 2, generator=torch.Generator().manual_seed(1))
    no_step_noise = noise.clone()
    no_step_noise[1:] = 0
    np.testing.assert_array_equal(algo.act(obs, deterministic=True, noise=noise),
                                  algo.act(obs, deterministic=False, noise=no_step_noise))
    assert not np.array_equal(algo.act(obs, deterministic=False, noise=noise),
                              algo.act(obs, deterministic=False, noise=no_step_noise))


@pytest.mark.parametrize("field,value", [("action_lr", 0.0), ("action_gradient_steps", -1), ("grad_clip", -1.0),
                                         ("actor_target_tau", 0.0), ("eval_noise_scale", 2.0)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"dipo.{field}"):
        DIPOConfig(**{field: value})
