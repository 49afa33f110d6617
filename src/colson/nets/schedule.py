"""Noise schedule, forward noising and the reverse (ancestral) sampler with a guidance hook.

The chain is the discrete DDPM of Ho et al. (2020) with the variance-preserving (VP) beta schedule of
Song et al. (2021), the default of the official QSM code (`jaxrl5/networks/diffusion.py`):

    beta_k = 1 - exp(-b_min / T - (b_max - b_min) (2k - 1) / (2 T^2)),   k = 1..T,  b_min = 0.1, b_max = 10.

It discretises the same continuous SDE for every T, so alpha_bar_T = exp(-(b_min + b_max) / 2) = 6.4e-3 whatever
T is (T-invariant), and a chain respaced to fewer steps stays close to the full one.

Index convention: arrays are 0-indexed, entry k (0..T-1) is the paper's step tau = k + 1. The network sees k.

Reverse step (paper Algorithm 2, one iteration), with eps = eps_theta(x_k, k, c):

    (S1) x0_hat = (x_k - sqrt(1 - abar_k) eps) / sqrt(abar_k)
    (S2) x0_hat <- clip(x0_hat, -1, 1) - sigma^g_k g,  g = sum_j w_j grad_{x_k} J_j(x0_hat)   (guidance, optional;
         rows with g = 0 keep x0_hat as it is)
    (S3) mu_k = beta_k sqrt(abar_{k-1}) / (1 - abar_k) x0_hat + sqrt(alpha_k) (1 - abar_{k-1}) / (1 - abar_k) x_k
    (S4) x_{k-1} = clip(mu_k + sigma_k z, -1, 1),   sigma_k^2 = beta_k (1 - abar_{k-1}) / (1 - abar_k)

sigma^g_k is sigma_k except at the last step, where sigma_1 = 0 exactly (abar_0 = 1) and sigma^g_1 = sigma_2: the
clipped posterior variance of the DDPM reference code (Ho et al.'s `posterior_log_variance_clipped`, which the
classifier-guided sampler of Dhariwal and Nichol (2021) also scales its gradient by). With sigma_1 = 0 the last
step would be unguided, and under QSM that step alone moves the action by up to ~16 |grad_a Q| toward the
critic's maximum (sqrt(beta_1) alpha = 0.04 * 400): it undid every earlier correction (docs/DESIGN.md,
"Guidance"). The injected noise keeps sigma_1 = 0.

Without guidance, (S1)+(S3) equal the familiar (x_k - beta_k / sqrt(1 - abar_k) eps) / sqrt(alpha_k); the fast
path folds them into two precomputed coefficients. Unguided, x0_hat itself is never clipped: with QSM eps_theta
is trained onto -alpha grad_a Q rather than onto injected noise, so x0_hat is not a data estimate; only the iterate
x is clipped to the action box, as in the QSM sampler. Where guidance moves a row, (S2) shifts the box-clipped
x0_hat instead (the DDPM reference code's `clip_denoised`, with the guidance added to the mean after it, as in
Dhariwal and Nichol's `condition_mean`): a QSM x0_hat lies far outside the box while the robot dashes, and a
shift of the raw x0_hat that does not bring it back inside is erased by the clip of (S4). The cost still sees
the raw x0_hat, so its gradient is that of the action the unguided step would take (docs/DESIGN.md, "Guidance").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

GuidanceTerm = tuple[Callable[[torch.Tensor, int], torch.Tensor], float]
"""(cost_fn, weight): cost_fn(x0_hat (B, A), k) -> (B,) cost J to be lowered."""


def vp_betas(num_steps: int, beta_min: float = 0.1, beta_max: float = 10.0) -> torch.Tensor:
    """VP betas for k = 1..T, returned 0-indexed as a (T,) float64 tensor."""
    k = torch.arange(1, num_steps + 1, dtype=torch.float64)
    t = num_steps
    return 1.0 - torch.exp(-beta_min / t - 0.5 * (beta_max - beta_min) * (2 * k - 1) / t**2)


@dataclass
class Schedule:
    """Precomputed per-step coefficients (float32, 0-indexed) of a possibly respaced chain.

    `timesteps[j]` is the network's step index for chain position j (identity for the full chain); all other
    arrays hold the coefficients of chain position j, computed from the cumulative products so that a respaced
    chain uses beta'_j = 1 - abar_{tau_j} / abar_{tau_{j-1}}.
    """

    timesteps: torch.Tensor
    """(K,) int64 network step indices, increasing."""
    betas: torch.Tensor
    alphas_bar: torch.Tensor
    alphas_bar_prev: torch.Tensor
    sigmas: torch.Tensor
    """(K,) posterior standard deviations (zero at the last step)."""
    guidance_sigmas: torch.Tensor
    """(K,) the guidance scale sigma^g of (S2): `sigmas` with the last step's zero replaced by the next one's."""
    coef_x0: torch.Tensor
    """(K,) weight of x0_hat in the posterior mean (S3)."""
    coef_xk: torch.Tensor
    """(K,) weight of x_k in the posterior mean (S3)."""
    fast_x: torch.Tensor
    """(K,) mu = fast_x * x_k + fast_eps * eps, (S1)+(S3) folded."""
    fast_eps: torch.Tensor

    @property
    def num_steps(self) -> int:
        return int(self.timesteps.shape[0])

    @classmethod
    def from_alphas_bar(cls, alphas_bar: torch.Tensor, timesteps: torch.Tensor) -> "Schedule":
        abar = alphas_bar.to(torch.float64)
        abar_prev = torch.cat([torch.ones(1, dtype=torch.float64), abar[:-1]])
        betas = 1.0 - abar / abar_prev
        alphas = 1.0 - betas
        post_var = betas * (1.0 - abar_prev) / (1.0 - abar)
        coef_x0 = betas * abar_prev.sqrt() / (1.0 - abar)
        coef_xk = alphas.sqrt() * (1.0 - abar_prev) / (1.0 - abar)
        fast_x = coef_x0 / abar.sqrt() + coef_xk
        fast_eps = -coef_x0 * (1.0 - abar).sqrt() / abar.sqrt()
        sigmas = post_var.clamp_min(0).sqrt()
        guidance_sigmas = torch.cat([sigmas[1:2], sigmas[1:]]) if len(sigmas) > 1 else sigmas
        f32 = lambda v: v.to(torch.float32)  # noqa: E731
        return cls(timesteps=timesteps.to(torch.int64), betas=f32(betas), alphas_bar=f32(abar),
                   alphas_bar_prev=f32(abar_prev), sigmas=f32(sigmas), guidance_sigmas=f32(guidance_sigmas),
                   coef_x0=f32(coef_x0), coef_xk=f32(coef_xk), fast_x=f32(fast_x), fast_eps=f32(fast_eps))

    @classmethod
    def vp(cls, num_steps: int, beta_min: float = 0.1, beta_max: float = 10.0) -> "Schedule":
        betas = vp_betas(num_steps, beta_min, beta_max)
        return cls.from_alphas_bar(torch.cumprod(1.0 - betas, 0), torch.arange(num_steps))

    def respace(self, num_steps: int) -> "Schedule":
        """A chain over `num_steps` evenly spaced steps of this one (always keeping the first and the last).

        Used only for the bootstrap action of the critic target (QSMConfig.target_sampling_steps).
        """
        full = self.num_steps
        if not 1 <= num_steps <= full:
            raise ValueError(f"respaced steps must be in 1..{full}; got {num_steps}")
        if num_steps == full:
            return self
        idx = torch.linspace(0, full - 1, num_steps).round().to(torch.int64).unique()  # (K',)
        return Schedule.from_alphas_bar(self.alphas_bar.to(torch.float64)[idx], self.timesteps[idx])


def q_sample(x0: torch.Tensor, k: torch.Tensor, noise: torch.Tensor, schedule: Schedule) -> torch.Tensor:
    """Forward noising x_k = sqrt(abar_k) x0 + sqrt(1 - abar_k) noise.

    Args:
        x0: (B, A) clean actions.
        k: (B,) int64 chain positions (0-indexed).
        noise: (B, A) standard normal draws.
        schedule: the full (not respaced) schedule.

    Returns:
        (B, A) noised actions.
    """
    abar = schedule.alphas_bar.to(x0.device)[k].unsqueeze(-1)  # (B, 1)
    return abar.sqrt() * x0 + (1.0 - abar).sqrt() * noise


EpsFn = Callable[[torch.Tensor, int], torch.Tensor]
"""eps_fn(x_k (B, A), j) -> (B, A), j the chain position (the caller maps it to the network step)."""


def runs_compiled(eps_fn, batch: int, dtype: torch.dtype, guidance=None, diagnostics: bool = False) -> bool:
    """Whether a chain runs in a compiled kernel (numba) or on torch ops: the one rule, which `sample` applies.

    Compiled: every chain of a row-exact bind (`NoiseNet.bind(cond_rows=)`, evaluation's path), guided or not,
    so that each row's actions are its own bits in any batch; and, of other binds, unguided chains of at most
    `eps_fn.compiled_max_batch` rows (training's acting), where torch's per-op dispatch costs more than the
    arithmetic. Torch: chains under autograd or not in float32, chains asked for per-step diagnostics, guided
    chains of other binds (autograd through the network: the compiled guided chain's oracle), and guidance
    without a compiled form (`guidance.compiled_chain`, which `colson.guidance.costs.build_guidance` gives).

    Args:
        eps_fn: the bound noise network (`colson.nets.denoiser.BoundNoiseNet`; other eps functions: torch).
        batch: B, the chain's rows.
        dtype: the chain's dtype.
        guidance: the guidance terms, if any.
        diagnostics: x0_hats or per-step callbacks are asked for.
    """
    if getattr(eps_fn, "compiled_chain", None) is None or dtype != torch.float32 or diagnostics \
            or torch.is_grad_enabled():
        return False
    row_exact = getattr(eps_fn, "row_exact", False)
    if guidance:
        return row_exact and hasattr(guidance, "compiled_chain")
    return row_exact or batch <= eps_fn.compiled_max_batch


def sample(eps_fn: EpsFn, schedule: Schedule, shape: tuple[int, int], *, noise: torch.Tensor | None = None,
           generator: torch.Generator | None = None, guidance: Sequence[GuidanceTerm] | None = None,
           noise_scale: float = 1.0, return_x0_hats: bool = False, dtype: torch.dtype = torch.float32,
           on_guided_step: Callable[[int, torch.Tensor, torch.Tensor, torch.Tensor], None] | None = None):
    """Run the reverse chain from x_K ~ N(0, I) down to x_0.

    Args:
        eps_fn: the noise network with its condition already bound (see `NoiseNet.bind`).
        schedule: full or respaced schedule.
        shape: (B, A).
        noise: optional (K + 1, B, A) standard normal draws: index 0 is x_K, index j + 1 the noise of chain
            position K - 1 - j in execution order. Injecting it makes sampling deterministic.
        generator: used for the draws when `noise` is None.
        guidance: optional (cost_fn, weight) terms applied as step (S2); with a `compiled_chain(eps_fn,
            schedule, shape, noise=, noise_scale=, dtype=)` method, which runs the guided chain compiled, where
            `runs_compiled` picks it.
        noise_scale: multiplies the per-step noise (1 = DDPM ancestral sampling, 0 = posterior-mean chain).
        return_x0_hats: also return each step's x0_hat (before guidance), in execution order.
        on_guided_step: called at every guided step as f(j, x_k, x0_hat before (S2), grad_{x_k} sum w J), for
            diagnostics (scripts/guidance_trace.py).

    Returns:
        (B, A) actions in [-1, 1], and with `return_x0_hats` a (K, B, A) tensor as well.
    """
    num = schedule.num_steps
    if noise is None:
        noise = torch.randn((num + 1, *shape), generator=generator, dtype=dtype)
    elif noise.shape != (num + 1, *shape):
        raise ValueError(f"noise must have shape {(num + 1, *shape)}; got {tuple(noise.shape)}")
    # Per-step noise is scaled once up front: (K, B, A), row j for execution step j.
    steps = torch.arange(num - 1, -1, -1)
    scaled = noise[1:] * (schedule.sigmas[steps] * noise_scale).view(num, 1, 1).to(noise.dtype)  # (K, B, A)
    x = noise[0].clone()
    x0_hats = [] if return_x0_hats else None
    compiled = runs_compiled(eps_fn, shape[0], x.dtype, guidance, return_x0_hats or on_guided_step is not None)
    if guidance and compiled:
        return guidance.compiled_chain(eps_fn, schedule, shape, noise=noise, noise_scale=noise_scale, dtype=dtype)
    if not guidance and not return_x0_hats:
        # Fast path, (S1)+(S3)+(S4) folded: x <- clip(fast_x x + fast_eps eps + sigma z). Coefficients as Python
        # floats and the noise as a list of rows: per-step tensor indexing costs as much as a small matmul here.
        fused = getattr(eps_fn, "fused_step", None)
        if fused is not None:  # the network folds the update into its output layer (see BoundNoiseNet)
            scaled = scaled + eps_fn.offsets[steps]
            if compiled:
                return eps_fn.compiled_chain(x, scaled, steps)  # the whole chain in one compiled call
            for z, j in zip(scaled.unbind(0), steps.tolist()):
                x = fused(x, j, z)
            return x
        fast_x, fast_eps = schedule.fast_x.tolist(), schedule.fast_eps.tolist()
        for z, j in zip(scaled.unbind(0), steps.tolist()):
            eps = eps_fn(x, j)
            x = torch.add(z, x, alpha=fast_x[j]).add_(eps, alpha=fast_eps[j]).clamp_(-1.0, 1.0)
        return x
    for row, j in enumerate(steps.tolist()):
        abar = float(schedule.alphas_bar[j])
        if guidance:
            with torch.inference_mode(False), torch.enable_grad():
                xk = x.detach().clone().requires_grad_(True)
                x0_hat = (xk - math.sqrt(1.0 - abar) * eps_fn(xk, j)) / math.sqrt(abar)  # (S1)
                if x0_hats is not None:
                    x0_hats.append(x0_hat.detach().clone())
                total = x0_hat.new_zeros(x0_hat.shape[0])
                for cost_fn, weight in guidance:
                    total = total + weight * cost_fn(x0_hat, j)
                (grad,) = torch.autograd.grad(total.sum(), xk)
                if on_guided_step is not None:
                    on_guided_step(j, xk.detach(), x0_hat.detach(), grad)
                x0_hat = x0_hat.detach()
                moved = (grad != 0).any(dim=1, keepdim=True)  # (B, 1): rows this step's guidance acts on
                x0_hat = torch.where(moved, x0_hat.clamp(-1.0, 1.0), x0_hat)
                x0_hat = x0_hat - float(schedule.guidance_sigmas[j]) * grad  # (S2)
            xk = xk.detach()
        else:
            xk = x
            x0_hat = (xk - math.sqrt(1.0 - abar) * eps_fn(xk, j)) / math.sqrt(abar)  # (S1)
            x0_hats.append(x0_hat.clone())
        mu = float(schedule.coef_x0[j]) * x0_hat + float(schedule.coef_xk[j]) * xk  # (S3)
        x = (mu + scaled[row]).clamp_(-1.0, 1.0)  # (S4)
    if return_x0_hats:
        return x, torch.stack(x0_hats)  # (K, B, A)
    return x


def row_noise(rngs: Sequence[np.random.Generator], num_steps: int, action_dim: int = 2,
              samples: int = 1) -> torch.Tensor:
    """The chain's noise, each row's from its own generator, so a row's actions do not depend on its batch.

    Args:
        rngs: one generator per row.
        num_steps: K, the chain length.
        action_dim: A.
        samples: chains per row (a best-of-N policy); 1 draws exactly what a one-chain row always drew.

    Returns:
        (K + 1, B samples, A) float32 standard normal draws, the layout `colson.nets.schedule.sample` takes,
        row b samples + j being row b's j-th chain.
    """
    if len(rngs) == 0:
        return torch.zeros((num_steps + 1, 0, action_dim), dtype=torch.float32)
    draws = np.stack([rng.standard_normal((num_steps + 1, samples, action_dim)) for rng in rngs], axis=1)
    return torch.from_numpy(draws.reshape(num_steps + 1, len(rngs) * samples, action_dim).astype(np.float32))
