"""Shared fixtures: the package importable from the source tree, tiny policies made on the fly, and a ROS domain of
this test run's own."""

import fcntl
import os
import sys
import tempfile
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "colson_ros2"
sys.path.insert(0, str(PACKAGE_ROOT))
# Discovery stays on this machine's loopback: the node tests are two processes on one host.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _tiny_policy(folder: Path, kinematics: str) -> Path:
    import torch

    from colson.algos.common import LearnerConfig, ObsSpec
    from colson.algos.qsm import QSM
    from colson.config import TrainConfig, replace
    from colson.nets.critic import CriticConfig
    from colson.nets.denoiser import DenoiserConfig
    from colson.nets.gnn import GNNConfig
    from colson.sim.state import SimParams
    from colson.training import save_policy

    torch.set_num_threads(1)
    cfg = replace(TrainConfig(), sim=SimParams(kinematics=kinematics),
                  learner=LearnerConfig(gnn=GNNConfig(hidden=16, embed=8),
                                        denoiser=DenoiserConfig(hidden=(32, 32), num_steps=10),
                                        critic=CriticConfig(hidden=(16,)), target_sampling_steps=3))
    path = folder / f"tiny-{kinematics}.safetensors"
    return save_policy(path, QSM(cfg.learner, cfg.params, ObsSpec(), seed=3), cfg, {"episodes": 0})


@pytest.fixture(scope="session")
def tiny_policy(tmp_path_factory) -> Path:
    """A randomly initialised, small holonomic diffusion policy checkpoint (its actions are arbitrary but bounded)."""
    return _tiny_policy(tmp_path_factory.mktemp("policy"), "holonomic")


@pytest.fixture(scope="session")
def tiny_unicycle_policy(tmp_path_factory) -> Path:
    """The same, trained (nominally) with unicycle kinematics: none is shipped, and the node must still drive one."""
    return _tiny_policy(tmp_path_factory.mktemp("policy"), "unicycle")


@pytest.fixture(scope="session")
def ros_domain_id():
    """A ROS_DOMAIN_ID that no other run of these tests on this machine holds (an exclusive lock on a file per
    id, released when the run ends), so that parallel runs' nodes never discover each other."""
    start = os.getpid() % 100
    for k in range(100):
        domain = 1 + (start + k) % 100  # 1..100: valid for the default DDS port mapping
        lock = open(Path(tempfile.gettempdir()) / f"colson_ros2_domain_{domain}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        try:
            yield domain
        finally:
            lock.close()
        return
    pytest.skip("every ROS domain id 1..100 is held by another run of these tests")
