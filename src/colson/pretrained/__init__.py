"""The policies shipped in the package: their weights lie beside this file. Torch-free, so that a grid spec or
a CLI option can be checked against the shipped names without loading a network."""

from pathlib import Path

PRETRAINED_DIR = Path(__file__).resolve().parent
SHIPPED = {"qsm-a": "qsm-a.safetensors", "qsm": "qsm.safetensors"}
"""Shipped name -> weights file in PRETRAINED_DIR (with its .json sidecar)."""
