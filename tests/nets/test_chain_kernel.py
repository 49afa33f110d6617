"""The compiled few-robot chain against the torch chain it replaces (the oracle)."""

import pytest
import torch

from colson.nets.denoiser import BoundNoiseNet, DenoiserConfig, DiffusionActor
from colson.nets.gnn import GNNConfig


def _actor(hidden):
    torch.manual_seed(0)
    actor = DiffusionActor(DenoiserConfig(num_steps=100, hidden=hidden), GNNConfig())
    with torch.no_grad():
        actor.eps_net.out.weight.mul_(30.0)  # a score as steep as a trained one
        actor.eps_net.out.bias.uniform_(-0.5, 0.5)
    return actor


@pytest.mark.parametrize("hidden,batch", [([128, 128], 1), ([128, 128], 3), ([64, 32, 48], 2), ([16], 1)])
def test_compiled_chain_equals_torch_chain(monkeypatch, hidden, batch):
    actor = _actor(hidden)
    robot, humans = torch.randn(batch, 5), torch.randn(batch, 4, 4)
    mask = torch.ones(batch, 4, dtype=torch.bool)
    mask[0, 3] = False
    noise = torch.randn(101, batch, 2, generator=torch.Generator().manual_seed(3))
    with torch.inference_mode():
        compiled = actor.sample(robot, humans, mask, noise=noise)
        monkeypatch.setattr(BoundNoiseNet, "compiled_max_batch", 0)
        reference = actor.sample(robot, humans, mask, noise=noise)
    assert compiled.dtype == reference.dtype == torch.float32
    assert torch.allclose(compiled, reference, atol=1e-4), (compiled, reference)


def test_compiled_chain_is_used_only_for_small_batches(monkeypatch):
    calls = []
    original = BoundNoiseNet.compiled_chain
    monkeypatch.setattr(BoundNoiseNet, "compiled_chain", lambda self, *a: calls.append(1) or original(self, *a))
    actor = _actor([32, 32])
    with torch.inference_mode():
        for b in (1, BoundNoiseNet.compiled_max_batch, BoundNoiseNet.compiled_max_batch + 1):
            actor.sample(torch.randn(b, 5), torch.randn(b, 2, 4), torch.ones(b, 2, dtype=torch.bool),
                         generator=torch.Generator().manual_seed(0))
    assert len(calls) == 2


def test_chains_that_need_gradients_stay_on_torch():
    actor = _actor([32, 32])
    robot, humans, mask = torch.randn(1, 5), torch.randn(1, 2, 4), torch.ones(1, 2, dtype=torch.bool)
    a = actor.sample(robot, humans, mask, generator=torch.Generator().manual_seed(0))  # autograd on
    assert a.requires_grad


def test_packed_weights_follow_in_place_updates(monkeypatch):
    # The kernels' weights are packed once per parameter version: an optimiser step must reach them.
    actor = _actor([32, 32])
    robot, humans, mask = torch.randn(2, 5), torch.randn(2, 3, 4), torch.ones(2, 3, dtype=torch.bool)
    noise = torch.randn(101, 2, 2, generator=torch.Generator().manual_seed(1))
    with torch.inference_mode():
        before = actor.sample(robot, humans, mask, noise=noise)
    with torch.no_grad():
        actor.eps_net.hidden[0].weight.mul_(-1.0)
        actor.eps_net.out.bias.add_(0.3)
    with torch.inference_mode():
        after = actor.sample(robot, humans, mask, noise=noise)
        monkeypatch.setattr(BoundNoiseNet, "compiled_max_batch", 0)
        reference = actor.sample(robot, humans, mask, noise=noise)
    assert not torch.allclose(before, after, atol=1e-3)
    assert torch.allclose(after, reference, atol=1e-4)
