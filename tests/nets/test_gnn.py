import torch

from colson.nets.gnn import CrowdGNN, GNNConfig


def _batch(b=6, n=5, seed=0):
    g = torch.Generator().manual_seed(seed)
    robot = torch.randn(b, 5, generator=g) * 3
    humans = torch.randn(b, n, 4, generator=g) * 3
    mask = torch.ones(b, n, dtype=torch.bool)
    mask[0, 3:] = False  # a row with fewer pedestrians
    return robot, humans, mask


def test_padding_with_masked_slots_gives_identical_outputs():
    torch.manual_seed(0)
    net = CrowdGNN(GNNConfig())
    robot, humans, mask = _batch()
    base = net(robot, humans, mask)
    padded_h = torch.full((6, 20, 4), float("nan"))  # whatever sits in padded slots must not leak
    padded_h[:, :5] = humans
    padded_m = torch.zeros(6, 20, dtype=torch.bool)
    padded_m[:, :5] = mask
    out = net(robot, padded_h, padded_m)
    assert torch.isfinite(out).all()
    assert torch.allclose(out, base, atol=1e-6)
    # the masked slots of row 0 are equivalent to not having those pedestrians at all
    alone = net(robot[:1], humans[:1, :3], mask[:1, :3])
    assert torch.allclose(alone, base[:1], atol=1e-6)


def test_encoder_is_permutation_invariant_and_handles_empty_crowds():
    torch.manual_seed(0)
    net = CrowdGNN(GNNConfig())
    robot, humans, mask = _batch()
    mask[:] = True
    perm = torch.tensor([4, 2, 0, 1, 3])
    assert torch.allclose(net(robot, humans, mask), net(robot, humans[:, perm], mask[:, perm]), atol=1e-5)
    empty = net(robot, humans[:, :0], mask[:, :0])
    assert empty.shape == (6, 32) and torch.isfinite(empty).all()


def test_initial_attention_is_not_saturated():
    torch.manual_seed(0)
    net = CrowdGNN(GNNConfig())
    robot, humans, mask = _batch(b=64)
    mask[:] = True
    x = torch.cat([net.w_r(robot).unsqueeze(1), net.w_h(humans)], 1)  # (B, 1+N, E)
    attn = torch.softmax(torch.einsum("bie,ef,bjf->bij", x, net.w_a, x), -1)
    assert attn.max(-1).values.mean() < 0.9  # unit-randn W_a (RGL) gives near one-hot rows here
