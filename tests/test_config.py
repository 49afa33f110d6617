from pathlib import Path

import pytest

from colson.algos import ALGOS, REGISTRY
from colson.algos.common import LearnerConfig
from colson.algos.qsm import QSMConfig
from colson.config import (FORMAT1_SECTIONS, ConfigError, TrainConfig, from_dict, from_yaml, load_train_config,
                           preset, replace, to_dict, to_yaml, with_overrides)
from colson.nets.critic import CriticConfig
from colson.nets.denoiser import DenoiserConfig
from colson.nets.gnn import GNNConfig
from colson.sim.state import ORCAParams, SimParams, SocialForceParams

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize("cfg", [SimParams(), ORCAParams(), SocialForceParams(), GNNConfig(), DenoiserConfig(),
                                 CriticConfig(), QSMConfig(), LearnerConfig(), TrainConfig(), preset("qsm"),
                                 preset("qsm-a"),
                                 SimParams(scenario="corridor", num_humans=3, robot_visible=False)])
def test_yaml_round_trip(cfg):
    assert from_yaml(to_yaml(cfg), type(cfg)) == cfg


def test_unknown_keys_are_rejected_with_the_allowed_ones():
    with pytest.raises(ConfigError, match=r"unknown key batchsize .*allowed keys: .*batch_size"):
        from_yaml("batchsize: 3\n", LearnerConfig)
    with pytest.raises(ConfigError, match=r"unknown key learner\.denoiser\.steps .*num_steps"):
        from_yaml("learner:\n  denoiser:\n    steps: 5\n", TrainConfig)
    with pytest.raises(ConfigError, match=r"unknown key params\.action_lr in QSMConfig; allowed keys: alpha_start"):
        from_yaml("algo: qsm-a\nparams:\n  action_lr: 0.1\n", TrainConfig)


def test_validation_names_allowed_values_and_types():
    with pytest.raises(ConfigError, match="algo must be one of qsm, qsm-a"):
        from_yaml("algo: sac\n", TrainConfig)
    with pytest.raises(ConfigError, match="scenario must be one of"):
        from_yaml("sim:\n  scenario: maze\n", TrainConfig)
    with pytest.raises(ConfigError, match="expected an integer"):
        from_yaml("num_envs: many\n", TrainConfig)
    with pytest.raises(ValueError, match="target_sampling_steps"):
        replace(TrainConfig(), **{"learner.target_sampling_steps": 0})
    with pytest.raises(ValueError, match="params must be a DIPOConfig for algo dipo; got QSMConfig"):
        replace(TrainConfig(), algo="dipo")


def test_partial_yaml_takes_defaults_and_lists_become_tuples():
    cfg = from_yaml("learner:\n  denoiser:\n    hidden: [64, 64]\n", TrainConfig)
    assert cfg.learner.denoiser.hidden == (64, 64)
    assert cfg.sim == SimParams() and cfg.params == QSMConfig()
    dipo = from_yaml("algo: dipo\nparams:\n  action_gradient_steps: 3\n", TrainConfig)
    assert dipo.params == REGISTRY["dipo"].config_class(action_gradient_steps=3)


def _format1(cfg: TrainConfig) -> dict:
    """`cfg` as a format-1 sidecar wrote it: one qsm section (shared fields, alpha, the discount) and a section
    for each baseline."""
    data = to_dict(cfg)
    qsm = {**data.pop("learner"), "gamma": cfg.sim.gamma}
    params = data.pop("params")
    for name in FORMAT1_SECTIONS:
        data[name] = params if name == cfg.algo else to_dict(REGISTRY[name].config_class())
    if cfg.algo in ("qsm", "qsm-a"):
        qsm.update(params)
    else:
        qsm.update(to_dict(QSMConfig()))
    data["qsm"] = qsm
    return data


@pytest.mark.parametrize("algo", ("qsm", "qsm-a", *FORMAT1_SECTIONS))
def test_a_format1_config_migrates_to_the_same_config(algo):
    cfg = preset(algo)
    assert from_dict(_format1(cfg), TrainConfig) == cfg


def test_the_shipped_format1_sidecars_migrate():
    import json

    from colson.pretrained import PRETRAINED_DIR, SHIPPED
    for name in ("qsm-a", "qsm"):  # written before the split; qsm-a-unicycle after it
        meta = json.loads((PRETRAINED_DIR / SHIPPED[name]).with_suffix(".json").read_text())
        assert meta["format_version"] == 1 and "qsm" in meta["config"]
        cfg = from_dict(meta["config"], TrainConfig)
        assert cfg.algo == name and cfg.learner.batch_size == meta["config"]["qsm"]["batch_size"]
        assert cfg.params.alpha_end == meta["config"]["qsm"]["alpha_end"]


def test_a_format1_config_with_two_discounts_is_refused():
    data = _format1(preset("qsm-a"))
    data["qsm"]["gamma"] = 0.95
    with pytest.raises(ConfigError, match=r"qsm.gamma \(0.95\) differs from sim.gamma \(0.9\)"):
        from_dict(data, TrainConfig)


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
    assert preset("qsm").params.alpha_start == preset("qsm").params.alpha_end == 400.0
    assert preset("qsm-a").params.alpha_start == 1.0
    short = with_overrides(preset("qsm-a"), seed=3, episodes=500)
    assert short.seed == 3 and short.num_episodes == 500 and short.params.alpha_anneal_episodes == 500


@pytest.mark.parametrize("text,match", [
    ("sim:\n  gamma: 5\n", r"sim\.gamma must be in \(0, 1\] \(a discount\); got 5"),
    ("replay_capacity: 1\nlearner:\n  batch_size: 32\n",
     r"replay_capacity must be >= learner\.batch_size \(32, the learners' minibatch size\); got 1"),
    ("sim:\n  success_reward: nan\n", r"sim\.success_reward must be a finite number; got nan"),
    ("sim:\n  collision_penalty: .inf\n", r"sim\.collision_penalty must be a finite number; got inf"),
    ("sim:\n  robot_radius: 100\n", r"sim\.robot_radius must be less than circle_radius = 4 m in the circle_crossing "
                                    r"scenario"),
    ("sim:\n  scenario: square_crossing\n  human_radius: 10\n", r"sim\.human_radius must be less than square_width / 2 "
                                                               r"= 10 m"),
    ("sim:\n  scenario: corridor\n  corridor_width: 0.5\n",
     r"sim\.corridor_width must be more than 0\.6 m \(2 \* robot_radius\) in the corridor scenario: the corridor is "
     r"too narrow for the robot; got 0\.5"),
    ("sim:\n  scenario: corridor\n  human_radius: 0.7\n", r"sim\.human_radius must be less than 0\.5 m in the "
                                                         r"corridor"),
    ("sim:\n  time_limit: 1.0e9\n", r"sim\.time_limit must be at most 100000 steps"),
    ("sim:\n  circle_radius: 1.0e30\n", r"sim\.circle_radius must be at most 1000"),
    ("sim:\n  robot_v_pref: 1.0e6\n", r"sim\.robot_v_pref must be at most 100"),
    ("seed: -1\n", r"seed must be an integer in 0\.\.4294967295; got -1"),
    ("sim:\n  orca:\n    max_neighbors: 0\n", r"sim\.orca\.max_neighbors must be an integer >= 1"),
])
def test_silently_accepted_values_are_errors_naming_the_field(text, match):
    with pytest.raises(ConfigError, match=match):
        from_yaml(text, TrainConfig)


def test_every_scenario_default_is_valid_and_the_limits_are_inclusive():
    from colson.sim.state import SCENARIOS

    for scenario in SCENARIOS:
        SimParams.for_scenario(scenario)
    SimParams(gamma=1.0, success_reward=-3.0, collision_penalty=0.0, robot_radius=3.9)
    SimParams.for_scenario("corridor", corridor_width=0.7, corridor_offset=0.0)  # 0.05 m either side
    TrainConfig(replay_capacity=256, seed=2**32 - 1)
    with pytest.raises(ValueError, match="discomfort_dt_factor must be true or false"):
        SimParams(discomfort_dt_factor=1)
    with pytest.raises(ValueError, match="dt must be a finite number > 0; got True"):
        SimParams(dt=True)


def test_a_config_names_its_base_and_states_only_what_differs(tmp_path):
    (tmp_path / "a.yaml").write_text("base: qsm-a\nlearner:\n  actor_lr: 0.001\nnum_episodes: 50\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\nlearner:\n  batch_size: 64\n")
    b = from_yaml(tmp_path / "b.yaml", TrainConfig)
    want = replace(preset("qsm-a"), **{"learner.actor_lr": 0.001, "learner.batch_size": 64, "num_episodes": 50})
    assert b == want
    assert from_yaml(CONFIGS / "qsm-a-cpu-utd6.yaml", TrainConfig) == replace(
        from_yaml(CONFIGS / "qsm-a-cpu-select.yaml", TrainConfig), updates_per_episode=6.0)
    (tmp_path / "c.yaml").write_text("base: d.yaml\n")
    (tmp_path / "d.yaml").write_text("base: c.yaml\n")
    with pytest.raises(ConfigError, match="base in a cycle"):
        from_yaml(tmp_path / "c.yaml", TrainConfig)
    (tmp_path / "e.yaml").write_text("base: sac\n")
    with pytest.raises(ConfigError, match=r"e.yaml: base: a file next to it \(.yaml\) or a preset, one of qsm, "
                                          r"qsm-a.*got 'sac'"):
        from_yaml(tmp_path / "e.yaml", TrainConfig)
    (tmp_path / "f.yaml").write_text("base: missing.yaml\n")
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        from_yaml(tmp_path / "f.yaml", TrainConfig)


def test_key_value_overrides_are_checked_as_the_file_is():
    cfg = load_train_config(None, CONFIGS / "qsm-a-cpu.yaml", ["learner.actor_lr=1e-4", "sim.num_humans=10",
                                                                "learner.denoiser.hidden=[64, 64]"])
    assert cfg.learner.actor_lr == 1e-4 and cfg.sim.num_humans == 10 and cfg.learner.denoiser.hidden == (64, 64)
    assert load_train_config("dipo", None, ["params.action_gradient_steps=3"]).params.action_gradient_steps == 3
    with pytest.raises(ConfigError, match=r"override 'actor_lr' must be KEY=VALUE"):
        load_train_config("qsm-a", None, ["actor_lr"])
    with pytest.raises(ConfigError, match=r"with the overrides: unknown key learner.actorlr in LearnerConfig; "
                                          r"allowed keys: gnn"):
        load_train_config(None, CONFIGS / "qsm-a-cpu.yaml", ["learner.actorlr=1"])
    with pytest.raises(ConfigError, match=r"sim.num_humans: expected an integer, got 'many'"):
        load_train_config("qsm-a", None, ["sim.num_humans=many"])
