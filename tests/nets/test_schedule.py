import math

import pytest
import torch

from colson.nets.schedule import Schedule, q_sample, sample, vp_betas


@pytest.mark.parametrize("steps", [5, 20, 100])
def test_vp_schedule_is_t_invariant(steps):
    abar = torch.cumprod(1 - vp_betas(steps), 0)
    assert abar[-1].item() == pytest.approx(math.exp(-(0.1 + 10.0) / 2), rel=1e-9)
    assert torch.all(abar[1:] < abar[:-1])


def test_q_sample_matches_closed_form():
    sched = Schedule.vp(100)
    g = torch.Generator().manual_seed(0)
    x0 = torch.rand(64, 2, generator=g) * 2 - 1
    k = torch.randint(0, 100, (64,), generator=g)
    noise = torch.randn(64, 2, generator=g)
    betas = vp_betas(100)
    for i in range(64):
        abar = torch.prod(1 - betas[: k[i] + 1]).item()
        expected = math.sqrt(abar) * x0[i].double() + math.sqrt(1 - abar) * noise[i].double()
        got = q_sample(x0, k, noise, sched)[i].double()
        assert torch.allclose(got, expected, atol=1e-5)


def test_respaced_chain_keeps_endpoints_and_cumulative_products():
    full = Schedule.vp(100)
    short = full.respace(10)
    assert short.num_steps == 10
    assert short.timesteps[0] == 0 and short.timesteps[-1] == 99
    assert torch.allclose(short.alphas_bar, full.alphas_bar[short.timesteps])
    assert short.sigmas[0] == 0  # the last executed step adds no noise
    assert short.guidance_sigmas[0] == short.sigmas[1] > 0  # but is guided, with the clipped std
    assert torch.equal(short.guidance_sigmas[1:], short.sigmas[1:])
    with pytest.raises(ValueError, match="1..100"):
        full.respace(101)


def _linear_eps(scale):
    return lambda x, j: scale * x + 0.01 * (j + 1)


def test_injected_noise_makes_sampling_deterministic():
    sched = Schedule.vp(100)
    noise = torch.randn(101, 8, 2, generator=torch.Generator().manual_seed(3))
    a = sample(_linear_eps(0.3), sched, (8, 2), noise=noise)
    b = sample(_linear_eps(0.3), sched, (8, 2), noise=noise.clone())
    assert torch.equal(a, b)
    c = sample(_linear_eps(0.3), sched, (8, 2), generator=torch.Generator().manual_seed(4))
    assert not torch.equal(a, c)
    assert a.abs().max() <= 1.0


def _reference_chain(eps_fn, sched, noise, guidance=()):
    """Paper Algorithm 2 step by step in float64 (the last step guided with the next-to-last step's sigma)."""
    x = noise[0].double()
    for row, j in enumerate(range(sched.num_steps - 1, -1, -1)):
        abar = sched.alphas_bar.double()[j]
        abar_prev = sched.alphas_bar_prev.double()[j]
        beta = 1 - abar / abar_prev
        xk = x.clone().requires_grad_(True)
        x0_hat = (xk - (1 - abar).sqrt() * eps_fn(xk, j)) / abar.sqrt()
        sigma = (beta * (1 - abar_prev) / (1 - abar)).sqrt()
        if guidance:
            total = sum(w * fn(x0_hat, j) for fn, w in guidance).sum()
            (grad,) = torch.autograd.grad(total, xk)
            sigma_g = sigma if j > 0 else sched.sigmas.double()[1]
            moved = (grad != 0).any(dim=1, keepdim=True)  # the shifted x0_hat is clipped to the box
            x0_hat = torch.where(moved, x0_hat.clamp(-1, 1), x0_hat) - sigma_g * grad
        mu = beta * abar_prev.sqrt() / (1 - abar) * x0_hat + (1 - beta).sqrt() * (1 - abar_prev) / (1 - abar) * xk
        x = (mu + sigma * noise[row + 1].double()).clamp(-1, 1).detach()
    return x


def test_fast_and_explicit_paths_match_the_reference_chain():
    sched = Schedule.vp(30)
    noise = torch.randn(31, 16, 2, generator=torch.Generator().manual_seed(1))
    eps_fn = _linear_eps(0.5)
    ref = _reference_chain(eps_fn, sched, noise)
    fast = sample(eps_fn, sched, (16, 2), noise=noise)
    slow, x0_hats = sample(eps_fn, sched, (16, 2), noise=noise, return_x0_hats=True)
    assert x0_hats.shape == (30, 16, 2)
    assert torch.allclose(fast.double(), ref, atol=1e-4)
    assert torch.allclose(slow.double(), ref, atol=1e-4)


def test_guidance_follows_the_gradient_through_the_network_to_x_k():
    sched = Schedule.vp(30)
    noise = torch.randn(31, 16, 2, generator=torch.Generator().manual_seed(2))
    target = torch.tensor([0.6, -0.4])
    eps_fn = _linear_eps(0.5)  # d eps / d x_k != 0, so the chain rule through eps matters
    cost = lambda x0, k: ((x0 - target.to(x0.dtype)) ** 2).sum(-1)  # noqa: E731
    guided = sample(eps_fn, sched, (16, 2), noise=noise, guidance=[(cost, 2.0)])
    ref = _reference_chain(eps_fn, sched, noise, guidance=[(cost, 2.0)])
    assert torch.allclose(guided.double(), ref, atol=1e-4)
    plain = sample(eps_fn, sched, (16, 2), noise=noise)
    assert cost(guided, 0).mean() < cost(plain, 0).mean()
    zero = sample(eps_fn, sched, (16, 2), noise=noise, guidance=[(cost, 0.0)])
    assert torch.allclose(zero, plain, atol=1e-5)


def test_guided_step_hook_sees_every_step_and_changes_nothing():
    sched = Schedule.vp(12)
    noise = torch.randn(13, 3, 2, generator=torch.Generator().manual_seed(4))
    eps_fn = _linear_eps(0.5)
    cost = lambda x0, k: (x0 ** 2).sum(-1)  # noqa: E731
    seen = []
    hooked = sample(eps_fn, sched, (3, 2), noise=noise, guidance=[(cost, 1.0)],
                    on_guided_step=lambda j, xk, x0, g: seen.append((j, xk.shape, x0.shape, g.shape)))
    plain = sample(eps_fn, sched, (3, 2), noise=noise, guidance=[(cost, 1.0)])
    assert torch.equal(hooked, plain)
    assert [s[0] for s in seen] == list(range(11, -1, -1))
    assert all(shape == (3, 2) for s in seen for shape in s[1:])


class _Bound:
    """The attributes `runs_compiled` reads from a `BoundNoiseNet`."""

    compiled_max_batch = 8

    def __init__(self, row_exact):
        self.row_exact = row_exact

    def compiled_chain(self, *args):
        raise AssertionError("not called here")


class _Compiled(list):
    def compiled_chain(self, *args, **kwargs):
        raise AssertionError("not called here")


@pytest.mark.parametrize("row_exact,batch,guidance,grad,dtype,diagnostics,want", [
    (True, 500, None, False, torch.float32, False, True),  # evaluation: every batch size, unguided...
    (True, 1, _Compiled([1]), False, torch.float32, False, True),  # ... and guided
    (True, 1, [1], False, torch.float32, False, False),  # guidance without a compiled form: torch
    (True, 1, _Compiled([1]), False, torch.float32, True, False),  # per-step diagnostics: torch
    (True, 1, None, True, torch.float32, False, False),  # autograd: torch
    (True, 1, None, False, torch.float64, False, False),  # float64: torch
    (False, 8, None, False, torch.float32, False, True),  # training's few rows
    (False, 9, None, False, torch.float32, False, False),  # and its larger batches
    (False, 1, _Compiled([1]), False, torch.float32, False, False),  # guided without row-exact bind: autograd
])
def test_runs_compiled_is_the_one_rule(row_exact, batch, guidance, grad, dtype, diagnostics, want):
    from colson.nets.schedule import runs_compiled

    with torch.set_grad_enabled(grad):
        assert runs_compiled(_Bound(row_exact), batch, dtype, guidance, diagnostics) is want
    assert runs_compiled(lambda x, j: x, 1, torch.float32) is False  # a plain eps function: torch
