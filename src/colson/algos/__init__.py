"""Learners: QSM / QSM-A (the COLSON method) and the baselines that share its loop."""

ALGOS = ("qsm", "qsm-a", "dipo")
"""Names accepted by `colson train --algo` and TrainConfig.algo."""
