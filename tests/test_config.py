from pathlib import Path

import pytest

from colson.algos import ALGOS
from colson.algos.qsm import QSMConfig
from colson.config import (ConfigError, TrainConfig, from_yaml, load_train_config, preset, replace, to_yaml,
                           with_overrides)
from colson.nets.critic import CriticConfig
from colson.nets.denoiser import DenoiserConfig
from colson.nets.gnn import GNNConfig
from colson.sim.state import ORCAParams, SimParams, SocialForceParams

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("cfg", [SimParams(), ORCAParams(), SocialForceParams(), GNNConfig(), DenoiserConfig(),
                                 CriticConfig(), QSMConfig(), TrainConfig(), preset("qsm"), preset("qsm-a"),
                                 SimParams(scenario="corridor", num_humans=3, robot_visible=False)])
def test_yaml_round_trip(cfg):
    assert from_yaml(to_yaml(cfg), type(cfg)) == cfg


def test_unknown_keys_are_rejected_with_the_allowed_ones():
    with pytest.raises(ConfigError, match=r"unknown key batchsize .*allowed keys: .*batch_size"):
        from_yaml("batchsize: 3\n", QSMConfig)
    with pytest.raises(ConfigError, match=r"unknown key qsm\.denoiser\.steps .*num_steps"):
        from_yaml("qsm:\n  denoiser:\n    steps: 5\n", TrainConfig)


def test_validation_names_allowed_values_and_types():
    with pytest.raises(ConfigError, match="algo must be one of qsm, qsm-a"):
        from_yaml("algo: sac\n", TrainConfig)
    with pytest.raises(ConfigError, match="scenario must be one of"):
        from_yaml("sim:\n  scenario: maze\n", TrainConfig)
    with pytest.raises(ConfigError, match="expected an integer"):
        from_yaml("num_envs: many\n", TrainConfig)
    with pytest.raises(ValueError, match="target_sampling_steps"):
        replace(TrainConfig(), **{"qsm.target_sampling_steps": 0})


def test_partial_yaml_takes_defaults_and_lists_become_tuples():
    cfg = from_yaml("qsm:\n  denoiser:\n    hidden: [64, 64]\n", TrainConfig)
    assert cfg.qsm.denoiser.hidden == (64, 64)
    assert cfg.sim == SimParams()


@pytest.mark.parametrize("algo", ALGOS)
def test_shipped_yaml_matches_the_preset(algo):
    assert from_yaml(CONFIGS / f"{algo}.yaml", TrainConfig) == preset(algo)
    assert load_train_config(algo) == preset(algo)


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_config_loads_and_round_trips(path):
    if path.name.startswith("grid-"):
        from colson.grid import load_grid
        assert load_grid(path).cells
        return
    cfg = from_yaml(path, TrainConfig)
    assert from_yaml(to_yaml(cfg), TrainConfig) == cfg


def test_presets_and_overrides():
    assert preset("qsm").qsm.alpha_start == preset("qsm").qsm.alpha_end == 400.0
    assert preset("qsm-a").qsm.alpha_start == 1.0
    short = with_overrides(preset("qsm-a"), seed=3, episodes=500)
    assert short.seed == 3 and short.num_episodes == 500 and short.qsm.alpha_anneal_episodes == 500
