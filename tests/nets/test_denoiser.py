import torch
import torch.nn.functional as F

from colson.nets.denoiser import DenoiserConfig, DiffusionActor, NoiseNet, mish
from colson.nets.gnn import GNNConfig


def test_fast_mish_equals_mish():
    x = torch.linspace(-30, 30, 20_001).reshape(-1, 1).repeat(1, 2)  # above the closed-form threshold
    assert torch.allclose(mish(x), F.mish(x), atol=1e-5, rtol=1e-5)
    small = torch.linspace(-5, 5, 11)
    assert torch.allclose(mish(small), F.mish(small))


def test_bound_network_equals_forward_at_every_step():
    torch.manual_seed(0)
    net = NoiseNet(DenoiserConfig(num_steps=100), cond_dim=32)
    actor = DiffusionActor(DenoiserConfig(num_steps=100), GNNConfig())
    sched = actor.schedule.respace(10)
    cond = torch.randn(4, 32)
    x = torch.randn(4, 2)
    eps_fn = net.bind(cond, sched)
    for j in range(sched.num_steps):
        k = sched.timesteps[j].repeat(4)
        assert torch.allclose(eps_fn(x, j), net(x, k, cond), atol=1e-5)


def test_actor_sampling_is_reproducible_and_bounded():
    torch.manual_seed(0)
    actor = DiffusionActor(DenoiserConfig(num_steps=20), GNNConfig())
    robot, humans, mask = torch.randn(5, 5), torch.randn(5, 3, 4), torch.ones(5, 3, dtype=torch.bool)
    with torch.inference_mode():
        a = actor.sample(robot, humans, mask, generator=torch.Generator().manual_seed(1))
        b = actor.sample(robot, humans, mask, generator=torch.Generator().manual_seed(1))
    assert torch.equal(a, b) and a.shape == (5, 2) and a.abs().max() <= 1
