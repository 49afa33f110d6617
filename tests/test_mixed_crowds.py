"""Training among varied crowds: `MixedCrowdEnv` and `TrainConfig.crowds`."""

import csv
import dataclasses
import json

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from colson import training
from colson.algos.qsm import QSMConfig
from colson.config import ConfigError, TrainConfig, TrainingCrowd, from_yaml, to_yaml
from colson.policy import load_policy
from colson.sim.env import TRAIN_SEED_CASES, BatchedCrowdEnv, MixedCrowdEnv
from colson.sim.state import SimParams
from tests.test_training import TINY as TRAINING_TINY

PARTS = [SimParams(num_humans=5), SimParams(num_humans=10, human_model="sf", robot_visible=False),
         SimParams(scenario="square_crossing", num_humans=3)]
ROWS = [2, 3, 1]


@pytest.mark.parametrize("split", ["train", "val"])
def test_each_part_plays_exactly_as_an_env_of_its_own(split):
    mixed = MixedCrowdEnv(PARTS, ROWS, seed=3, split=split)
    assert mixed.num_envs == 6 and mixed.num_slots == 10 and list(mixed.part) == [0, 0, 1, 1, 1, 2]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (130, 6, 2))
    obs = mixed.reset()
    alone = [BatchedCrowdEnv(p, n, seed=3, split=split,
                             first_case=k * (TRAIN_SEED_CASES // 3) if split == "train" else 0)
             for k, (p, n) in enumerate(zip(PARTS, ROWS))]
    own = [e.reset() for e in alone]
    bounds = np.cumsum([0] + ROWS)
    ended = 0
    for t in range(130):
        for k, o in enumerate(own):  # the part's rows, its own slots, then masked padding
            rows = slice(bounds[k], bounds[k + 1])
            n = o.humans.shape[1]
            np.testing.assert_array_equal(obs.robot[rows], o.robot)
            np.testing.assert_array_equal(obs.humans[rows, :n], o.humans)
            np.testing.assert_array_equal(obs.mask[rows, :n], o.mask)
            assert not obs.mask[rows, n:].any() and not obs.humans[rows, n:].any()
        obs, r, term, trunc, info = mixed.step(actions[t])
        for k, e in enumerate(alone):
            rows = slice(bounds[k], bounds[k + 1])
            own[k], r_k, term_k, trunc_k, info_k = e.step(actions[t, rows])
            np.testing.assert_array_equal(r[rows], r_k)
            np.testing.assert_array_equal(term[rows] | trunc[rows], term_k | trunc_k)
            np.testing.assert_array_equal(info["case"][rows], info_k["case"])
            np.testing.assert_array_equal(info["final_obs"].robot[rows], info_k["final_obs"].robot)
        ended += int((term | trunc).sum())
    assert ended > 6  # rows were reset into their next cases on the way


def test_parts_play_disjoint_training_cases_and_the_splits_own_cases():
    train = MixedCrowdEnv(PARTS, ROWS, seed=2)
    train.reset()
    cases = np.concatenate([e.state.case for e in train.envs])
    assert len(set(cases)) == 6 and cases.min() == 2 * TRAIN_SEED_CASES
    val = MixedCrowdEnv(PARTS, ROWS, seed=2, split="val")
    val.reset()
    assert [list(e.state.case) for e in val.envs] == [[0, 1], [0, 1, 2], [0]]


def test_a_mixed_batch_has_one_robot_and_refuses_bad_parts():
    with pytest.raises(ValueError, match=r"params\[1\]\.dt must equal params\[0\]\.dt"):
        MixedCrowdEnv([SimParams(), SimParams(dt=0.1)], [1, 1])
    with pytest.raises(ValueError, match=r"rows\[1\] must be an integer >= 1; got 0"):
        MixedCrowdEnv([SimParams(), SimParams()], [1, 0])
    with pytest.raises(ValueError, match="one length"):
        MixedCrowdEnv([SimParams()], [1, 1])
    with pytest.raises(ValueError, match=r"actions must have shape \(3, 2\)"):
        env = MixedCrowdEnv([SimParams(), SimParams(num_humans=2)], [1, 2])
        env.reset()
        env.step(np.zeros((2, 2)))


TINY = dataclasses.replace(
    TRAINING_TINY, num_episodes=24, checkpoint_every_episodes=12, val_every_episodes=12, val_episodes=2,
    params=QSMConfig(alpha_anneal_episodes=24),
    crowds=(TrainingCrowd(envs=2, num_humans=3), TrainingCrowd(envs=1, num_humans=7, human_model="sf"),
            TrainingCrowd(envs=1, num_humans=5, robot_visible=False, scenario="square_crossing")),
)


def test_crowds_round_trip_and_are_checked():
    assert from_yaml(to_yaml(TINY), TrainConfig) == TINY
    assert TINY.num_slots == 7 and [p.num_humans for p in TINY.crowd_params] == [3, 7, 5]
    assert TrainConfig().num_slots == 5 and TrainConfig().crowd_params == [SimParams()]
    with pytest.raises(ValueError, match=r"crowds: their envs must add up to num_envs \(4\); got 2 \+ 1"):
        dataclasses.replace(TINY, crowds=TINY.crowds[:2])
    with pytest.raises(ValueError, match=r"crowds\[0\]\.envs must be an integer >= 1; got 0"):
        dataclasses.replace(TINY, crowds=(TrainingCrowd(envs=0), *TINY.crowds))
    with pytest.raises(ValueError, match=r"crowds\[0\]: human_model must be one of"):
        dataclasses.replace(TINY, crowds=(TrainingCrowd(envs=2, human_model="boids"), *TINY.crowds[1:]))
    with pytest.raises(ConfigError, match="crowds"):
        from_yaml("crowds:\n  - {envs: 1, humans: 5}\n", TrainConfig)


def _same_state(a, b):
    ta, tb = load_file(a / "last.safetensors"), load_file(b / "last.safetensors")
    assert ta.keys() == tb.keys() and any(k.startswith("env.part2.") for k in ta)
    for k in ta:
        torch.testing.assert_close(ta[k], tb[k], rtol=0, atol=0, equal_nan=True, msg=k)


def test_training_among_mixed_crowds_runs_validates_on_every_part_and_resumes_exactly(tmp_path):
    best = training.train(TINY, tmp_path / "run", progress=False)
    assert training.make_env(TINY, "val", rows=TINY.val_episodes).num_envs == 3 * TINY.val_episodes
    val = json.loads((tmp_path / "run" / "best.json").read_text())["val"]
    assert 0.0 <= val["val_success"] <= 1.0
    assert [p["crowd"] for p in val["parts"]] == ["circle_crossing-orca-visible-n3", "circle_crossing-sf-visible-n7",
                                                  "square_crossing-orca-invisible-n5"]
    pooled = np.mean([p["success"] for p in val["parts"]])  # equal rows per crowd: the pooled rate is their mean
    assert val["val_success"] == pytest.approx(pooled)
    with open(tmp_path / "run" / "val_parts.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episodes"]) for r in rows] == [12] * 3 + [24] * 3
    policy = load_policy(best)  # a policy among up to 7 pedestrians acts on any crowd size
    for n in (1, 7, 12):
        v = policy.act_one((0, -4, 0, 0, 0, 4, 1.57), [[0.0, float(i), 0.0, 0.0] for i in range(n)])
        assert np.all(np.isfinite(v)) and np.hypot(*v) <= 1.0 + 1e-9
    short = dataclasses.replace(TINY, num_episodes=12)
    training.train(short, tmp_path / "short", progress=False)
    training.train(training.load_run_config(tmp_path / "short"), tmp_path / "short", resume=True, progress=False,
                   extend_to=TINY.num_episodes)
    _same_state(tmp_path / "run", tmp_path / "short")
    assert (tmp_path / "short" / "val_parts.csv").read_text() == (tmp_path / "run" / "val_parts.csv").read_text()
