from dataclasses import replace

import numpy as np
import pytest
import torch

from colson.algos.awac import AWAC, AWACConfig
from colson.algos.common import ObsSpec
from colson.nets.gaussian import LOG_STD_MAX, LOG_STD_MIN, GaussianConfig
from tests.algos.test_qsm import TINY, _KnownTwin, _obs

torch.set_num_threads(1)

SMALL = AWACConfig(actor=GaussianConfig(hidden=(32, 32)), actor_lr=3e-3)


def test_advantage_weights_pull_the_mean_toward_the_better_replay_actions():
    """Plain likelihood on uniform replay actions keeps the mean near 0; AWAC's weights move it toward a*."""
    a_star = torch.tensor([0.6, -0.5])
    obs = _obs(128, seed=1)
    g = torch.Generator().manual_seed(0)
    awac = AWAC(TINY, replace(SMALL, beta=0.002), ObsSpec(), seed=0)
    awac.critic = _KnownTwin(a_star)  # Q = -0.01 |a - a*|^2: A / beta = -5 |a - a*|^2 + const
    bc = AWAC(TINY, SMALL, ObsSpec(), seed=0)
    for _ in range(300):
        actions = torch.rand(128, 2, generator=g) * 2 - 1
        awac.actor_update(obs, actions)
        bc.actor_warm_start(obs, actions)
    dist = {name: float(np.linalg.norm(learner.act(obs, deterministic=True) - a_star.numpy(), axis=-1).mean())
            for name, learner in (("awac", awac), ("bc", bc))}
    assert dist["awac"] < 0.5 * dist["bc"], dist
    assert dist["awac"] < 0.25, dist


def test_behaviour_cloning_fits_the_demonstrated_action_and_the_std_stays_in_its_range():
    a_demo = torch.tensor([-0.4, 0.7])
    learner = AWAC(TINY, SMALL, ObsSpec(), seed=0)
    obs = _obs(64, seed=2)
    for _ in range(300):
        learner.actor_warm_start(obs, a_demo.expand(64, 2))
    np.testing.assert_allclose(learner.act(obs, deterministic=True), a_demo.expand(64, 2).numpy(), atol=0.05)
    log_std = learner.actor.log_std()
    assert torch.all(log_std >= LOG_STD_MIN) and torch.all(log_std <= LOG_STD_MAX)
    draws = learner.act(obs, deterministic=False)
    assert np.abs(draws).max() <= 1.0 and not np.array_equal(draws, learner.act(obs, deterministic=True))


def test_guidance_is_refused_with_a_clear_error():
    learner = AWAC(TINY, SMALL, ObsSpec(), seed=0)
    with pytest.raises(ValueError, match="guidance applies to diffusion policies only"):
        learner.act(_obs(2), guidance=[(lambda x, k: x.sum(-1), 1.0)])


@pytest.mark.parametrize("field,value", [("beta", 0.0), ("actor_lr", -1.0), ("weight_decay", -0.1)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"awac.{field}"):
        AWACConfig(**{field: value})
