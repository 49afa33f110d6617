"""Learners: QSM / QSM-A (the COLSON method) and the baselines that share its loop.

`REGISTRY` is the one list of them. Training, checkpoint loading, the policies, the CLI's choices and the tests
iterate it; importing it loads no torch (each entry names its module, imported on first use). Adding a learner:
its algorithm file (a `LearnerBase` subclass and its frozen config dataclass), one line here, configs/<name>.yaml
(`colson.config.preset(name)` dumped) and one entry in tests/algos/test_learners.py (docs/DESIGN.md, "Extending
colson").
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

FAMILIES = ("diffusion", "best-of-n", "gaussian")
"""How a trained policy acts: one diffusion chain (guidance applies), the best of several chains by its critics,
or a Gaussian's mean."""


@dataclass(frozen=True)
class LearnerSpec:
    """One learner: where its code is, its own config class, the family of its policy, its preset."""

    module: str
    """Module of the algorithm file, e.g. colson.algos.qsm."""
    learner: str
    """`LearnerBase` subclass in it, built as cls(learner_cfg, params, obs_spec, seed=, device=)."""
    config: str
    """Frozen dataclass of the learner's own hyperparameters (`TrainConfig.params`)."""
    family: str
    """One of FAMILIES."""
    critic: bool = True
    """False for a learner without a value function (BC): no critic warm start, no critic loss."""
    preset: dict = field(default_factory=dict)
    """Dotted TrainConfig fields where the shipped preset differs from the defaults (see colson.config.preset)."""

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"family must be one of {', '.join(FAMILIES)}; got {self.family!r}")

    def load(self, attr: str):
        return getattr(importlib.import_module(self.module), attr)

    @property
    def learner_class(self):
        return self.load(self.learner)

    @property
    def config_class(self):
        return self.load(self.config)


def _spec(name: str, learner: str, family: str, critic: bool = True, **preset) -> LearnerSpec:
    return LearnerSpec(f"colson.algos.{name}", learner, f"{learner}Config", family, critic, preset)


REGISTRY: dict[str, LearnerSpec] = {
    "qsm": _spec("qsm", "QSM", "diffusion", **{"params.alpha_start": 400.0}),  # fixed alpha = alpha_end
    "qsm-a": _spec("qsm", "QSM", "diffusion"),
    "dipo": _spec("dipo", "DIPO", "diffusion"),
    "awac": _spec("awac", "AWAC", "gaussian"),
    # AWR: 4 updates (1 V and 5 policy steps each) per ~45-step episode, near its code's 200 V and 1000 policy
    # steps per 2048 samples.
    "awr": _spec("awr", "AWR", "gaussian", updates_per_episode=4.0),
    # BC learns from the pre-fill only, so its online episodes only pace updates and validations: 30,000
    # minibatches of 128 are about 50 passes over the 2000 demonstration episodes (CrowdNav's 50 IL epochs).
    "bc": _spec("bc", "BC", "gaussian", critic=False, num_episodes=5000, updates_per_episode=6.0,
                val_every_episodes=500),
    "qvpo": _spec("qvpo", "QVPO", "best-of-n"),
    "qvwr": _spec("qvwr", "QVWR", "gaussian"),
    "cawr": _spec("cawr", "CAWR", "gaussian"),
}
"""Name (`colson train --algo`, TrainConfig.algo) -> LearnerSpec. qsm and qsm-a are one learner: the alpha fields
decide, the name is a label."""

ALGOS = tuple(REGISTRY)
"""The registered names, in the order of the tables."""


def learner_spec(algo: str) -> LearnerSpec:
    """The registry entry of `algo`, or a ValueError naming the allowed ones."""
    try:
        return REGISTRY[algo]
    except (KeyError, TypeError):
        raise ValueError(f"algo must be one of {', '.join(ALGOS)}; got {algo!r}") from None
