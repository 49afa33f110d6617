"""Shared fixtures: the package importable from the source tree, and a tiny policy made on the fly."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "colson_ros2"))


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory) -> Path:
    """A randomly initialised, small diffusion policy checkpoint (its actions are arbitrary but bounded)."""
    import torch

    from colson.algos.common import ObsSpec
    from colson.algos.qsm import QSM, QSMConfig
    from colson.config import TrainConfig, replace
    from colson.nets.critic import CriticConfig
    from colson.nets.denoiser import DenoiserConfig
    from colson.nets.gnn import GNNConfig
    from colson.training import save_policy

    torch.set_num_threads(1)
    cfg = replace(TrainConfig(), qsm=QSMConfig(gnn=GNNConfig(hidden=16, embed=8),
                                               denoiser=DenoiserConfig(hidden=(32, 32), num_steps=10),
                                               critic=CriticConfig(hidden=(16,)), target_sampling_steps=3))
    path = tmp_path_factory.mktemp("policy") / "tiny.safetensors"
    return save_policy(path, QSM(cfg.qsm, ObsSpec(), seed=3), cfg, {"episodes": 0})
