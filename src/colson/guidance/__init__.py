"""Inference-time guidance of a trained diffusion policy (the paper's Algorithms 2 and 3).

`costs` holds the cost functions and `build_guidance`, `rollout` the guided rollout policy. Neither is imported
here, so that reading GUIDANCE_NAMES (config validation, the CLI) does not load torch.
"""

GUIDANCE_NAMES = ("wall", "companion")

GUIDED_SAMPLERS = ("compiled", "torch")
"""How guided chains run: `kernel.guided_chain` (the default: rows independent of their batch, bit for bit) or
the torch sampler with autograd (`colson.nets.schedule.sample`, the oracle; per-step diagnostics)."""


def check_samples(samples) -> int:
    """Validate the chain count of a best-of-N guided policy (`rollout.GuidedDiffusionRobot`'s samples)."""
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"guidance_samples must be an integer >= 1; got {samples!r}")
    return samples
