"""The compiled Mish MLP against the torch NoiseNet it mirrors: forward and vector-Jacobian product over random
widths and depths, Mish itself, and the structural check that refuses any other network."""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from colson.nets import mish_mlp
from colson.nets.denoiser import DenoiserConfig, DiffusionActor, NoiseNet
from colson.nets.gnn import GNNConfig
from colson.nets.schedule import Schedule


def _shapes(count: int, seed: int = 0):
    """(hidden widths, action dim) drawn at random: 1 to 4 layers of 1 to 70 units, 1 to 3 action dims."""
    g = np.random.default_rng(seed)
    return [(tuple(int(w) for w in g.integers(1, 71, g.integers(1, 5))), int(g.integers(1, 4)))
            for _ in range(count)]


def _net(hidden, action_dim, seed):
    torch.manual_seed(seed)
    net = NoiseNet(DenoiserConfig(hidden=hidden, num_steps=10), cond_dim=6, action_dim=action_dim)
    with torch.no_grad():  # away from the small init, so that pre-activations span Mish's regimes
        for m in net.modules():
            if isinstance(m, nn.Linear):
                m.weight.normal_(0.0, 2.0 / m.in_features ** 0.5)
                if m.bias is not None:
                    m.bias.normal_(0.0, 1.0)
    return net


@pytest.mark.parametrize("hidden,action_dim", _shapes(8))
def test_forward_and_vjp_equal_torch(hidden, action_dim):
    net = _net(hidden, action_dim, seed=len(hidden) * 100 + sum(hidden))
    b, sched = 33, Schedule.vp(10)
    g = torch.Generator().manual_seed(1)
    x = 3.0 * torch.randn(b, action_dim, generator=g)
    cond = 2.0 * torch.randn(b, 6, generator=g)
    cot = torch.randn(b, action_dim, generator=g, dtype=torch.float64)
    j = 4
    with torch.no_grad():
        eps_fn = net.bind(cond, sched)
        ref32 = eps_fn(x, j)  # the sampler's torch path
    eps, jtg = mish_mlp.eps_rows(mish_mlp.pack(net), x.numpy(), eps_fn.bias[j].numpy(), cot.numpy())
    assert eps.dtype == np.float32 and jtg.dtype == np.float64
    size = np.abs(ref32.numpy()).max()  # float32 rounding is relative to the sums' size, not each output's
    np.testing.assert_allclose(eps, ref32.numpy(), rtol=1e-5, atol=1e-5 * size)
    # Autograd in float64 through the training-time trunk (NoiseNet.forward's, from the same first-layer bias):
    # the compiled backward is float64 over float32 pre-activations, so it agrees to their rounding.
    net64 = copy.deepcopy(net).double()
    x64 = x.double().requires_grad_(True)
    out = net64._trunk(net64.in_x(x64) + eps_fn.bias[j].double())
    (want,) = torch.autograd.grad((out * cot).sum(), x64)
    np.testing.assert_allclose(eps, out.detach().numpy(), rtol=1e-5, atol=1e-5 * size)
    scale = np.abs(want.numpy()).max()
    np.testing.assert_allclose(jtg, want.numpy(), rtol=1e-4, atol=1e-5 * scale)
    assert np.array_equal(mish_mlp.eps_rows(mish_mlp.pack(net), x.numpy(), eps_fn.bias[j].numpy()), eps)


def test_mish_equals_torch_in_every_regime():
    v = np.concatenate([np.linspace(-30, 30, 2001), [-20.0, 20.0, 0.0, -1e-8, 1e-8]]).astype(np.float32)
    ref = F.mish(torch.from_numpy(v).double()).numpy()
    got = np.array([mish_mlp.mish(np.float32(u)) for u in v])
    np.testing.assert_allclose(got, ref, rtol=2e-7, atol=1e-7)
    t = torch.from_numpy(v).double().requires_grad_(True)
    (dref,) = torch.autograd.grad(F.mish(t).sum(), t)
    dgot = np.array([mish_mlp.mish_grad(np.float32(u), mish_mlp.mish_exp(np.float32(u))[1]) for u in v])
    np.testing.assert_allclose(dgot, dref.numpy(), rtol=1e-6, atol=1e-6)


class _Scaled(nn.Module):
    def forward(self, x):
        return 2 * x


@pytest.mark.parametrize("change,message", [
    (lambda n: setattr(n, "act", nn.ReLU()), "NoiseNet.act is ReLU"),
    (lambda n: setattr(n, "norm", nn.LayerNorm(4)), "other submodules: norm \\(LayerNorm\\)"),
    (lambda n: n.hidden.append(nn.Sequential(nn.Linear(4, 4))), "hidden\\[1\\] must be an nn.Linear; got Sequential"),
    (lambda n: setattr(n, "in_x", nn.Linear(2, 4)), "in_x must have no bias"),
    (lambda n: setattr(n, "out", nn.Linear(4, 2, bias=False)), "out must have a bias"),
    (lambda n: setattr(n, "out", nn.Linear(5, 2)), "out takes 5 inputs; the layer before it gives 4"),
    (lambda n: setattr(n, "out", nn.Linear(4, 3)), "out gives 3 outputs for 2 action inputs"),
    (lambda n: setattr(n, "hidden", nn.Sequential(*n.hidden)), "must be an nn.ModuleList"),
    (lambda n: setattr(n, "act", _Scaled()), "NoiseNet.act is _Scaled"),
])
def test_another_architecture_is_refused_by_name(change, message):
    net = NoiseNet(DenoiserConfig(hidden=(4, 4), num_steps=10), cond_dim=3)
    mish_mlp.check_noise_net(net)
    change(net)
    with pytest.raises(TypeError, match=message):
        mish_mlp.pack(net)


def test_sampling_compiled_refuses_a_changed_network():
    torch.manual_seed(0)
    actor = DiffusionActor(DenoiserConfig(hidden=(8, 8), num_steps=5), GNNConfig(hidden=8, embed=4, layers=1))
    robot, humans, mask = torch.randn(2, 5), torch.randn(2, 1, 4), torch.ones(2, 1, dtype=torch.bool)
    actor.eps_net.act = nn.Tanh()
    for row_exact in (True, False):  # evaluation's path, and training's few-row compiled chain
        with torch.inference_mode(), pytest.raises(TypeError, match="Mish activations; NoiseNet.act is Tanh"):
            actor.sample(robot, humans, mask, row_exact=row_exact)
    # torch's path (here under autograd) computes what the module says
    assert actor.sample(robot, humans, mask, generator=torch.Generator().manual_seed(0)).shape == (2, 2)


def test_sources_digest_follows_the_file(tmp_path):
    import types

    mod = types.SimpleNamespace(__file__=str(tmp_path / "m.py"))
    (tmp_path / "m.py").write_text("a = 1\n")
    first = mish_mlp.sources_digest(mod)
    (tmp_path / "m.py").write_text("a = 2\n")
    assert mish_mlp.sources_digest(mod) != first
