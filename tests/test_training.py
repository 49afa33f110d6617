import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import colson
from colson import api, training
from colson import checkpoint as ckpt
from colson.algos import REGISTRY
from colson.algos.common import LearnerConfig
from colson.algos.qsm import QSMConfig
from colson.config import TrainConfig, to_dict, to_yaml
from colson.io import folder_lock
from colson.nets.critic import CriticConfig
from colson.nets.denoiser import DenoiserConfig
from colson.nets.gnn import GNNConfig
from colson.nets.gaussian import GaussianConfig
from colson.policy import BestOfNPolicy, GaussianPolicy, load_policy
from colson.sim.state import SimParams

TINY = TrainConfig(
    sim=SimParams(time_limit=6.0), num_episodes=40, prefill_episodes=8, num_envs=4, updates_per_episode=2.0,
    replay_capacity=5000, checkpoint_every_episodes=8, val_every_episodes=20, val_episodes=4, log_every_episodes=8,
    learner=LearnerConfig(gnn=GNNConfig(hidden=16, embed=8), denoiser=DenoiserConfig(hidden=(32, 32), num_steps=10),
                          critic=CriticConfig(hidden=(32, 32)), batch_size=32, target_sampling_steps=3),
    params=QSMConfig(alpha_anneal_episodes=40),
)


def train_tiny(folder: Path, **changes) -> Path:
    """A 16-episode TINY run in `folder` with `changes` (dotted TrainConfig keys); its best.safetensors."""
    from colson.config import replace

    torch.set_num_threads(1)
    cfg = replace(TINY, **{"num_episodes": 16, "val_every_episodes": 16, **changes})
    return training.train(cfg, folder / "run", progress=False)


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    best = training.train(TINY, out, progress=False)
    return out, best


def test_smoke_run_writes_logs_selects_on_val_and_lowers_the_critic_loss(reference_run):
    out, best = reference_run
    assert best == out / "best.safetensors" and best.is_file()
    rows = _rows(out / "progress.csv")
    assert int(rows[-1]["episodes"]) >= TINY.num_episodes
    assert float(rows[-1]["alpha"]) == pytest.approx(400.0)
    losses = [float(r["critic_loss"]) for r in rows if r["critic_loss"] != "nan"]
    assert np.all(np.isfinite(losses)) and np.mean(losses[-2:]) < losses[0]
    val = _rows(out / "val.csv")
    assert len(val) == 2 and {r["best"] for r in val} <= {"0", "1"}
    meta = json.loads((out / "best.json").read_text())
    assert meta["kind"] == "policy" and 0.0 <= meta["val"]["val_success"] <= 1.0
    v = np.asarray(load_policy(best).act_one((0, -4, 0, 0, 0, 4, 1.57), [[0.0, 0.0, 0.0, 0.0]]), float)
    assert v.shape == (2,) and np.all(np.isfinite(v)) and np.hypot(*v) <= TINY.sim.robot_v_pref + 1e-9
    assert list((out / "tb").iterdir())  # TensorBoard events


def _assert_same_final_state(a: Path, b: Path):
    ta, tb = load_file(a / "last.safetensors"), load_file(b / "last.safetensors")
    assert ta.keys() == tb.keys()
    for k in ta:
        torch.testing.assert_close(ta[k], tb[k], rtol=0, atol=0, equal_nan=True, msg=k)
    ma, mb = (json.loads((p / "last.json").read_text()) for p in (a, b))
    for k in ("episodes", "env_steps", "updates", "best_key"):
        assert ma["loop"][k] == mb["loop"][k], k


def _start(out: Path, via: str = "library") -> subprocess.Popen:
    """TINY in a child process: through `training.train` ("library") or `colson train` ("cli")."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "tiny.yaml").write_text(to_yaml(TINY))
    src = str(Path(colson.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    if via == "cli":
        return subprocess.Popen([sys.executable, "-m", "colson.cli", "train", "--config", str(out / "tiny.yaml"),
                                 "--out", str(out / "run"), "--no-progress"], env=env, stdout=subprocess.PIPE,
                                text=True)
    code = ("import sys; from pathlib import Path; from colson import training; from colson.config import "
            "from_yaml, TrainConfig; out = Path(sys.argv[1]); "
            "training.train(from_yaml(out / 'tiny.yaml', TrainConfig), out / 'run', progress=False)")
    return subprocess.Popen([sys.executable, "-c", code, str(out)], env=env)


def _wait_for_checkpoint(proc, run: Path, timeout=60.0):
    side = run / "last.json"
    t0 = time.time()
    while time.time() - t0 < timeout:
        if side.is_file():
            try:
                return json.loads(side.read_text())
            except json.JSONDecodeError:
                pass
        if proc.poll() is not None:
            break
        time.sleep(0.01)
    raise AssertionError("no checkpoint appeared")


@pytest.mark.parametrize("via,sig,code", [("library", signal.SIGTERM, 0), ("cli", signal.SIGTERM, 143),
                                           ("cli", signal.SIGINT, 130)])
def test_resume_after_a_signal_continues_the_same_run(reference_run, tmp_path, via, sig, code):
    """SIGINT/SIGTERM checkpoints, then `training.train` returns and `colson train` exits 128 + the signal;
    tests/test_resume_kill.py kills with SIGKILL at any moment."""
    proc = _start(tmp_path, via)
    run = tmp_path / "run"
    _wait_for_checkpoint(proc, run)
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=60)
    meta = json.loads((run / "last.json").read_text())
    assert meta["loop"]["episodes"] < TINY.num_episodes, "the run finished before it could be interrupted"
    assert proc.returncode == code  # checkpointed, then returned (library) or exited as signalled (CLI)
    if via == "cli":
        assert f"run folder: {run} (interrupted, resume with --resume)" in out
    training.train(training.load_run_config(run), run, resume=True, progress=False)
    _assert_same_final_state(reference_run[0], run)
    rows = _rows(run / "progress.csv")
    episodes = [int(r["episodes"]) for r in rows]
    assert episodes == sorted(set(episodes))  # rows after the checkpoint were replaced, not duplicated
    assert len(_tb(run).Tensors("config/text_summary")) == 1  # the config is logged once per run, not per resume


def test_interrupted_library_run_raises_when_asked(tmp_path, monkeypatch):
    """raise_on_signal turns the interrupted return into TrainingInterrupted, after the checkpoint is written."""
    real = training._Signals.__enter__

    def signalled_at_once(self):  # as if SIGTERM arrived during the first env step
        real(self)
        self.received = signal.SIGTERM
        return self

    monkeypatch.setattr(training._Signals, "__enter__", signalled_at_once)
    with pytest.raises(training.TrainingInterrupted) as stop:
        training.train(TINY, tmp_path / "run", progress=False, raise_on_signal=True)
    assert stop.value.path == tmp_path / "run" / "last.safetensors" and stop.value.path.is_file()
    assert stop.value.exit_code == 143 and "SIGTERM" in str(stop.value)
    monkeypatch.undo()
    assert training.train(training.load_run_config(tmp_path / "run"), tmp_path / "run", resume=True,
                          progress=False) == tmp_path / "run" / "best.safetensors"  # the run goes on


def _tb(run: Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tb"), size_guidance={"tensors": 0, "scalars": 0})
    events.Reload()
    return events


def test_tensorboard_gets_the_config_as_text_and_hparams(reference_run):
    from tensorboard.plugins.hparams import plugin_data_pb2

    events = _tb(reference_run[0])
    (text,) = events.Tensors("config/text_summary")
    assert text.step == 0
    logged = text.tensor_proto.string_val[0].decode()
    assert "    algo: qsm-a\n" in logged and "    num_episodes: 40\n" in logged  # YAML as a Markdown code block
    content = events.PluginTagToContent("hparams")
    start = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/session_start_info"])
    hp = start.session_start_info.hparams
    assert hp["algo"].string_value == "qsm-a" and hp["num_episodes"].number_value == 40
    assert hp["learner.actor_lr"].number_value == pytest.approx(TINY.learner.actor_lr)
    assert hp["learner.denoiser.hidden"].string_value == "[32, 32]" and hp["sim.num_humans"].number_value == 5
    assert set(hp) == set(training.flat_hparams(to_dict(TINY)))
    experiment = plugin_data_pb2.HParamsPluginData.FromString(content["_hparams_/experiment"]).experiment
    assert {m.name.tag for m in experiment.metric_infos} == set(training.HPARAM_METRICS)
    assert set(training.HPARAM_METRICS) <= set(events.Tags()["scalars"])  # each names a logged scalar
    assert [p.name for p in (reference_run[0] / "tb").iterdir() if p.is_dir()] == []  # no add_hparams sub-run


def test_run_files_honour_the_umask(reference_run):
    umask = os.umask(0)
    os.umask(umask)
    out = reference_run[0]
    for name in ("config.yaml", "last.safetensors", "last.json", "last.replay.npz", "best.safetensors",
                 "best.json", "progress.csv", "val.csv"):
        assert (out / name).stat().st_mode & 0o777 == 0o666 & ~umask, name  # mkstemp alone gave 0o600


def test_resume_refuses_a_config_changed_since_the_checkpoint(reference_run, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("config.yaml", "last.safetensors", "last.json", "last.replay.npz"):
        shutil.copy(reference_run[0] / name, run / name)
    edited = dataclasses.replace(TINY, num_envs=8, learner=dataclasses.replace(TINY.learner, actor_lr=1e-3))
    (run / "config.yaml").write_text(to_yaml(edited))
    with pytest.raises(ValueError, match=r"config.yaml differs from the config last.safetensors was trained with: "
                                         r"learner.actor_lr: checkpoint 0.0003, config.yaml 0.001; num_envs: "
                                         r"checkpoint 4, config.yaml 8\. Only num_episodes may change"):
        training.train(training.load_run_config(run), run, resume=True, progress=False)
    (run / "config.yaml").write_text(to_yaml(dataclasses.replace(TINY, num_episodes=30)))
    with pytest.raises(ValueError, match=r"num_episodes: checkpoint 40, config.yaml 30 \(the budget may only grow\)"):
        training.train(training.load_run_config(run), run, resume=True, progress=False)
    assert sorted(p.name for p in run.iterdir()) == [".lock", "config.yaml", "last.json", "last.replay.npz",
                                                     "last.safetensors"]  # refused before writing anything


def test_without_timeout_bootstrap_time_limit_ends_are_stored_as_terminal(reference_run, tmp_path):
    cfg = dataclasses.replace(TINY, num_episodes=8, bootstrap_timeouts=False, val_every_episodes=0)
    training.train(cfg, tmp_path / "run", progress=False)
    for replay, bootstraps in ((np.load(tmp_path / "run" / "last.replay.npz"), False),
                               (np.load(reference_run[0] / "last.replay.npz"), True)):
        term, trunc = replay["col.terminated"], replay["col.truncated"]
        assert trunc.sum() > 0  # the 6 s time limit cuts episodes short
        assert np.all(term[trunc] != bootstraps)
    with pytest.raises(ValueError, match="bootstrap_timeouts must be true or false"):
        dataclasses.replace(TINY, bootstrap_timeouts="no")


def test_random_episodes_follow_the_prefill_and_span_the_action_box(reference_run, tmp_path):
    cfg = dataclasses.replace(TINY, num_episodes=8, random_episodes=6, val_every_episodes=0)
    training.train(cfg, tmp_path / "run", progress=False)
    ref = np.load(reference_run[0] / "last.replay.npz")
    got = np.load(tmp_path / "run" / "last.replay.npz")
    a, a_ref = got["col.action"], ref["col.action"]
    k = int(np.argmax(np.any(a[:len(a_ref)] != a_ref[:len(a)], axis=1)))  # first row that differs
    assert k > 0 and k % TINY.num_envs == 0  # the pre-fill is the same, up to a whole env step
    uniform = a[k:k + 10 * TINY.num_envs]  # 10 steps: within the 6 random episodes of up to 24 steps
    assert np.abs(uniform).max() <= 1.0 and abs(np.abs(uniform).mean() - 0.5) < 0.1  # |U(-1, 1)|: mean 1/2
    assert np.all(np.abs(np.mean(uniform < 0, axis=0) - 0.5) < 0.2)  # each axis: half of them negative
    with pytest.raises(ValueError, match="random_episodes must be an integer >= 0"):
        dataclasses.replace(TINY, random_episodes=-1)
    bc = TrainConfig(algo="bc", num_episodes=8, prefill_episodes=8, num_envs=4, random_episodes=2,
                     val_every_episodes=0, learner=TINY.learner)
    with pytest.raises(ValueError, match="random_episodes must be 0 for algo bc"):
        training.train(bc, tmp_path / "bc", progress=False)


def test_a_checkpoint_without_tuned_weights_needs_a_weight_on_each_term(reference_run, tmp_path):
    best = reference_run[1]
    assert api.guidance_weights(str(best)) == {}
    with pytest.raises(ValueError, match=r"guidance 'wall' has no weight and policy '.*best.safetensors' carries no "
                                         r"tuned wall weight .* give the weight as wall:WEIGHT"):
        api.make_policy(str(best), ("wall",))
    assert api.make_policy(str(best), ("wall:30",)).terms == (("wall", 30.0),)
    for name in ("best.safetensors", "best.json"):
        shutil.copy(reference_run[0] / name, tmp_path / name)
    side = tmp_path / "best.json"
    meta = json.loads(side.read_text())
    side.write_text(json.dumps({**meta, "guidance_weights": {"wall": 25}}))
    assert api.make_policy(str(tmp_path / "best.safetensors"), ("wall", "wall:2")).terms == (("wall", 25.0),
                                                                                            ("wall", 2.0))
    for bad in ({"wall": -1}, {"walls": 1}, {"wall": True}, [300]):
        side.write_text(json.dumps({**meta, "guidance_weights": bad}))
        with pytest.raises(ckpt.CheckpointError, match="guidance_weights must map guidance names"):
            api.make_policy(str(tmp_path / "best.safetensors"), ("wall",))


def test_training_runs_on_the_cpu_only_for_now(tmp_path):
    with pytest.raises(ValueError, match="device must be 'cpu'"):
        training.train(TINY, tmp_path / "run", progress=False, device="cuda")
    assert not (tmp_path / "run").exists()


def test_refuses_to_overwrite_a_run(reference_run):
    with pytest.raises(FileExistsError):
        training.train(TINY, reference_run[0], progress=False)


def test_extending_a_finished_run_equals_the_longer_run(tmp_path):
    cfg = dataclasses.replace(TINY, checkpoint_every_episodes=10)  # old end (20) on both intervals
    training.train(dataclasses.replace(cfg, num_episodes=20), tmp_path / "short", progress=False)
    with pytest.raises(ValueError, match="episodes must be at least the run's num_episodes"):
        training.train(training.load_run_config(tmp_path / "short"), tmp_path / "short", resume=True,
                       progress=False, extend_to=10)
    training.train(training.load_run_config(tmp_path / "short"), tmp_path / "short", resume=True, progress=False,
                   extend_to=cfg.num_episodes)
    assert training.load_run_config(tmp_path / "short") == cfg
    training.train(cfg, tmp_path / "long", progress=False)
    _assert_same_final_state(tmp_path / "long", tmp_path / "short")


def test_a_run_folder_in_use_is_refused(tmp_path):
    with folder_lock(tmp_path):
        with pytest.raises(RuntimeError, match=f"in use by another process \\(pid {os.getpid()}\\)"):
            training.train(TINY, tmp_path, progress=False)
    assert not (tmp_path / "config.yaml").exists()


def test_env_snapshots_from_before_per_pedestrian_speeds_restore_at_v_pref():
    from colson.sim.env import BatchedCrowdEnv

    env = BatchedCrowdEnv(TINY.sim, 3, seed=0)
    env.reset()
    saved = training.env_state(env, np.arange(3))
    del saved["crowd.human_speed"]
    fresh = BatchedCrowdEnv(TINY.sim, 3, seed=1)
    fresh.reset()
    training.restore_env(fresh, saved)
    assert np.array_equal(fresh.state.human_pos, env.state.human_pos)
    assert np.all(fresh.state.human_speed == TINY.sim.human_v_pref)


BASELINES = [name for name, spec in REGISTRY.items() if spec.learner != "QSM"]
SMALL = GaussianConfig(hidden=(32, 32))
BASELINE_PARAMS = {"awac": {"actor": SMALL}, "awr": {"refresh_every": 7, "window": 300}, "bc": {"actor": SMALL},
                   "qvwr": {"actor": dataclasses.replace(SMALL, tanh_mean=False, fixed_std=0.4)},
                   "cawr": {"actor": SMALL}}


@pytest.mark.parametrize("algo", BASELINES)
def test_baselines_train_in_the_same_loop_resume_exactly_and_ship_their_policy(tmp_path, algo):
    params = REGISTRY[algo].config_class(**BASELINE_PARAMS.get(algo, {}))
    cfg = dataclasses.replace(TINY, algo=algo, params=params, checkpoint_every_episodes=10,
                              critic_warm_start_updates=0 if algo == "bc" else 4)
    training.train(dataclasses.replace(cfg, num_episodes=20), tmp_path / "short", progress=False)
    best = training.train(training.load_run_config(tmp_path / "short"), tmp_path / "short", resume=True,
                          progress=False, extend_to=cfg.num_episodes)
    training.train(cfg, tmp_path / "long", progress=False)
    _assert_same_final_state(tmp_path / "long", tmp_path / "short")
    rows = _rows(tmp_path / "long" / "progress.csv")
    assert all(r["alpha"] == "nan" for r in rows) and all(np.isfinite(float(r["score_loss"])) for r in rows)
    if algo == "bc":  # no critic; the replay holds the pre-fill's episodes only, none of the 40 it played
        assert all(r["critic_loss"] == "nan" for r in rows)
        episodes = np.unique(np.load(tmp_path / "long" / "last.replay.npz")["col.episode_id"])
        assert len(episodes) <= cfg.prefill_episodes + cfg.num_envs
    else:
        assert all(np.isfinite(float(r["critic_loss"])) for r in rows)
    policy = load_policy(best)
    assert policy.config.algo == algo and len(policy.act_one((0, -4, 0, 0, 0, 4, 1.57), [[0.0, 0.0, 0.0, 0.0]])) == 2
    if algo == "dipo":
        replay = np.load(tmp_path / "long" / "last.replay.npz")
        improved = np.any(replay["col.memory_action"] != replay["col.action"], axis=-1)
        assert 0 < improved.mean() < 1  # the action gradient rewrote the memory rows it was given
        assert policy.noise_scale == 0.0  # evaluated with the posterior-mean chain, as it validated
    elif algo == "qvpo":  # acts by its critics, which the policy file carries
        assert isinstance(policy, BestOfNPolicy) and policy.samples == cfg.params.eval_samples
        with pytest.raises(ValueError, match="guidance is not available"):
            api.make_policy(str(best), ("wall",))
        one, _ = api.evaluate(api.EvalSpec(policy=str(best), episodes=3))
        split, _ = api.evaluate(api.EvalSpec(policy=str(best), episodes=3, batch_size=1))
        assert one["success_rate"] == split["success_rate"] and one["nav_time"] == split["nav_time"]
    else:
        assert isinstance(policy, GaussianPolicy)
        with pytest.raises(ValueError, match="guidance applies to diffusion policies only"):
            api.make_policy(str(best), ("wall",))
        result, _ = api.evaluate(api.EvalSpec(policy=str(best), episodes=2))
        assert 0.0 <= result["success_rate"] <= 1.0
