"""Inference-time guidance of a trained diffusion policy (the paper's Algorithms 2 and 3)."""

GUIDANCE_NAMES = ("wall", "companion")
