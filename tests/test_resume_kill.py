"""A run killed at any moment and resumed ends bit for bit where the uninterrupted run of its seed ends (issue
"Fail safe, lose nothing"): kills after every file write of every checkpoint, SIGKILL at seeded random moments,
and no orphan temp or staged file after the next start."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

import colson
from colson import training
from colson.config import to_yaml
from tests.test_training import TINY, _rows

# checkpoints and validations at 8 and 16 episodes: two `last` sets and one or two `best` sets
K = dataclasses.replace(TINY, num_episodes=16, val_every_episodes=8)
LEFTOVERS = ("*.tmp", "*.staged")


class _Killed(BaseException):
    """A simulated kill, raised right after a rename: the files on disk are those a SIGKILL there leaves."""


class _Writes:
    """Tags each rename into `run` made while a checkpoint set is written with (set, episode, file name), and
    raises _Killed right after the renames of `plan`, in order."""

    def __init__(self, monkeypatch, run: Path, plan=()):
        self.run, self.plan, self.seen, self.current = run, list(plan), [], None
        real_replace, real_last, real_best = os.replace, training._save_training, training.save_policy

        def replace(src, dst):
            real_replace(src, dst)
            if self.current is not None and Path(dst).parent == self.run:
                point = (*self.current, Path(dst).name)
                self.seen.append(point)
                if self.plan and point == self.plan[0]:
                    self.plan.pop(0)
                    raise _Killed(point)

        def tagged(name, write):
            def wrapper(path, algo, cfg, *args):
                self.current = (name, args[0].episodes if name == "last" else args[0]["episodes"])
                try:
                    return write(path, algo, cfg, *args)
                finally:
                    self.current = None
            return wrapper

        monkeypatch.setattr(os, "replace", replace)
        monkeypatch.setattr(training, "_save_training", tagged("last", real_last))
        monkeypatch.setattr(training, "save_policy", tagged("best", real_best))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run, and the checkpoint renames it made."""
    run = tmp_path_factory.mktemp("ref") / "run"
    with pytest.MonkeyPatch.context() as mp:
        writes = _Writes(mp, run)
        training.train(K, run, progress=False)
    return run, writes.seen


def _assert_same_run(ref: Path, run: Path):
    """Final tensors, replay, loop counters and RNG states, selected policy, val rows and progress rows (less the
    wall-clock columns), bit for bit; and nothing left over from a kill."""
    for name in ("last", "best"):
        ta, tb = load_file(ref / f"{name}.safetensors"), load_file(run / f"{name}.safetensors")
        assert ta.keys() == tb.keys()
        for k in ta:
            torch.testing.assert_close(ta[k], tb[k], rtol=0, atol=0, equal_nan=True, msg=k)
    ma, mb = (json.loads((p / "last.json").read_text()) for p in (ref, run))
    for m in (ma, mb):
        del m["loop"]["wall_s"], m["sha256"]["replay"]  # the .npz (zip) holds write times; its arrays are compared
    assert ma == mb
    assert json.loads((ref / "best.json").read_text()) == json.loads((run / "best.json").read_text())
    with np.load(ref / "last.replay.npz") as ra, np.load(run / "last.replay.npz") as rb:
        assert ra.files == rb.files
        for k in ra.files:
            np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)
    assert _rows(ref / "val.csv") == _rows(run / "val.csv")
    clock = ("wall_s", "episodes_per_s")
    progress = [[{k: v for k, v in r.items() if k not in clock} for r in _rows(p / "progress.csv")] for p in (ref, run)]
    assert progress[0] == progress[1]
    assert not [p.name for pattern in LEFTOVERS for p in run.glob(pattern)]


def _chains(writes: list, n: int = 4) -> list[list]:
    """Kill plans that together kill once after every checkpoint rename of the reference run.

    A kill after a set's commit point (its staged sidecar) lets the resume install that set and go on from it, so
    one plan holds one such kill per set; kills before the commit point make the resume write the set again, so
    they can go into any plan, ahead of that plan's kill after the commit."""
    sets: dict[tuple, list] = {}
    for point in writes:
        sets.setdefault(point[:2], []).append(point)
    plans = [[] for _ in range(n)]
    for ops in sets.values():
        commit = next(i for i, p in enumerate(ops) if p[2].endswith(".json.staged"))
        assert len(ops) - commit <= n
        for i, point in enumerate(ops[:commit]):  # into the plans with the fewest kills after a commit
            plans[(n - 1 - i) % n].append(point)
        for j, point in enumerate(ops[commit:]):
            plans[j].append(point)
    return plans


@pytest.mark.parametrize("chain", range(4))
def test_a_kill_after_any_checkpoint_write_resumes_bit_exactly(reference, tmp_path, monkeypatch, chain):
    """Each plan kills the run after some renames, resuming after each kill; the four plans together cover every
    rename of every checkpoint set (staged files, commit point, installs), before and after the first checkpoint."""
    ref, writes = reference
    assert len({p[:2] for p in writes}) >= 3  # last at 8 and 16, best at 8 (and 16)
    plan = _chains(writes)[chain]
    run = tmp_path / "run"
    hook = _Writes(monkeypatch, run, plan)
    kills = 0
    while True:
        try:
            training.train(training.load_run_config(run) if kills else K, run, resume=kills > 0, progress=False)
            break
        except _Killed:
            kills += 1
    assert kills == len(plan) and not hook.plan, f"kill points never reached: {hook.plan}"
    _assert_same_run(ref, run)


_CHILD = """
import os, signal, sys, threading
from pathlib import Path
from colson import training
from colson.config import TrainConfig, from_yaml

out, kind, n = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3])
die = lambda: os.kill(os.getpid(), signal.SIGKILL)
if kind == "time":  # n seconds after the imports
    timer = threading.Timer(n, die)
    timer.daemon = True
    timer.start()
elif kind in ("before", "after"):  # just before or after the n-th rename: a temp file, or a staged set, is left
    real_replace, count = os.replace, [0]

    def replace(src, dst):
        count[0] += 1
        if kind == "before" and count[0] == n:
            die()
        real_replace(src, dst)
        if kind == "after" and count[0] == n:
            die()

    os.replace = replace
run = out / "run"
resume = (run / "config.yaml").is_file()
cfg = training.load_run_config(run) if resume else from_yaml(out / "k.yaml", TrainConfig)
training.train(cfg, run, resume=resume, progress=False)
"""


def test_sigkill_at_random_moments_resumes_bit_exactly_and_leaves_no_temp_files(reference, tmp_path):
    (tmp_path / "k.yaml").write_text(to_yaml(K))
    src = str(Path(colson.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    run = tmp_path / "run"
    rng = np.random.default_rng(7)
    # Kills at the n-th rename always land while the run is unfinished (any start renames at least 8 files until
    # the last checkpoint); the first one leaves a temp file for sure. Then a kill on a timer; the last resume
    # runs here.
    moments = [("before", 2)] + [(kind, int(rng.integers(2, 9))) for kind in rng.choice(["before", "after"], 15)]
    moments += [("time", float(rng.uniform(1.0, 8.0))) for _ in range(4)]  # 20 in all
    kills, left = 0, []
    for kind, n in moments:
        rc = subprocess.run([sys.executable, "-c", _CHILD, str(tmp_path), kind, str(n)], env=env,
                            timeout=180).returncode
        assert rc in (0, -signal.SIGKILL), (kind, n, rc)
        kills += rc == -signal.SIGKILL
        left += [p.name for pattern in LEFTOVERS for p in run.glob(pattern)]
    assert kills >= 16, (kills, moments)
    assert any(name.endswith(".tmp") for name in left), left  # a kill left an orphan that a start removed
    training.train(training.load_run_config(run), run, resume=True, progress=False)
    _assert_same_run(reference[0], run)
