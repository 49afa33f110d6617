import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from colson import checkpoint as ckpt
from colson.algos.common import ObsSpec, action_to_velocity, obs_to_tensors
from colson.algos.common import LearnerConfig
from colson.algos.qsm import QSM
from colson.config import TrainConfig, replace
from colson.nets.critic import CriticConfig
from colson.nets.denoiser import DenoiserConfig
from colson.nets.gnn import GNNConfig
from colson.policy import DiffusionPolicy, load_policy
from colson.pretrained import PRETRAINED_DIR, SHIPPED
from colson.sim.state import Observation
from colson.training import save_policy

torch.set_num_threads(1)

CFG = replace(TrainConfig(), learner=LearnerConfig(gnn=GNNConfig(hidden=16, embed=8),
                                                   denoiser=DenoiserConfig(hidden=(32, 32), num_steps=10),
                                                   critic=CriticConfig(hidden=(16,)), target_sampling_steps=3))


def _obs(b=6, n=4, seed=0):
    rng = np.random.default_rng(seed)
    return Observation(robot=rng.normal(size=(b, 5)).astype(np.float32),
                       humans=rng.normal(size=(b, n, 4)).astype(np.float32), mask=np.ones((b, n), bool),
                       robot_pos=np.zeros((b, 2)), wall_point=np.full((b, 2), np.nan),
                       target_prev_pos=np.full((b, 2), np.nan))


def test_policy_round_trip_gives_identical_actions_under_the_same_seed(tmp_path):
    algo = QSM(CFG.learner, CFG.params, ObsSpec(), seed=3)
    path = save_policy(tmp_path / "p.safetensors", algo, CFG, {"episodes": 0})
    p1 = DiffusionPolicy.from_checkpoint(path, seed=11)
    p2 = load_policy(path, seed=11)
    obs = _obs()
    v1, v2 = p1.act(obs), p2.act(obs)
    np.testing.assert_array_equal(v1, v2)
    assert v1.shape == (6, 2) and np.all(np.linalg.norm(v1, axis=1) <= 1.0 + 1e-9)
    # the same numbers the learner draws with that generator
    a = algo.act(obs_to_tensors(obs), deterministic=True, generator=torch.Generator().manual_seed(11))
    np.testing.assert_allclose(v1, action_to_velocity(a, 1.0), atol=1e-6)
    p1.reseed(11)
    np.testing.assert_array_equal(p1.act(obs), v1)
    vx, vy = p1.act_one((0, -4, 0, 0, 0, 4, np.pi / 2), [[1, 0, 0, 0], [-1, 1, 0.5, 0]])
    assert np.hypot(vx, vy) <= 1.0 + 1e-9


def test_training_state_round_trip_continues_identically(tmp_path):
    a = QSM(CFG.learner, CFG.params, ObsSpec(), seed=0)
    obs = obs_to_tensors(_obs())
    a.act(obs)
    path = ckpt.save(tmp_path / "t.safetensors", {"algo": a.state_dict()}, {"config": {}})
    state, meta, _ = ckpt.load(path)
    b = QSM(CFG.learner, CFG.params, ObsSpec(), seed=99)
    b.load_state_dict(state["algo"])
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    assert b.actor_opt.state_dict()["param_groups"] == a.actor_opt.state_dict()["param_groups"]


def test_wrong_shapes_give_a_clear_error(tmp_path):
    algo = QSM(CFG.learner, CFG.params, ObsSpec(), seed=0)
    path = save_policy(tmp_path / "p.safetensors", algo, CFG, {})
    side = json.loads((tmp_path / "p.json").read_text())
    side["config"]["learner"]["denoiser"]["hidden"] = [64, 64]
    (tmp_path / "p.json").write_text(json.dumps(side))
    with pytest.raises(ckpt.CheckpointError, match=r"do not fit the configured network .*eps_net\.in_x\.weight: "
                                                   r"checkpoint \(32, 2\), model \(64, 2\)"):
        DiffusionPolicy.from_checkpoint(path)


def test_version_and_torn_files_are_detected(tmp_path):
    path = ckpt.save(tmp_path / "x.safetensors", {"w": torch.ones(3)}, {})
    side = json.loads((tmp_path / "x.json").read_text())
    (tmp_path / "x.json").write_text(json.dumps({**side, "format_version": 99}))
    with pytest.raises(ckpt.CheckpointError, match="format version 99"):
        ckpt.load(path)
    (tmp_path / "x.json").write_text(json.dumps(side))
    ckpt.save(tmp_path / "y.safetensors", {"w": torch.ones(30)}, {})
    (tmp_path / "y.safetensors").replace(path)  # tensor file from another write
    with pytest.raises(ckpt.CheckpointError, match="does not match its sidecar"):
        ckpt.load(path)
    assert not list(tmp_path.glob("*.tmp"))


def test_unknown_policy_names_list_the_shipped_ones():
    with pytest.raises(FileNotFoundError, match="qsm-a, qsm"):
        load_policy("sac")


def test_checkpoints_from_before_the_manifest_load_as_before():
    """qsm-a, qsm and the result candidates have no sha256 manifest; their size check still holds."""
    paths = [PRETRAINED_DIR / f"{name}.safetensors" for name in ("qsm-a", "qsm")]
    paths += sorted((Path(__file__).parents[1] / "docs" / "results" / "candidates").glob("*/best.safetensors"))
    for path in paths:
        meta = ckpt.read_meta(path)
        assert "sha256" not in meta and meta["kind"] == "policy" and meta["format_version"] == 1
        state, _, _ = ckpt.load(path)
        assert "actor" in state
    v = np.array(load_policy("qsm-a").act_one((0, -4, 0, 0, 0, 4, np.pi / 2), [[1, 0, 0, 0]]))
    assert v.shape == (2,) and np.isfinite(v).all() and v[1] > 0  # heads up the y axis, toward its goal
    assert "sha256" in ckpt.read_meta(PRETRAINED_DIR / SHIPPED["qsm-a-unicycle"])  # written with its manifest


def _interrupted_save(tmp_path, monkeypatch, renames: int):
    """x.safetensors saved as v1, then a save of v2 stopped (as by a kill) after `renames` of its renames."""
    path = tmp_path / "x.safetensors"
    ckpt.save(path, {"w": torch.full((3,), 1.0)}, {"v": 1}, replay={"a": np.full(4, 1)})
    real_replace, count = os.replace, [0]

    def replace(src, dst):
        real_replace(src, dst)
        count[0] += 1
        if count[0] == renames:
            raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        ckpt.save(path, {"w": torch.full((3,), 2.0)}, {"v": 2}, replay={"a": np.full(4, 2)})
    monkeypatch.setattr(os, "replace", real_replace)
    return path


@pytest.mark.parametrize("renames", range(1, 6))
def test_an_interrupted_save_leaves_the_old_set_or_the_new_one_never_a_mix(tmp_path, monkeypatch, renames):
    # renames: staged replay, staged tensors, staged sidecar (the commit point), replay, tensors (then the sidecar)
    path = _interrupted_save(tmp_path, monkeypatch, renames)
    version = 2 if renames >= 3 else 1
    for _ in range(2):  # a reader (which cleans nothing up), then after the writer's `recover`
        state, meta, replay = ckpt.load(path, with_replay=True)
        assert meta["v"] == version and float(state["w"][0]) == version and int(replay["a"][0]) == version
        ckpt.recover(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json", "x.replay.npz", "x.safetensors"]


def test_recover_removes_orphan_temp_files_and_a_mixed_set_names_the_file(tmp_path):
    path = ckpt.save(tmp_path / "x.safetensors", {"w": torch.ones(3)}, {}, replay={"a": np.ones(2)})
    for orphan in (".x.safetensors.ab12cd_9.tmp", "..x.json.staged.zz00aa11.tmp", ".x.replay.npz.staged"):
        (tmp_path / orphan).write_bytes(b"partial")
    (tmp_path / "keep.tmp").write_bytes(b"not ours")
    ckpt.recover(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.tmp", "x.json", "x.replay.npz", "x.safetensors"]
    np.savez(tmp_path / "x.replay.npz", a=np.zeros(2))  # same size, other content: a mixed set
    with pytest.raises(ckpt.CheckpointError, match=r"replay buffer .*x\.replay\.npz does not match its sidecar "
                                                   r".*x\.json \(torn or mixed write\)"):
        ckpt.load(path, with_replay=True)


def test_non_finite_weights_are_refused_naming_the_file_and_the_tensor(tmp_path):
    algo = QSM(CFG.learner, CFG.params, ObsSpec(), seed=0)
    with torch.no_grad():
        dict(algo.eval_actor.named_parameters())["eps_net.in_x.weight"][0, 1] = float("nan")
    path = save_policy(tmp_path / "p.safetensors", algo, CFG, {})
    with pytest.raises(ckpt.CheckpointError, match=r"actor weights in .*p\.safetensors are not finite: tensor "
                                                   r"'eps_net\.in_x\.weight' holds 1 NaN or inf value"):
        load_policy(path)


def test_malformed_sidecars_and_replay_files_give_one_clear_line(tmp_path):
    path = ckpt.save(tmp_path / "x.safetensors", {"w": torch.ones(3)}, {}, replay={"a": np.ones(2)})
    side = json.loads((tmp_path / "x.json").read_text())
    (tmp_path / "x.json").write_text(json.dumps([side]))
    with pytest.raises(ckpt.CheckpointError, match=r"x\.json holds a JSON list, not an object") as e:
        ckpt.load(path)
    assert "\n" not in str(e.value)
    (tmp_path / "x.json").write_text(json.dumps({**side, "state": "weights"}))
    with pytest.raises(ckpt.CheckpointError, match=r"x\.safetensors is not a readable colson checkpoint: the "
                                                   r"sidecar's 'state' is a str") as e:
        load_policy(path)
    assert "\n" not in str(e.value)
    del side["sha256"]  # as a sidecar written before the manifest, which cannot tell the replay file is wrong
    (tmp_path / "x.json").write_text(json.dumps(side))
    (tmp_path / "x.replay.npz").write_text("a text file\n")
    with pytest.raises(ckpt.CheckpointError, match=r"x\.replay\.npz is not a NumPy \.npz archive") as e:
        ckpt.load(path, with_replay=True)
    assert "pickle" not in str(e.value)
