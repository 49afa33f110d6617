import json
import sys
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from colson import grid
from colson.cli import main
from colson.eval.metrics import CORE_KEYS

TWO_ORCA_CELLS = {"methods": ["orca"], "visibility": ["visible", "invisible"], "episodes": 3, "batch_size": 3}


def _names(g):
    return [c.name for c in g.cells]


def test_axes_expand_to_their_product_and_builtins_collapse_seeds_and_guidance():
    g = grid.parse_grid({"methods": ["orca", {"method": "QSM-A", "policy": "runs/a-seed{seed}/best.safetensors"}],
                         "seeds": [0, 1, 2], "human_models": ["orca", "sf"], "visibility": [True, "invisible"],
                         "humans": [5, 10], "guidance": [[], "wall:1 companion:0.5"]})
    by_method = {m: [c for c in g.cells if c.method == m] for m in ("orca", "QSM-A")}
    assert len(by_method["orca"]) == 2 * 2 * 2  # models x visibility x humans; one seed, no guidance
    assert all(c.seed is None and c.guidance == () for c in by_method["orca"])
    assert len(by_method["QSM-A"]) == 3 * 2 * 2 * 2 * 2
    c = next(c for c in by_method["QSM-A"] if c.seed == 2 and c.guidance)
    assert c.policy == "runs/a-seed2/best.safetensors" and c.eval_seed == 2
    assert c.guidance == ("wall:1", "companion:0.5")
    assert len(set(_names(g))) == len(g.cells)


def test_a_fixed_policy_takes_seeds_as_sampling_seeds_only():
    g = grid.parse_grid({"methods": [{"method": "QSM-A", "policy": "qsm-a"}], "seeds": [0, 1]})
    assert [(c.seed, c.eval_seed) for c in g.cells] == [(None, 0), (None, 1)]
    assert len(set(_names(g))) == 2
    assert "--train-seed" not in g.cells[0].command()
    assert grid._eval_spec(g.cells[0], g).train_seed is None  # the result takes the checkpoint's own seed


def test_the_guided_sampler_names_guided_cells_only():
    spec = {"methods": [{"method": "QSM-A", "policy": "qsm-a"}], "guidance": [[], ["wall:300"]]}
    compiled, torch_ = grid.parse_grid(spec), grid.parse_grid(spec | {"guided_sampler": "torch"})
    (plain, guided), (plain_t, guided_t) = compiled.cells, torch_.cells
    assert plain.guided_sampler is None and plain.name == plain_t.name  # no sampler touches an unguided cell
    assert (guided.guided_sampler, guided_t.guided_sampler) == ("compiled", "torch") and guided.name != guided_t.name
    assert "--guided-sampler torch" in guided_t.command() and "--guided-sampler" not in plain.command()
    assert grid._eval_spec(guided_t, torch_).guided_sampler == "torch"
    with pytest.raises(grid.GridError, match="grid key 'guided_sampler' must be one of compiled, torch; got 'jit'"):
        grid.parse_grid(spec | {"guided_sampler": "jit"})


def test_guidance_samples_name_best_of_n_guided_cells_only():
    spec = {"methods": [{"method": "QSM-A", "policy": "qsm-a"}], "guidance": [[], ["wall:300"]]}
    one, four = grid.parse_grid(spec), grid.parse_grid(spec | {"guidance_samples": 4})
    assert one.cells == grid.parse_grid(spec | {"guidance_samples": 1}).cells  # 1 is the default, names unchanged
    (plain, guided), (plain4, guided4) = one.cells, four.cells
    assert plain4.guidance_samples is None and plain4.name == plain.name
    assert guided4.guidance_samples == 4 and guided4.name != guided.name
    assert "--guidance-samples 4" in guided4.command() and "--guidance-samples" not in guided.command()
    assert grid._eval_spec(guided4, four).guidance_samples == 4
    with pytest.raises(grid.GridError, match="grid key 'guidance_samples' needs integers >= 1; got 0"):
        grid.parse_grid(spec | {"guidance_samples": 0})


def test_scenario_default_crowd_and_a_single_value_for_a_list():
    g = grid.parse_grid({"methods": "orca", "scenarios": ["corridor", "circle_crossing"]})
    assert [(c.scenario, c.humans) for c in g.cells] == [("corridor", 3), ("circle_crossing", 5)]


@pytest.mark.parametrize("spec, message", [
    ({"methods": ["orca"], "human_model": ["sf"]}, "unknown grid key(s) human_model for mode eval; allowed: mode, "
                                                   "methods, seeds, human_models"),
    ({"methods": ["orca"], "human_models": ["rvo"]}, "values from orca, sf; got 'rvo'"),
    ({"methods": ["orca"], "visibility": ["seen"]}, "visible, invisible"),
    ({"methods": ["orca"], "scenarios": ["maze"]}, "circle_crossing, square_crossing, corridor, companion"),
    ({"methods": ["orca"], "episodes": 600}, "500 cases"),
    ({"methods": ["orca"], "seeds": []}, "at least one value"),
    ({"methods": [{"name": "x", "policy": "orca"}]}, "keys method, policy"),
    ({"methods": ["runs/a/best.safetensors"]}, "needs a display name"),
    ({"methods": ["qsm_a"]}, "one of orca, constant_velocity, qsm-a, qsm-a-crowd, qsm, qsm-a-unicycle or a "
                             "checkpoint path ending in .safetensors; got 'qsm_a'"),
    ({"methods": [{"method": "A", "policy": "runs/a/best"}]}, "ending in .safetensors; got 'runs/a/best'"),
    ({"methods": ["qsm-a"], "guidance": [["walls"]]}, "wall, companion"),
    ({"methods": ["orca"], "guidance": [["wall"]]}, "no cells"),
    ({"seeds": [0]}, "needs 'methods'"),
    ({"mode": "sweep", "methods": ["orca"]}, "eval, train"),
    ({"mode": "train", "methods": ["qsm"], "visibility": ["visible"]}, "allowed: mode, methods, seeds, config, "
                                                                       "train_episodes, cpus_per_cell"),
    ({"mode": "train", "methods": ["dqn"]}, "qsm, qsm-a"),
])
def test_bad_specs_name_what_is_allowed(spec, message):
    with pytest.raises(grid.GridError) as info:
        grid.parse_grid(spec)
    assert message in str(info.value)


def test_names_are_deterministic_and_change_only_with_what_decides_the_result():
    g = grid.parse_grid(TWO_ORCA_CELLS)
    # a literal: the name must not depend on the process (no hash(), no dict order)
    assert _names(g) == ["orca_circle_crossing_orca_visible_n5_a02bf7d4",
                         "orca_circle_crossing_orca_invisible_n5_f46b9a72"]
    assert _names(grid.parse_grid({**TWO_ORCA_CELLS, "workers": 2, "batch_size": 1})) == _names(g)
    assert set(_names(grid.parse_grid({**TWO_ORCA_CELLS, "episodes": 4}))).isdisjoint(_names(g))


def test_train_cells_are_named_by_the_config_content(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("a: 1\n")
    one = grid.parse_grid({"mode": "train", "methods": ["qsm-a", "qsm"], "seeds": [0, 1], "config": str(cfg)})
    assert [(c.policy, c.seed) for c in one.cells] == [("qsm-a", 0), ("qsm-a", 1), ("qsm", 0), ("qsm", 1)]
    assert one.cells[0].command().startswith("colson train --algo qsm-a --seed 0 --config ")
    cfg.write_text("a: 2\n")
    two = grid.parse_grid({"mode": "train", "methods": ["qsm-a", "qsm"], "seeds": [0, 1], "config": str(cfg)})
    assert set(_names(one)).isdisjoint(_names(two))
    assert grid.result_path(one.cells[0], tmp_path).parent == tmp_path / "train"


def test_a_train_grid_takes_one_config_per_algorithm_and_the_preset_for_the_others(tmp_path):
    (tmp_path / "q.yaml").write_text("algo: qsm-a\n")
    (tmp_path / "b.yaml").write_text("algo: bc\n")
    g = grid.parse_grid({"mode": "train", "methods": ["qsm-a", "bc", "awac"], "config": {"qsm-a": "q.yaml",
                                                                                    "bc": "b.yaml"}},
                        base_dir=tmp_path)
    by_algo = {c.policy: c for c in g.cells}
    assert by_algo["qsm-a"].config == str(tmp_path / "q.yaml") and by_algo["bc"].config == str(tmp_path / "b.yaml")
    assert by_algo["awac"].config is None and "--config" not in by_algo["awac"].command()
    assert by_algo["qsm-a"].config_digest != by_algo["bc"].config_digest
    with pytest.raises(grid.GridError, match=r"config.*dipo not among the methods \(qsm-a, bc, awac\)"):
        grid.parse_grid({"mode": "train", "methods": ["qsm-a", "bc", "awac"], "config": {"dipo": "q.yaml"}},
                        base_dir=tmp_path)
    with pytest.raises(grid.GridError, match=r"config\.bc': no such file"):
        grid.parse_grid({"mode": "train", "methods": ["bc"], "config": {"bc": "missing.yaml"}}, base_dir=tmp_path)
    with pytest.raises(grid.GridError, match="must be a TrainConfig YAML path or a mapping"):
        grid.parse_grid({"mode": "train", "methods": ["bc"], "config": 3})


def test_an_edit_in_a_base_config_names_new_train_cells(tmp_path):
    (tmp_path / "base.yaml").write_text("base: qsm-a\nnum_episodes: 100\n")
    (tmp_path / "run.yaml").write_text("base: base.yaml\nseed: 3\n")
    spec = {"mode": "train", "methods": ["qsm-a"], "config": "run.yaml"}
    before = grid.parse_grid(spec, base_dir=tmp_path).cells[0]
    assert grid.parse_grid(spec, base_dir=tmp_path).cells[0].name == before.name
    (tmp_path / "base.yaml").write_text("base: qsm-a\nnum_episodes: 200\n")
    after = grid.parse_grid(spec, base_dir=tmp_path).cells[0]
    assert after.name != before.name and after.config == before.config
    (tmp_path / "base.yaml").write_text("base: run.yaml\n")
    with pytest.raises(grid.GridError, match="config': config files name each other as base in a cycle"):
        grid.parse_grid(spec, base_dir=tmp_path)


def test_train_cells_write_a_summary_and_a_training_curve_and_resume_a_started_run(tmp_path, monkeypatch):
    from colson import api

    calls = []

    def fake_train(algo, config_path=None, seed=0, episodes=None, out=None, resume_dir=None, progress=True):
        calls.append((algo, seed, episodes, resume_dir))
        out.mkdir(parents=True, exist_ok=True)
        (out / "progress.csv").write_text("episodes,success_rate\n8,0.5\n")
        (out / "best.safetensors").write_bytes(b"")
        return out / "best.safetensors"

    monkeypatch.setattr(api, "train", fake_train)
    g = grid.parse_grid({"mode": "train", "methods": "qsm-a", "seeds": [0, 1], "train_episodes": 8})
    run1 = grid.train_run_dir(g.cells[1], tmp_path)
    assert run1 == tmp_path / "runs" / "qsm-a-seed1"
    run1.mkdir(parents=True)
    (run1 / "last.safetensors").write_bytes(b"")  # an interrupted run
    summary = grid.run_grid(g, tmp_path, local=True, echo=lambda s: None)
    assert not summary.failed
    assert calls == [("qsm-a", 0, 8, None), ("qsm-a", 1, 8, run1)]
    for cell in g.cells:
        res = json.loads((tmp_path / "train" / f"{cell.name}.json").read_text())
        assert res["policy"].endswith("best.safetensors") and res["command"] == cell.command(tmp_path)
        assert f"--out {grid.train_run_dir(cell, tmp_path)}" in res["command"]
        assert (tmp_path / f"{cell.name}.csv").read_text().startswith("episodes,success_rate")
    assert not list(tmp_path.glob("*.json"))  # the top level stays eval results only, for colson report

    def interrupted(algo, out=None, **kw):
        return out / "last.safetensors"  # what training returns when stopped by a signal

    monkeypatch.setattr(api, "train", interrupted)
    g = grid.parse_grid({"mode": "train", "methods": "qsm", "seeds": 0})
    summary = grid.run_grid(g, tmp_path, local=True, echo=lambda s: None)
    assert "interrupted" in summary.failed[g.cells[0].name] and not grid.result_path(g.cells[0], tmp_path).exists()


def test_resume_runs_only_the_cells_without_a_result(tmp_path, monkeypatch):
    g = grid.parse_grid({**TWO_ORCA_CELLS, "human_models": ["orca", "sf"]})
    done = g.cells[1]
    grid.result_path(done, tmp_path).write_text("{}")
    calls = []

    def fake_run_cell(cell, grid_, out_dir):
        calls.append(cell.name)
        if cell is g.cells[2]:
            raise RuntimeError("boom")
        return {"success_rate": 1.0, "config": {}}

    monkeypatch.setattr(grid, "run_cell", fake_run_cell)
    lines = []
    summary = grid.run_grid(g, tmp_path, local=True, echo=lines.append)
    assert calls == [g.cells[0].name, g.cells[2].name, g.cells[3].name]
    assert summary.skipped == [done.name] and list(summary.failed) == [g.cells[2].name]
    assert "RuntimeError: boom" in (tmp_path / "errors" / f"{g.cells[2].name}.txt").read_text()
    assert not grid.result_path(g.cells[2], tmp_path).exists() and len(lines) == 3
    text = grid.format_summary(g, summary)
    assert "4 cells, 2 run, 1 skipped (result present), 1 failed" in text and "boom" in text
    calls.clear()
    monkeypatch.setattr(grid, "run_cell", lambda c, g_, o: calls.append(c.name) or {"config": {}})
    summary = grid.run_grid(g, tmp_path, local=True, echo=lines.append)
    assert calls == [g.cells[2].name] and not summary.failed  # only the failed cell is retried
    assert not (tmp_path / "errors" / f"{g.cells[2].name}.txt").exists()


def test_local_cli_grid_writes_results_resumes_and_feeds_report(tmp_path):
    spec = tmp_path / "two.yaml"
    spec.write_text(yaml.safe_dump(TWO_ORCA_CELLS))
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["grid", str(spec), "--out", str(out), "--local"])
    assert res.exit_code == 0, res.output
    assert "2 cells, 2 run, 0 skipped" in res.output and f"colson report {out}" in res.output
    files = sorted(out.glob("*.json"))
    assert [f.stem for f in files] == sorted(_names(grid.parse_grid(TWO_ORCA_CELLS)))
    data = {f.stem: json.loads(f.read_text()) for f in files}
    for d in data.values():
        assert set(CORE_KEYS) <= set(d) and d["episodes"] == 3 and d["config"]["method"] == "orca"
        assert d["config"]["command"].startswith("colson eval --policy orca")
    assert sorted(d["config"]["visible"] for d in data.values()) == [False, True]
    res = CliRunner().invoke(main, ["grid", str(spec), "--out", str(out), "--local"])
    assert res.exit_code == 0 and "2 cells, 0 run, 2 skipped" in res.output
    assert json.loads(files[0].read_text()) == data[files[0].stem]  # untouched
    res = CliRunner().invoke(main, ["report", str(out)])
    assert res.exit_code == 0, res.output


def test_a_grid_over_sampling_seeds_of_a_shipped_policy_feeds_report(tmp_path):
    spec = tmp_path / "sampling.yaml"
    spec.write_text(yaml.safe_dump({"methods": ["qsm-a"], "seeds": [0, 1], "episodes": 2}))
    out = tmp_path / "out"
    res = CliRunner().invoke(main, ["grid", str(spec), "--out", str(out), "--local"])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, ["report", str(out)])  # both runs carry the checkpoint's own training seed
    assert res.exit_code == 0, res.output
    assert "sampling seeds 0, 1 pooled" in (out / "report" / "table1_orca_circle.md").read_text()


def test_cell_result_equals_colson_eval(tmp_path):
    cell = grid.parse_grid(TWO_ORCA_CELLS).cells[1]
    out = tmp_path / "eval.json"
    res = CliRunner().invoke(main, [*cell.command().split()[1:], "--json", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    mine = grid.run_cell(cell, grid.parse_grid(TWO_ORCA_CELLS), str(tmp_path))
    ref = json.loads(out.read_text())
    assert {k: mine[k] for k in CORE_KEYS if k != "episodes_per_s"} == \
        {k: ref[k] for k in CORE_KEYS if k != "episodes_per_s"}


def test_without_ray_the_error_names_the_extra_and_local(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(grid.GridError, match=r"pip install -e '\.\[grid\]'.*--local"):
        grid.run_grid(grid.parse_grid(TWO_ORCA_CELLS), tmp_path)
    spec = tmp_path / "two.json"
    spec.write_text(json.dumps(TWO_ORCA_CELLS))
    res = CliRunner().invoke(main, ["grid", str(spec), "--out", str(tmp_path / "o")])
    assert res.exit_code != 0 and "colson-nav[grid]" in res.output


def test_ray_grid_matches_the_local_run(tmp_path):
    pytest.importorskip("ray")
    g = grid.parse_grid(TWO_ORCA_CELLS)
    grid.run_grid(g, tmp_path / "local", local=True, echo=lambda s: None)
    summary = grid.run_grid(g, tmp_path / "ray", num_cpus=1, echo=lambda s: None)
    assert not summary.failed and sorted(summary.ran) == sorted(_names(g))
    for name in _names(g):
        a, b = (json.loads((tmp_path / d / f"{name}.json").read_text()) for d in ("local", "ray"))
        assert {k: a[k] for k in CORE_KEYS if k != "episodes_per_s"} == \
            {k: b[k] for k in CORE_KEYS if k != "episodes_per_s"}
        assert a["config"] == b["config"]


def test_an_address_nobody_listens_on_fails_fast_with_what_to_do(tmp_path):
    import socket

    with socket.socket() as s:  # a port that was free a moment ago: nothing listens there
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(grid.GridError, match=f"no Ray cluster answers at 127.0.0.1:{port}.*ray start --head"):
        grid.check_address(f"127.0.0.1:{port}", timeout=2.0)
    with pytest.raises(grid.GridError, match="address must be auto or HOST:PORT"):
        grid.check_address("headnode")
    grid.check_address("auto")  # left to Ray
    with socket.socket() as s:  # something listening passes
        s.bind(("127.0.0.1", 0))
        s.listen()
        grid.check_address(f"127.0.0.1:{s.getsockname()[1]}")
    spec = tmp_path / "g.yaml"
    spec.write_text("methods: [orca]\nepisodes: 1\n")
    r = CliRunner().invoke(main, ["grid", str(spec), "--out", str(tmp_path / "o"), "--address", f"127.0.0.1:{port}"])
    assert r.exit_code != 0 and "no Ray cluster answers" in r.output


@pytest.mark.parametrize("path", sorted(Path(__file__).resolve().parents[1].glob("configs/grid-*.yaml")),
                         ids=lambda p: p.name)
def test_shipped_grid_specs_load(path):
    g = grid.load_grid(path)
    assert g.cells and len({c.name for c in g.cells}) == len(g.cells)


def test_eval_cells_take_each_policys_own_kinematics_unless_the_spec_sets_them():
    from colson.grid import GridError, _eval_spec, parse_grid

    grid = parse_grid({"methods": ["qsm-a", "qsm-a-unicycle", "orca"], "episodes": 2})
    assert [(c.policy, c.kinematics, _eval_spec(c, grid).sim.kinematics) for c in grid.cells] == [
        ("qsm-a", None, "holonomic"), ("qsm-a-unicycle", None, "unicycle"), ("orca", None, "holonomic")]
    (cell,) = parse_grid({"methods": ["orca"], "kinematics": "unicycle", "episodes": 2}).cells
    assert _eval_spec(cell, grid).sim.kinematics == "unicycle" and "--kinematics unicycle" in cell.command()
    with pytest.raises(GridError, match="grid key 'kinematics' must hold values from holonomic, unicycle"):
        parse_grid({"methods": ["orca"], "kinematics": "car"})
