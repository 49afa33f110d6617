import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from colson.cli import main
from colson.eval.metrics import CORE_KEYS


def test_eval_orca_writes_json_with_required_keys(tmp_path):
    out = tmp_path / "r.json"
    res = CliRunner().invoke(main, ["eval", "--policy", "orca", "--episodes", "20", "--invisible", "--json", str(out),
                                    "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "success_rate" in res.output and "episodes_per_s" in res.output
    data = json.loads(out.read_text())
    assert set(CORE_KEYS) <= set(data)
    assert data["episodes"] == 20 and data["config"]["visible"] is False
    assert 0 <= data["success_rate"] <= 1


def test_eval_workers_match_serial(tmp_path):
    outs = []
    for w in ("1", "2"):
        p = tmp_path / f"w{w}.json"
        res = CliRunner().invoke(main, ["eval", "--policy", "orca", "--episodes", "16", "--human-model", "sf",
                                        "--workers", w, "--json", str(p), "--no-progress"])
        assert res.exit_code == 0, res.output
        d = json.loads(p.read_text())
        outs.append({k: d[k] for k in CORE_KEYS if k != "episodes_per_s"})
    assert outs[0] == outs[1]


def test_bad_arguments_exit_nonzero_with_clear_message():
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--human-model", "rvo"])
    assert r.exit_code != 0 and "orca" in r.output and "sf" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--episodes", "600"])
    assert r.exit_code != 0 and "--episodes (episodes) must be at most 500 (split 'test' has 500 cases)" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--first-case", "490", "--episodes", "20"])
    assert r.exit_code != 0 and "at most 10 (cases 490..499 of split 'test'); got 20" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--first-case", "500"])
    assert r.exit_code != 0 and "--first-case (first_case) must be an integer from 0 to 499" in r.output
    r = CliRunner().invoke(main, ["run", "--episodes", "501"])  # run has no --first-case to name
    assert r.exit_code != 0 and "--episodes (episodes) must be at most 500" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--humans", "-1"])
    assert r.exit_code != 0 and "--humans (num_humans) must be" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--guidance", "wall"])
    assert r.exit_code != 0 and "diffusion policies" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--scenario", "corridor", "--corridor-width", "0"])
    assert r.exit_code != 0 and "corridor_width" in r.output


def test_corridor_options_set_the_scenario(tmp_path):
    layouts = []
    for width, offset in (("3.0", "0"), ("5.0", "-1.5")):
        p = tmp_path / f"c{width}.json"
        res = CliRunner().invoke(main, ["eval", "--policy", "orca", "--scenario", "corridor", "--corridor-width", width,
                                        "--corridor-offset", offset, "--episodes", "2", "--json", str(p),
                                        "--no-progress"])
        assert res.exit_code == 0, res.output
        sim = json.loads(p.read_text())["config"]["sim"]
        layouts.append((sim["corridor_width"], sim["corridor_offset"]))
    assert layouts == [(3.0, 0.0), (5.0, -1.5)]
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--scenario", "corridor", "--corridor-width", "3.0"])
    assert r.exit_code != 0 and "--corridor-offset (corridor_offset) must lie strictly between -1.2 and 1.2" in r.output


def test_report_on_malformed_results_dir_fails_clearly(tmp_path):
    r = CliRunner().invoke(main, ["report", str(tmp_path / "missing")])
    assert r.exit_code != 0 and "missing" in r.output
    (tmp_path / "bad.json").write_text('{"episodes": 3}')
    r = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert r.exit_code != 0 and "bad.json" in r.output


def test_report_regenerates_orca_rows(tmp_path):
    for vis in ("--visible", "--invisible"):
        res = CliRunner().invoke(main, ["eval", "--policy", "orca", "--method", "ORCA", vis, "--episodes", "50",
                                        "--no-progress", "--json", str(tmp_path / f"orca{vis}.json")])
        assert res.exit_code == 0, res.output
    r = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert r.exit_code == 0, r.output
    table = (tmp_path / "report" / "table1_orca_circle.md").read_text()
    assert "| ORCA | 100.00 ± 0.00 |" in table


def test_unknown_policy_lists_names():
    r = CliRunner().invoke(main, ["eval", "--policy", "no-such-policy", "--episodes", "2"])
    assert r.exit_code != 0 and all(name in r.output for name in ("qsm-a", "orca", "constant_velocity"))


def _refused(args, *expected):
    r = CliRunner().invoke(main, args)
    assert r.exit_code != 0 and r.exception is not None and isinstance(r.exception, SystemExit), r.output
    assert "Traceback" not in r.output and all(e in r.output for e in expected), r.output
    return r


def test_bad_files_and_output_paths_are_refused_before_any_work(tmp_path):
    fake = tmp_path / "fake.safetensors"
    fake.write_text("hello")
    _refused(["eval", "--policy", str(fake), "--episodes", "1"], "fake")  # no sidecar
    (tmp_path / "fake.json").write_text('{"format_version": 1, "state": {}}')
    _refused(["eval", "--policy", str(fake), "--episodes", "1"], "not a readable colson checkpoint")
    afile = tmp_path / "afile"
    afile.write_text("")
    _refused(["eval", "--policy", "orca", "--episodes", "1", "--json", str(afile / "x.json")],
             "--json", "is a file, not a folder")
    _refused(["run", "--episodes", "1", "--out", str(afile / "sub")], "--out", "is a file, not a folder")
    _refused(["render", "--policy", "orca", "--out", str(afile / "x.png")], "--out", "is a file")
    m = tmp_path / "m.json"
    _refused(["eval", "--policy", "orca", "--episodes", "1", "--json", str(m), "--render", str(tmp_path / "r.txt")],
             "--render", ".png, .svg, .pdf")
    assert not m.exists()  # refused before the episodes ran, so nothing was written
    _refused(["render", "--policy", "qsm-a", "--compare", "--guidance", "wall", "--out", str(tmp_path / "c.gif")],
             "--out", ".png, .svg, .pdf")
    _refused(["eval", "--policy", "qsm-a", "--episodes", "1", "--guidance", "wall:"], "wall:1.5")
    _refused(["eval", "--policy", "orca", "--episodes", "1", "--scenario", "companion", "--humans", "0"],
             "companion scenario")
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    _refused(["train", "--config", str(empty), "--out", str(tmp_path / "run")], "empty.yaml is empty")
    _refused(["train", "--resume", str(tmp_path / "run"), "--seed", "3"], "leave out --seed")
    _refused(["train", "--resume", str(tmp_path / "run"), "learner.tau=0.1"], "leave out KEY=VALUE overrides")
    _refused(["train", "--out", str(tmp_path / "run"), "learner.tau=2"], "learner.tau must be in (0, 1]")
    _refused(["train", "--out", str(tmp_path / "run"), "tau"], "override 'tau' must be KEY=VALUE")
    _refused(["grid", str(empty), "--num-cpus", "0"], "--num-cpus")


def test_results_carry_the_training_seed_of_the_policy(tmp_path):
    from colson.policy import load_policy

    seeds = []
    for extra in ([], ["--train-seed", "7"]):
        out = tmp_path / "r.json"
        res = CliRunner().invoke(main, ["eval", "--policy", "qsm", "--episodes", "2", "--json", str(out),
                                        "--no-progress", *extra])
        assert res.exit_code == 0, res.output
        seeds.append(json.loads(out.read_text())["config"]["seed"])
    assert seeds == [load_policy("qsm").config.seed, 7]


def test_train_names_the_algorithms_and_refuses_a_config_of_another(tmp_path):
    r = CliRunner().invoke(main, ["train", "--algo", "sac", "--out", str(tmp_path / "run")])
    assert r.exit_code != 0 and all(a in r.output for a in ("qsm-a", "dipo", "awac"))
    config = str(Path(__file__).resolve().parents[1] / "configs" / "qsm-a-cpu.yaml")
    r = CliRunner().invoke(main, ["train", "--algo", "awac", "--config", config, "--out", str(tmp_path / "run")])
    assert r.exit_code != 0 and "is for algo 'qsm-a', not 'awac'" in r.output
    assert not (tmp_path / "run").exists()


def test_guided_sampler_option_of_eval_and_render(tmp_path):
    out = tmp_path / "g.json"
    res = CliRunner().invoke(main, ["eval", "--scenario", "corridor", "--guidance", "wall:300", "--episodes", "2",
                                    "--guided-sampler", "torch", "--json", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["config"]["guided_sampler"] == "torch"
    res = CliRunner().invoke(main, ["render", "--scenario", "corridor", "--guidance", "wall:300", "--compare",
                                    "--guided-sampler", "compiled", "--out", str(tmp_path / "c.png")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "c.png").stat().st_size > 0
    res = CliRunner().invoke(main, ["eval", "--guidance", "wall:300", "--guided-sampler", "jit"])
    assert res.exit_code != 0 and "compiled" in res.output and "torch" in res.output


def test_guidance_samples_option_of_eval_and_render(tmp_path):
    out = tmp_path / "g.json"
    res = CliRunner().invoke(main, ["eval", "--scenario", "corridor", "--guidance", "wall:300", "--episodes", "2",
                                    "--guidance-samples", "3", "--json", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert json.loads(out.read_text())["config"]["guidance_samples"] == 3
    res = CliRunner().invoke(main, ["render", "--scenario", "corridor", "--guidance", "wall:300",
                                    "--guidance-samples", "2", "--out", str(tmp_path / "c.png")])
    assert res.exit_code == 0, res.output
    for cmd in (["eval", "--episodes", "2"], ["render", "--out", str(tmp_path / "d.png")]):
        res = CliRunner().invoke(main, [*cmd, "--guidance", "wall:300", "--guidance-samples", "0"])
        assert res.exit_code != 0
        assert "--guidance-samples (guidance_samples) must be an integer >= 1; got 0" in res.output
    res = CliRunner().invoke(main, ["eval", "--episodes", "2", "--guidance-samples", "4"])
    assert res.exit_code != 0 and "--guidance-samples (guidance_samples) ranks guided chains" in res.output


def test_unwritable_outputs_are_refused_before_any_work(tmp_path):
    long = "x" * 250 + ".json"
    for args, expected in (
            (["eval", "--policy", "orca", "--episodes", "1", "--json", "/proc/x.json"],
             ("--json /proc/x.json: cannot write in /proc",)),
            (["eval", "--policy", "orca", "--episodes", "1", "--json", ""], ("--json must name a file",)),
            (["eval", "--policy", "orca", "--episodes", "1", "--csv", str(tmp_path / long)],
             ("--csv: a file or folder name may have at most 241 bytes", "has 255")),
            (["render", "--policy", "orca", "--out", "/proc/x.png"], ("--out /proc/x.png: cannot write in /proc",)),
            (["render", "--policy", "orca", "--out", str(tmp_path / ("y" * 300) / "x.png")],
             ("at most 255 bytes", "has 300")),
            (["run", "--episodes", "1", "--out", "/proc/x"], ("--out /proc/x: cannot write in /proc",)),
            (["run", "--episodes", "1", "--out", ""], ("--out must name a folder",)),
            (["report", str(tmp_path), "--out", "/proc/r"], ("--out /proc/r: cannot write in /proc",)),
            (["train", "--out", "/proc/run", "--episodes", "1"], ("--out /proc/run: cannot write in /proc",))):
        r = _refused(args, *expected)
        assert "success_rate" not in r.output and len(r.output.strip().splitlines()) == 1, r.output
    assert list(tmp_path.iterdir()) == []  # and nothing was left behind, probe files included


def test_eval_prints_the_table_before_writing_and_a_failed_write_names_the_file(tmp_path, monkeypatch):
    import errno

    from colson import api

    def full_disk(path, obj):
        raise OSError(errno.ENOSPC, "No space left on device", str(Path(path).parent / ".r.json.abc123.tmp"))

    monkeypatch.setattr(api, "atomic_write_json", full_disk)
    out = tmp_path / "r.json"
    r = _refused(["eval", "--policy", "orca", "--episodes", "1", "--json", str(out), "--no-progress"],
                 f"Error: {out}: No space left on device")
    assert "success_rate" in r.output and r.output.index("success_rate") < r.output.index("Error")
    assert ".tmp" not in r.output


def test_misleading_messages_name_the_option_the_user_gave(tmp_path):
    png = str(tmp_path / "x.png")
    _refused(["eval", "--policy", "orca", "--scenario", "corridor", "--corridor-width", "0.5"],
             "--corridor-width (corridor_width) must be more than 0.6 m (2 * robot_radius) in the corridor scenario: "
             "the corridor is too narrow for the robot; got 0.5")
    _refused(["eval", "--policy", "orca", "--seed", "-1", "--episodes", "1"],
             "--seed (seed) must be an integer in 0..4294967295; got -1")
    _refused(["render", "--policy", "orca", "--seed", "-1", "--out", png], "--seed (seed) must be an integer in")
    _refused(["train", "--seed", "-1", "--out", str(tmp_path / "run")],
             "--seed (seed) must be an integer in 0..4294967295; got -1")
    _refused(["eval", "--policy", "orca", "--train-seed", "-2", "--episodes", "1"], "--train-seed (train_seed)")
    _refused(["render", "--policy", "orca", "--case", "500", "--out", png],
             "--case (case) must be an integer from 0 to 499")
    _refused(["eval", "--policy", "", "--episodes", "1"], "--policy (policy) must be a non-empty string")
    for scenario in ("circle_crossing", "square_crossing", "companion"):
        for option in ("--corridor-width", "--corridor-offset"):
            _refused(["eval", "--policy", "orca", "--scenario", scenario, option, "1.0", "--episodes", "1"],
                     f"{option} applies only to the scenarios with a corridor (corridor, corridor_companion); "
                     f"got --scenario {scenario}")
    _refused(["render", "--policy", "orca", "--corridor-offset", "0", "--out", png], "applies only")
    assert list(tmp_path.iterdir()) == []


def test_a_bare_guidance_term_takes_the_policys_tuned_weight(tmp_path):
    from colson import api

    assert api.guidance_weights("qsm-a") == {"wall": 300.0, "companion": 60.0}  # its sidecar's guidance_weights
    assert api.guidance_weights("qsm") == {} and api.guidance_weights("orca") == {}
    assert api.fill_guidance_weights(("wall", "companion:5"), "qsm-a") == ("wall:300", "companion:5")
    results = []
    for term in ("wall", "wall:300"):
        out = tmp_path / f"{term.replace(':', '-')}.json"
        res = CliRunner().invoke(main, ["eval", "--scenario", "corridor", "--guidance", term, "--episodes", "2",
                                        "--json", str(out), "--no-progress"])
        assert res.exit_code == 0, res.output
        results.append(json.loads(out.read_text()))
    bare, explicit = results
    assert bare["config"]["guidance"] == explicit["config"]["guidance"] == "wall:300"  # recorded as it ran
    assert bare["records"] == explicit["records"]


def test_options_that_cannot_apply_are_refused_before_any_episode(tmp_path):
    png = str(tmp_path / "x.png")
    _refused(["eval", "--policy", "qsm", "--scenario", "corridor", "--guidance", "wall", "--episodes", "1"],
             "guidance 'wall' has no weight and policy 'qsm' carries no tuned wall weight", "wall:WEIGHT")
    _refused(["render", "--policy", "qsm", "--scenario", "companion", "--guidance", "companion", "--out", png],
             "no tuned companion weight", "companion:WEIGHT")
    for scenario in ("circle_crossing", "square_crossing", "companion"):
        _refused(["eval", "--scenario", scenario, "--guidance", "wall:300", "--episodes", "1"],
                 f"guidance wall needs walls, which only the corridor and corridor_companion scenarios have; got "
                 f"scenario {scenario}")
    for scenario in ("circle_crossing", "square_crossing", "corridor"):
        _refused(["eval", "--scenario", scenario, "--guidance", "companion", "--episodes", "1"],
                 "guidance companion needs a companion target", f"got scenario {scenario}")
    _refused(["render", "--guidance", "wall", "--out", png], "guidance wall needs walls")
    _refused(["eval", "--kinematics", "unicycle", "--episodes", "1"],
             "kinematics must be holonomic for 'qsm-a-crowd', which was trained with it", "got unicycle")
    _refused(["render", "--policy", "qsm", "--kinematics", "unicycle", "--out", png], "kinematics must be holonomic")
    assert list(tmp_path.iterdir()) == []
    res = CliRunner().invoke(main, ["eval", "--policy", "orca", "--kinematics", "unicycle", "--episodes", "1",
                                    "--no-progress"])  # a rollout policy drives either robot
    assert res.exit_code == 0, res.output


def test_device_option(monkeypatch):
    import torch

    from colson import api

    for cmd in (["eval", "--policy", "orca", "--episodes", "1"], ["run", "--episodes", "1"], ["train"]):
        r = CliRunner().invoke(main, [*cmd, "--device", "gpu"])
        assert r.exit_code != 0 and all(d in r.output for d in ("cpu", "cuda", "auto")), r.output
        if not torch.cuda.is_available():
            _refused([*cmd, "--device", "cuda"], "--device (device) must be cpu or auto here",
                     "sees no CUDA device", "got 'cuda'")
    res = CliRunner().invoke(main, ["eval", "--policy", "orca", "--episodes", "1", "--device", "auto",
                                    "--no-progress"])
    assert res.exit_code == 0, res.output
    assert api.resolve_device("cpu", "train") == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)  # as on a machine with a GPU
    for command in ("eval", "run", "train"):
        assert api.resolve_device("auto", command) == "cpu"  # CUDA_COMMANDS is empty for now
        with pytest.raises(ValueError, match=f"device must be cpu or auto for colson {command}, which runs on the "
                                             f"CPU only"):
            api.resolve_device("cuda", command)
    help_ = CliRunner().invoke(main, ["eval", "--help"]).output
    assert "--device" in help_ and "on the CPU" in help_


def test_result_files_honour_the_umask(tmp_path):
    import os

    for mask in (0o027, 0o002):
        old = os.umask(mask)
        try:
            out = tmp_path / f"m{mask:o}"
            res = CliRunner().invoke(main, ["eval", "--policy", "orca", "--episodes", "1", "--no-progress", "--json",
                                            str(out / "r.json"), "--csv", str(out / "r.csv"), "--render",
                                            str(out / "r.png")])
            assert res.exit_code == 0, res.output
        finally:
            os.umask(old)
        for name in ("r.json", "r.csv", "r.png"):
            assert (out / name).stat().st_mode & 0o777 == 0o666 & ~mask, (name, oct(mask))


def test_train_keeps_the_config_seed_unless_given(tmp_path, monkeypatch):
    from colson import training

    seen = {}

    def fake_train(cfg, run, **_):
        seen["seed"], seen["run"] = cfg.seed, Path(run)
        return Path(run) / "best.safetensors"

    monkeypatch.setattr(training, "train", fake_train)
    config = tmp_path / "seeded.yaml"
    config.write_text("base: qsm-a\nseed: 5\n")
    monkeypatch.chdir(tmp_path)
    for extra, seed in (([], 5), (["--seed", "7"], 7)):
        r = CliRunner().invoke(main, ["train", "--config", str(config), "--no-progress", *extra])
        assert r.exit_code == 0, r.output
        assert seen["seed"] == seed and seen["run"] == Path("runs") / f"qsm-a-seed{seed}"
    r = CliRunner().invoke(main, ["train", "--algo", "bc", "--no-progress"])
    assert r.exit_code == 0 and seen["seed"] == 0  # a preset's seed
