"""Row-exact compiled forward passes: equal to the torch modules to float32 rounding, and each row the same bits
whatever batch it is computed in."""

import numpy as np
import pytest
import torch
from torch import nn

from colson.nets.compiled import (condition_rows, critic_rows, encoder_rows, gaussian_mean_rows, mlp_rows,
                                  pack_mlp, sequential_layers)
from colson.nets.critic import Critic, CriticConfig
from colson.nets.denoiser import DenoiserConfig, DiffusionActor, Mish
from colson.nets.gaussian import GaussianActor, GaussianConfig
from colson.nets.gnn import CrowdGNN, GNNConfig
from colson.nets.schedule import row_noise


def _inputs(b: int, n: int, seed: int = 0):
    g = np.random.default_rng(seed)
    robot = g.normal(size=(b, 5)).astype(np.float32) * 3
    humans = g.normal(size=(b, n, 4)).astype(np.float32) * 3
    mask = g.random((b, n)) < 0.7
    mask[0] = False  # a row without pedestrians
    humans[~mask] = np.nan  # padded slots may hold anything
    return robot, humans, mask


def _torch(*arrays):
    return [torch.from_numpy(a) for a in arrays]


@pytest.mark.parametrize("hidden,embed,layers", [(64, 32, 2), (16, 8, 1), (24, 12, 3)])
def test_encoder_equals_the_torch_module(hidden, embed, layers):
    torch.manual_seed(hidden + layers)
    enc = CrowdGNN(GNNConfig(hidden=hidden, embed=embed, layers=layers))
    robot, humans, mask = _inputs(33, 7)
    with torch.no_grad():
        ref = enc(*_torch(robot, humans, mask)).numpy()
    got = encoder_rows(enc, robot, humans, mask)
    np.testing.assert_allclose(got, ref, rtol=1e-5, atol=1e-5)


def test_gaussian_mean_and_critic_equal_the_torch_modules():
    torch.manual_seed(1)
    gnn = GNNConfig(hidden=16, embed=8)
    robot, humans, mask = _inputs(20, 5, seed=1)
    t = _torch(robot, humans, mask)
    for cfg in (GaussianConfig(hidden=(32, 32)), GaussianConfig(hidden=(16,), tanh_mean=False, fixed_std=0.4)):
        actor = GaussianActor(cfg, gnn)
        nn.init.normal_(actor.mean_head.weight)  # leave the near-zero init, so tanh is exercised
        with torch.no_grad():
            ref = actor.mean(*t).numpy()
        np.testing.assert_allclose(gaussian_mean_rows(actor, robot, humans, mask), ref, rtol=1e-5, atol=1e-5)
    critic = Critic(CriticConfig(hidden=(32, 16)), gnn)
    action = np.random.default_rng(2).uniform(-1, 1, (20, 2)).astype(np.float32)
    with torch.no_grad():
        ref = critic(*t, torch.from_numpy(action)).numpy()
    np.testing.assert_allclose(critic_rows(critic, robot, humans, mask, action), ref, rtol=1e-5, atol=1e-5)


def test_diffusion_condition_equals_the_torch_first_layer():
    torch.manual_seed(3)
    actor = DiffusionActor(DenoiserConfig(hidden=(32, 32), num_steps=10), GNNConfig(hidden=16, embed=8))
    robot, humans, mask = _inputs(9, 4, seed=3)
    with torch.no_grad():
        ref = actor.eps_net.in_c(actor.encoder(*_torch(robot, humans, mask))).numpy()
    np.testing.assert_allclose(condition_rows(actor, robot, humans, mask), ref, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("sizes,acts", [([3, 40, 7], [nn.ReLU, None]), ([5, 9, 9, 2], [Mish, nn.Tanh, None]),
                                        ([4, 1], [None])])
def test_mlp_over_random_shapes_equals_torch(sizes, acts):
    torch.manual_seed(len(sizes))
    mods = []
    for a, b, act in zip(sizes[:-1], sizes[1:], acts):
        mods.append(nn.Linear(a, b))
        if act is not None:
            mods.append(act())
    seq = nn.Sequential(*mods)
    x = np.random.default_rng(4).normal(size=(17, sizes[0])).astype(np.float32) * 4
    with torch.no_grad():
        ref = seq(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(mlp_rows(pack_mlp(sequential_layers(seq)), x), ref, rtol=1e-5, atol=1e-5)


def test_an_architecture_it_does_not_know_is_refused():
    with pytest.raises(TypeError, match="LayerNorm"):
        sequential_layers(nn.Sequential(nn.Linear(2, 3), nn.LayerNorm(3)))
    with pytest.raises(TypeError, match="ReLU"):
        sequential_layers(nn.Sequential(nn.ReLU(), nn.Linear(2, 3)))


def _same_rows(fn, robot, humans, mask, *extra):
    """fn's rows computed in the whole batch, alone, in a slice of 7, and in reversed order are the same bits."""
    full = fn(robot, humans, mask, *extra)
    for rows in ([4], list(range(3, 10)), list(range(len(robot)))[::-1]):
        part = fn(robot[rows], humans[rows], mask[rows], *(e[rows] for e in extra))
        assert np.array_equal(part, full[rows]), rows


def test_each_row_is_the_same_bits_in_any_batch():
    torch.manual_seed(5)
    gnn = GNNConfig()
    robot, humans, mask = _inputs(64, 20, seed=5)
    enc = CrowdGNN(gnn)
    _same_rows(lambda *a: encoder_rows(enc, *a), robot, humans, mask)
    actor = GaussianActor(GaussianConfig(), gnn)
    _same_rows(lambda *a: gaussian_mean_rows(actor, *a), robot, humans, mask)
    critic = Critic(CriticConfig(), gnn)
    action = np.random.default_rng(6).uniform(-1, 1, (64, 2)).astype(np.float32)
    _same_rows(lambda *a: critic_rows(critic, *a), robot, humans, mask, action)
    # fewer padded slots: the same function of the real pedestrians
    keep = mask.sum(1).max()
    order = np.argsort(~mask, axis=1, kind="stable")  # real pedestrians first, in slot order
    dense = np.take_along_axis(humans, order[..., None], 1)[:, :keep]
    assert np.array_equal(encoder_rows(enc, robot, dense, np.take_along_axis(mask, order, 1)[:, :keep]),
                          encoder_rows(enc, robot, humans, mask))


def test_diffusion_actions_are_the_same_bits_in_any_batch():
    torch.manual_seed(7)
    actor = DiffusionActor(DenoiserConfig(), GNNConfig()).eval()
    robot, humans, mask = _inputs(40, 10, seed=7)
    rngs = [np.random.default_rng([0, c]) for c in range(40)]
    noise = row_noise(rngs, actor.schedule.num_steps)  # (K + 1, 40, 2)

    def act(rows):
        with torch.inference_mode():
            return actor.sample(*_torch(robot[rows], humans[rows], mask[rows]), noise=noise[:, rows],
                                row_exact=True).numpy()

    full = act(list(range(40)))
    for rows in ([0], [5], list(range(7, 14)), list(range(40))[::-1]):
        assert np.array_equal(act(rows), full[rows]), rows
    with torch.inference_mode():  # the torch path computes the same function
        ref = actor.sample(*_torch(robot, humans, mask), noise=noise).numpy()
    np.testing.assert_allclose(full, ref, atol=1e-4)
