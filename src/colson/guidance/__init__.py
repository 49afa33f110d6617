"""Inference-time guidance of a trained diffusion policy (the paper's Algorithms 2 and 3).

`COSTS` is the registry of guidance costs, name -> `costs.Cost`: the observation input each one reads, the
scenarios that have it, its torch cost and its compiled gradient; everything else (`parse_guidance`, the CLI, the
grid, `costs.build_guidance`, the compiled guided chain in `kernel`, the tests) reads the registry, so a cost is
added there alone (docs/DESIGN.md, "Extending colson"). `parse_guidance` turns guidance terms into `Term`s, once,
for the API, the grid and the ROS 2 node; `rollout` holds the guided rollout policy.

COSTS and GUIDANCE_NAMES load `costs`, and with it torch, on first use: GUIDED_SAMPLERS, `check_samples` and
parsing no terms (an unguided evaluation's config) do not.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import NamedTuple

GUIDED_SAMPLERS = ("compiled", "torch")
"""How guided chains run: `kernel.guided_chain` (the default: rows independent of their batch, bit for bit) or
the torch sampler with autograd (`colson.nets.schedule.sample`, the oracle; per-step diagnostics)."""


class Term(NamedTuple):
    """One guidance term, w J_name: what `parse_guidance` returns. Code that is handed Terms takes them as
    checked (`costs.build_guidance` at every step, `rollout.GuidedDiffusionRobot`)."""

    name: str
    """A key of COSTS."""
    weight: float | None
    """w >= 0 (0: off); None only from `parse_guidance(weights=None)`, for the policy's tuned weight."""


def parse_guidance(terms: Iterable, weights: Mapping[str, float] | None = None, *, policy: str | None = None,
                   field: str = "guidance") -> tuple[Term, ...]:
    """Parse and check guidance terms: 'NAME[:WEIGHT]' text ('wall:300', 'wall') or (name, weight) pairs.

    A term without a weight ('wall', or a pair with weight None) takes weights[NAME], the policy's tuned weight
    (a checkpoint sidecar's `guidance_weights`, which `colson.api.guidance_weights` reads: the shipped QSM-A
    carries wall 300, companion 60); with weights=None it keeps weight None, a check of the terms' form only.

    Args:
        terms: the terms, in order; names may repeat (their costs add).
        weights: the policy's tuned weights, or None.
        policy: the policy named in the error for a term it has no tuned weight for.
        field: what the terms are called in errors: "--guidance" on the command line, "grid key 'guidance'".

    Returns:
        the `Term`s, weights as floats.

    Raises:
        ValueError: naming `field` and what is allowed: an unknown name, a weight that is not a finite number
            >= 0, a term that is neither text nor a pair, or (with weights) a term without a weight that the
            policy has no tuned weight for.
    """
    if isinstance(terms, (str, bytes)):
        raise ValueError(f"{field} must be a sequence of NAME[:WEIGHT] terms, not one string; got {terms!r}")
    out = []
    for term in terms:
        if isinstance(term, str):
            name, colon, text = term.partition(":")
            weight = text if colon else None  # 'wall:' (nothing after the colon) is an error, not a default
        elif isinstance(term, tuple) and len(term) == 2 and isinstance(term[0], str):
            name, weight = term
        else:
            raise ValueError(f"{field}: each term must be NAME[:WEIGHT] text or a (name, weight) pair; got "
                             f"{term!r}")
        costs = _costs()
        if name not in costs:
            raise ValueError(f"{field}: unknown term {name!r}; allowed: {', '.join(costs)} (as NAME or "
                             f"NAME:WEIGHT)")
        if weight is None:
            if weights is None:
                out.append(Term(name, None))
                continue
            if name not in weights:
                whose = f"policy {policy!r}" if policy else "the policy"
                raise ValueError(f"{field} {term!r} has no weight and {whose} carries no tuned {name} weight (its "
                                 f"sidecar's guidance_weights); give the weight as {name}:WEIGHT")
            weight = weights[name]
        out.append(Term(name, _weight(weight, name, field)))
    return tuple(out)


def _weight(weight, name: str, field: str) -> float:
    try:
        if isinstance(weight, bool):
            raise TypeError
        w = float(weight)
    except (TypeError, ValueError):
        raise ValueError(f"{field} weight must be a number; got {weight!r} for {name!r} (as in {name}:1.5)") \
            from None
    if not (math.isfinite(w) and w >= 0):
        raise ValueError(f"{field} weight must be a finite number >= 0; got {weight!r} for {name!r}")
    return w


def check_samples(samples) -> int:
    """Validate the chain count of a best-of-N guided policy (`rollout.GuidedDiffusionRobot`'s samples)."""
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise ValueError(f"guidance_samples must be an integer >= 1; got {samples!r}")
    return samples


def _costs():
    from colson.guidance.costs import COSTS  # torch: loaded when first read, not when this package is imported

    return COSTS


def __getattr__(name: str):
    if name == "COSTS":
        return _costs()
    if name == "GUIDANCE_NAMES":
        return tuple(_costs())
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
