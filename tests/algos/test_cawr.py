from dataclasses import replace

import numpy as np
import pytest
import torch

from colson.algos.cawr import CAWR, CAWRConfig
from colson.algos.common import ObsSpec
from colson.nets.gaussian import GaussianConfig
from tests.algos.test_qsm import TINY, _KnownTwin, _obs

torch.set_num_threads(1)

SMALL = CAWRConfig(actor=GaussianConfig(hidden=(32, 32)), actor_lr=3e-3)


def test_weights_pull_the_mean_toward_the_better_replay_actions():
    """Plain likelihood on uniform replay actions keeps the mean near 0; CAWR's weights move it toward a*."""
    a_star = torch.tensor([0.6, -0.5])
    obs = _obs(128, seed=1)
    g = torch.Generator().manual_seed(0)
    cawr = CAWR(TINY, replace(SMALL, beta=0.3), ObsSpec(), seed=0)
    cawr.critic = _KnownTwin(a_star)
    bc = CAWR(TINY, SMALL, ObsSpec(), seed=0)
    for _ in range(300):
        actions = torch.rand(128, 2, generator=g) * 2 - 1
        cawr.actor_update(obs, actions)
        bc.actor_warm_start(obs, actions)
    dist = {name: float(np.linalg.norm(learner.act(obs, deterministic=True) - a_star.numpy(), axis=-1).mean())
            for name, learner in (("cawr", cawr), ("bc", bc))}
    assert dist["cawr"] < 0.6 * dist["bc"], dist


def test_advantage_is_against_the_policy_draws_and_weights_are_clipped():
    """Policy mean at a* (the Q maximum): the replay action a* beats the draws around it, a far one loses."""
    a_star = torch.tensor([0.2, 0.1])
    cawr = CAWR(TINY, replace(SMALL, max_weight=3.0), ObsSpec(), seed=0)
    cawr.critic = _KnownTwin(a_star)
    obs, mean = _obs(64), a_star.expand(64, 2)
    assert torch.all(cawr.advantage(obs, a_star.expand(64, 2), mean) > 0)
    assert torch.all(cawr.advantage(obs, torch.tensor([-0.9, 0.9]).expand(64, 2), mean) < 0)
    actions = torch.rand(64, 2, generator=torch.Generator().manual_seed(1)) * 2 - 1
    m = cawr.actor_update(obs, actions)
    assert m["max_weight"] <= 3.0 and m["advantage_std"] > 0


@pytest.mark.parametrize("field,value", [("beta", 0.0), ("max_weight", -1.0), ("baseline_samples", 0),
                                         ("weight_decay", -0.1)])
def test_bad_config_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"cawr.{field}"):
        CAWRConfig(**{field: value})
