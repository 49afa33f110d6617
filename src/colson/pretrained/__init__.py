"""The policies shipped in the package: their weights lie beside this file. Torch-free, so that a grid spec or
a CLI option can be checked against the shipped names without loading a network.

Each sidecar (NAME.json) may carry "guidance_weights", {term: weight}: the weight a guidance term given without
one takes for that policy (`colson.api.guidance_weights`), tuned on the val split (docs/RESULTS.md, Tables III-IV).
qsm-a carries wall 300 and companion 60, qsm-a-crowd wall 300 and companion 40; qsm and qsm-a-unicycle carry
none, so a bare term with them asks for NAME:WEIGHT.
"""

from pathlib import Path

PRETRAINED_DIR = Path(__file__).resolve().parent
SHIPPED = {"qsm-a": "qsm-a.safetensors", "qsm-a-crowd": "qsm-a-crowd.safetensors", "qsm": "qsm.safetensors",
           "qsm-a-unicycle": "qsm-a-unicycle.safetensors"}
"""Shipped name -> weights file in PRETRAINED_DIR (with its .json sidecar). qsm-a is the paper's protocol (trained
among 5 visible ORCA pedestrians); qsm-a-crowd, the default for deployment, is the same learner trained among 5-20
pedestrians of both models, visible and invisible (configs/qsm-a-crowd.yaml, experiments/crowd.yaml), beyond the
paper; qsm-a-unicycle is QSM-A trained with CrowdNav's unicycle (differential-drive) kinematics
(configs/qsm-a-unicycle-cpu.yaml, seed 0), beyond the paper."""
