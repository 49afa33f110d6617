"""Learners: QSM / QSM-A (the COLSON method) and the baselines that share its loop."""

ALGOS = ("qsm", "qsm-a", "dipo", "awac", "awr", "bc", "qvpo", "qvwr", "cawr")
"""Names accepted by `colson train --algo` and TrainConfig.algo."""

GAUSSIAN_ALGOS = ("awac", "awr", "bc", "qvwr", "cawr")
"""Learners whose policy is a Gaussian (`colson.nets.gaussian`), not a diffusion chain: no guidance."""
