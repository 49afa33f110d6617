import numpy as np
import pytest
import torch

from colson.algos.bc import BC, BCConfig
from colson.algos.common import ObsSpec, ReplayBuffer, transition_columns
from colson.config import TrainConfig
from colson.nets.gaussian import GaussianConfig
from tests.algos.test_qsm import TINY, _batch, _obs

torch.set_num_threads(1)

SMALL = BCConfig(actor=GaussianConfig(hidden=(32, 32)), lr=3e-3)


def _demo_replay(n=256, seed=0) -> ReplayBuffer:
    """Transitions whose action is a fixed function of the state: a = tanh(robot[:, :2] / 2)."""
    b = _batch(n, seed=seed)
    rows = {"robot": b.obs.robot, "humans": b.obs.humans, "mask": b.obs.mask,
            "action": torch.tanh(b.obs.robot[:, :2] / 2), "reward": b.reward, "next_robot": b.next_obs.robot,
            "next_humans": b.next_obs.humans, "next_mask": b.next_obs.mask, "terminated": b.not_done == 0,
            "truncated": torch.zeros(n, dtype=bool), "episode_id": torch.arange(n),
            "step_idx": torch.zeros(n, dtype=torch.int32)}
    replay = ReplayBuffer(n, transition_columns(3, ObsSpec()))
    replay.add(**{k: v.numpy() for k, v in rows.items()})
    return replay


def test_cloning_fits_a_state_dependent_demonstrator():
    replay = _demo_replay()
    learner = BC(TINY, SMALL, ObsSpec(), seed=0)
    rng = np.random.default_rng(0)
    steps = [learner.train_step(replay, rng) for _ in range(400)]
    rows = replay.get(np.arange(len(replay)))
    obs = type(_obs(1))(*(torch.as_tensor(rows[k]) for k in ("robot", "humans", "mask")))
    error = np.abs(learner.act(obs, deterministic=True) - rows["action"]).mean()
    assert error < 0.05, error
    assert np.mean([m["action_mse"] for m in steps[-20:]]) < 0.1 * np.mean([m["action_mse"] for m in steps[:5]])
    assert learner.num_updates == 400


def test_guidance_is_refused_and_there_is_no_critic_to_warm():
    learner = BC(TINY, SMALL, ObsSpec(), seed=0)
    with pytest.raises(ValueError, match="guidance applies to diffusion policies only"):
        learner.act(_obs(2), guidance=[(lambda x, k: x.sum(-1), 1.0)])
    with pytest.raises(ValueError, match="critic_warm_start_updates must be 0 for algo bc"):
        TrainConfig(algo="bc", critic_warm_start_updates=10)
    assert BC.OFFLINE


def test_bad_config_names_the_field():
    with pytest.raises(ValueError, match="bc.lr"):
        BCConfig(lr=0.0)
