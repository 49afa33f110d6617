"""Noise network eps_theta(x_k, k, c) of the diffusion actor.

An MLP with Mish activations over [x_k, e(k), c], where e(k) is a sinusoidal embedding of the denoising step
passed through a small Mish MLP (the DIPO/QVPO layout; QSM's raw-integer Fourier input is badly scaled at
T = 100; see docs/DESIGN.md, Learning) and c is the actor encoder's output.

Speed: the first layer is split as W [x; e; c] + b = W_x x + (W_e e(k) + b) + W_c c. The time part is a (T, H)
table, the condition part is computed once per action, so one denoising step costs one (B, A) x (A, H) product
plus the hidden layers. `bind` returns that cached closure for the sampler.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from colson.nets import mish_mlp
from colson.nets.chain_kernel import CHAIN_KERNEL_MAX_BATCH, run_chain
from colson.nets.gnn import CrowdGNN, GNNConfig
from colson.nets.schedule import GuidanceTerm, Schedule, sample


@dataclass(frozen=True)
class DenoiserConfig:
    """Noise-network shape and diffusion chain."""

    hidden: tuple[int, ...] = (128, 128)
    """Hidden widths of the Mish MLP. The papers give none; 2x128 is the widest that meets the sampling targets
    (< 5 ms per action for one robot, >= 3,000 actions/s for 256 envs, full 100-step chain) on the 2-core CPU,
    where 2x256 reaches about 1,900 actions/s and 3x256 about 1,000 (benchmarks/train_throughput.py)."""
    time_embed_dim: int = 32
    """Width of the sinusoidal step embedding and of its MLP output."""
    num_steps: int = 100
    """Denoising steps T (paper: 100)."""
    beta_min: float = 0.1
    """VP schedule b_min."""
    beta_max: float = 10.0
    """VP schedule b_max; alpha_bar_T = exp(-(b_min + b_max) / 2)."""

    def __post_init__(self) -> None:
        if not self.hidden or any((not isinstance(h, int)) or h < 1 for h in self.hidden):
            raise ValueError(f"hidden must be a non-empty list of positive integers; got {self.hidden!r}")
        if not (isinstance(self.time_embed_dim, int) and self.time_embed_dim >= 2 and self.time_embed_dim % 2 == 0):
            raise ValueError(f"time_embed_dim must be an even integer >= 2; got {self.time_embed_dim!r}")
        if not (isinstance(self.num_steps, int) and self.num_steps >= 1):
            raise ValueError(f"num_steps must be an integer >= 1; got {self.num_steps!r}")
        if not (0 < self.beta_min < self.beta_max):
            raise ValueError(f"need 0 < beta_min < beta_max; got {self.beta_min}, {self.beta_max}")


_MISH_FORMULA_MIN_NUMEL = 8192


def mish(x: torch.Tensor) -> torch.Tensor:
    """Mish x tanh(softplus(x)), computed as x p / (p + 2) with p = e^x (e^x + 2) on large tensors.

    Same function (to float32 rounding); on this CPU build F.mish is not vectorised and costs about 4x more than
    the closed form above 8k elements, while below that F.mish's single kernel wins (measured, see
    benchmarks/train_throughput.py). Written with half of p to save one multiply.
    """
    if x.numel() < _MISH_FORMULA_MIN_NUMEL:
        return F.mish(x)
    # Clamped on both sides: mish(x) = x to float32 precision above 20, and below -20 |mish(x)| < 1e-7 anyway;
    # the lower bound keeps exp clear of denormal results, which CPUs handle on a slow path.
    n = torch.exp(x.clamp(-20.0, 20.0))
    half_p = torch.addcmul(n, n, n, value=0.5)  # (e^2x + 2 e^x) / 2
    return x * half_p / (half_p + 1.0)


class Mish(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return mish(x)


def sinusoidal_embedding(k: torch.Tensor, dim: int) -> torch.Tensor:
    """(K,) step indices -> (K, dim) [sin, cos] features with geometric frequencies 1 .. 1e-4."""
    half = dim // 2
    freqs = torch.exp(-math.log(1e4) * torch.arange(half, dtype=torch.float32) / max(half - 1, 1))  # (half,)
    arg = k.to(torch.float32).unsqueeze(-1) * freqs  # (K, half)
    return torch.cat([arg.sin(), arg.cos()], dim=-1)  # (K, dim)


class NoiseNet(nn.Module):
    """eps_theta(x_k, k, c) -> (B, A)."""

    def __init__(self, cfg: DenoiserConfig, cond_dim: int, action_dim: int = 2):
        super().__init__()
        self.cfg = cfg
        self.action_dim = action_dim
        e = cfg.time_embed_dim
        self.time_mlp = nn.Sequential(nn.Linear(e, 2 * e), Mish(), nn.Linear(2 * e, e))
        h0 = cfg.hidden[0]
        # First layer split by input block (see the module docstring); x gets no bias, the time block carries it.
        self.in_x = nn.Linear(action_dim, h0, bias=False)
        self.in_t = nn.Linear(e, h0)
        self.in_c = nn.Linear(cond_dim, h0, bias=False)
        layers = []
        for a, b in zip(cfg.hidden[:-1], cfg.hidden[1:]):
            layers.append(nn.Linear(a, b))
        self.hidden = nn.ModuleList(layers)
        self.out = nn.Linear(cfg.hidden[-1], action_dim)
        # The trunk's activation as a module, so that the compiled MLP can check it (`mish_mlp.check_noise_net`).
        self.act = Mish()
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Xavier-uniform on every layer (as the QSM code), zero biases; a small output layer starts eps near 0.
        for m in self.modules():
            if isinstance(m, nn.Linear):
                nn.init.xavier_uniform_(m.weight)
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        self.out.weight.data.mul_(0.1)

    def time_table(self, timesteps: torch.Tensor) -> torch.Tensor:
        """(K,) step indices -> (K, H0) first-layer time contribution including the bias."""
        emb = sinusoidal_embedding(timesteps, self.cfg.time_embed_dim)
        return self.in_t(self.time_mlp(emb))  # (K, H0)

    def _trunk(self, h: torch.Tensor) -> torch.Tensor:
        h = self.act(h)
        for layer in self.hidden:
            h = self.act(layer(h))
        return self.out(h)

    def forward(self, x: torch.Tensor, k: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Training-time call.

        Args:
            x: (B, A) noised actions.
            k: (B,) int64 step indices.
            cond: (B, C) encoder output.

        Returns:
            (B, A) noise (score) prediction.
        """
        h = self.in_x(x) + self.time_table(k) + self.in_c(cond)  # (B, H0)
        return self._trunk(h)

    def cached_time_table(self, schedule: Schedule) -> torch.Tensor:
        """`time_table(schedule.timesteps)`, reused while the weights and the schedule are unchanged.

        Keyed on the parameters' in-place version counters (every optimiser step bumps them) and on the grad mode,
        so a table is never reused across a weight update or leaked into autograd.
        """
        params = (*self.time_mlp.parameters(), *self.in_t.parameters())
        key = (id(schedule), tuple(p._version for p in params), torch.is_inference_mode_enabled(),
               torch.is_grad_enabled())
        if getattr(self, "_table_key", None) != key:
            self._table = self.time_table(schedule.timesteps)  # (K, H0)
            self._table_key = key
        return self._table

    def bind(self, cond: torch.Tensor | None, schedule: Schedule,
             cond_rows: torch.Tensor | None = None) -> "BoundNoiseNet":
        """Cache the condition and time parts of the first layer for one sampling call.

        Args:
            cond: (B, C) encoder output, computed once per action.
            schedule: the chain to be run; its `timesteps` map chain positions to network steps.
            cond_rows: instead of `cond`, its first-layer part W_c c (B, H0) computed row by row
                (`colson.nets.compiled.condition_rows`); the chain then runs compiled at every batch size, so
                that each row's actions do not depend on its batch.

        Returns:
            eps_fn(x (B, A), j) -> (B, A) for `colson.nets.schedule.sample`, j the chain position.
        """
        return BoundNoiseNet(self, cond, schedule, cond_rows)


class BoundNoiseNet:
    """eps_theta with the per-action and per-step parts of the first layer precomputed.

    Besides eps (`__call__`), it offers the sampler a fused step clip(fast_x x + fast_eps eps + z, -1, 1) in
    which the output layer, the schedule coefficients and the noise share one addmm; `offsets` (K, 1, A) is
    fast_eps * output bias, which the sampler adds to its noise rows once. At B = 1 each op's dispatch cost is
    comparable to its arithmetic, so this saves about one op in eight per step (benchmarks/train_throughput.py).
    """

    def __init__(self, net: NoiseNet, cond: torch.Tensor | None, schedule: Schedule,
                 cond_rows: torch.Tensor | None = None):
        self.net = net
        table = net.cached_time_table(schedule)
        self.row_exact = cond_rows is not None  # then every chain runs compiled (schedule.runs_compiled)
        if not self.row_exact:
            cond_rows = net.in_c(cond)
        bias = table.unsqueeze(1) + cond_rows.unsqueeze(0)  # (K, B, H0)
        self.bias = bias
        self.rows = bias.unbind(0)
        self.act = net.act.forward  # the bound method: a module call per layer and step costs as much as the op
        self.w_x = net.in_x.weight.t()  # (A, H0)
        self.hidden = [(layer.bias, layer.weight.t()) for layer in net.hidden]
        self.b_out, self.w_out = net.out.bias, net.out.weight.t()
        self.fast_x, self.fast_eps = schedule.fast_x.tolist(), schedule.fast_eps.tolist()
        self.fast_x_t, self.fast_eps_t = schedule.fast_x, schedule.fast_eps
        self.offsets = (schedule.fast_eps.view(-1, 1, 1) * self.b_out.detach()).to(bias.dtype)  # (K, 1, A)

    def _features(self, x: torch.Tensor, j: int) -> torch.Tensor:
        h = self.act(torch.addmm(self.rows[j], x, self.w_x))
        for b, w in self.hidden:
            h = self.act(torch.addmm(b, h, w))
        return h

    def __call__(self, x: torch.Tensor, j: int) -> torch.Tensor:
        return torch.addmm(self.b_out, self._features(x, j), self.w_out)

    def fused_step(self, x: torch.Tensor, j: int, z: torch.Tensor) -> torch.Tensor:
        """clip(fast_x x + fast_eps eps(x) + z, -1, 1), with z already holding offsets[j]."""
        base = torch.add(z, x, alpha=self.fast_x[j])
        return torch.addmm(base, self._features(x, j), self.w_out, alpha=self.fast_eps[j]).clamp_(-1.0, 1.0)

    compiled_max_batch = CHAIN_KERNEL_MAX_BATCH
    """Unguided chains of up to this many rows run in one compiled call (`compiled_chain`) where the condition
    was not bound row by row (`colson.nets.schedule.runs_compiled`)."""

    def kernel_weights(self) -> mish_mlp.MishMLPWeights:
        """The network's trunk as the numba kernels take it, checked and packed once per parameter version."""
        return mish_mlp.pack(self.net)

    def compiled_chain(self, x: torch.Tensor, z: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """All fused steps in one numba call (`colson.nets.chain_kernel`); z (K, B, A) includes the offsets."""
        np_ = lambda t: t.detach().numpy()  # noqa: E731
        out = run_chain(np_(x), np_(self.bias), self.kernel_weights(), np_(self.fast_x_t), np_(self.fast_eps_t),
                        np_(z), np_(steps))
        return torch.from_numpy(out)


class DiffusionActor(nn.Module):
    """The policy network: an own crowd encoder, the noise network and the chain that turns them into actions."""

    def __init__(self, cfg: DenoiserConfig, gnn_cfg: GNNConfig, robot_dim: int = 5, human_dim: int = 4,
                 action_dim: int = 2):
        super().__init__()
        self.encoder = CrowdGNN(gnn_cfg, robot_dim, human_dim)
        self.eps_net = NoiseNet(cfg, self.encoder.out_dim, action_dim)
        self.schedule = Schedule.vp(cfg.num_steps, cfg.beta_min, cfg.beta_max)
        self.action_dim = action_dim

    def sample(self, robot: torch.Tensor, humans: torch.Tensor, mask: torch.Tensor, *,
               schedule: Schedule | None = None, generator: torch.Generator | None = None,
               noise: torch.Tensor | None = None, guidance: Sequence[GuidanceTerm] | None = None,
               noise_scale: float = 1.0, return_x0_hats: bool = False, on_guided_step=None, repeats: int = 1,
               sampler=sample, row_exact: bool = False):
        """Draw `repeats` actions per state (one by default); the encoder runs once per state, not once per
        denoising step or per draw.

        Args:
            robot: (B, 5); humans: (B, N, 4); mask: (B, N) bool.
            schedule: defaults to the full T-step chain (a respaced one only for critic targets).
            generator, noise, guidance, noise_scale, return_x0_hats, on_guided_step: see
                `colson.nets.schedule.sample`.
            repeats: chains per state; the output rows are state-major (row b repeats + j is state b's j-th).
            sampler: the reverse chain, `sample`'s signature. `sample` picks a compiled kernel or torch ops by
                `colson.nets.schedule.runs_compiled`; `colson.guidance.kernel.guided_chain` compiles the
                guided chain whatever the bind.
            row_exact: encode each state on its own (`colson.nets.compiled`) and run its chain compiled,
                guided or not, whatever the batch size, so that a row's actions are the same bits in any batch
                (evaluation's path); False keeps torch's batched products (training, the oracle).

        Returns:
            (B repeats, A) actions in [-1, 1] (and (K, B repeats, A) x0_hats with `return_x0_hats`).
        """
        schedule = self.schedule if schedule is None else schedule
        if row_exact:
            from colson.nets.compiled import condition_rows

            rows = torch.from_numpy(condition_rows(self, robot.numpy(), humans.numpy(), mask.numpy()))  # (B, H0)
            if repeats != 1:
                rows = rows.repeat_interleave(repeats, 0)  # (B repeats, H0)
            eps_fn = self.eps_net.bind(None, schedule, cond_rows=rows)
            batch = rows.shape[0]
        else:
            cond = self.encoder(robot, humans, mask)  # (B, E)
            if repeats != 1:
                cond = cond.repeat_interleave(repeats, 0)  # (B repeats, E)
            eps_fn = self.eps_net.bind(cond, schedule)
            batch = cond.shape[0]
        return sampler(eps_fn, schedule, (batch, self.action_dim), noise=noise, generator=generator,
                       guidance=guidance, noise_scale=noise_scale, return_x0_hats=return_x0_hats,
                       on_guided_step=on_guided_step)
