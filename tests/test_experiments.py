import json
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from colson import experiments
from colson.cli import main
from colson.grid import GridError, result_path

ROOT = Path(__file__).resolve().parents[1]


def _sweep(guidance, **extra):
    return {"name": "sweep", "methods": ["qsm-a"], "scenarios": ["corridor"], "guidance": guidance,
            "split": "val", "episodes": 3, **extra}


def _fake_results(grid, folder: Path, metrics_of):
    """A result file per cell with the metrics metrics_of(cell) gives (selection reads only the aggregates)."""
    folder.mkdir(parents=True, exist_ok=True)
    for cell in grid.cells:
        result_path(cell, folder).write_text(json.dumps(metrics_of(cell)))


def test_selection_takes_the_best_admissible_candidate_and_later_stages_use_it(tmp_path):
    stages = experiments.parse_experiment({"stages": [
        _sweep([["wall:10"], ["wall:30"], ["wall:100"]], human_models=["orca", "sf"]),
        {"name": "wall", "select": "sweep", "by": "guidance", "at_least": {"success_rate": 0.5},
         "rank": ["success_rate", "-nav_time"]},
        {"name": "test", "methods": ["qsm-a"], "scenarios": ["corridor"], "guidance": [[], ["{wall}"]],
         "episodes": 5},
    ]}).stages
    grid = experiments.expand(stages[0], tmp_path, {})
    assert len(grid.cells) == 6  # 3 weights x 2 pedestrian models: a candidate averages over the models
    table = {("wall:10", "orca"): (0.9, 9.0), ("wall:10", "sf"): (0.3, 9.0),  # mean 0.6: admissible
             ("wall:30", "orca"): (0.8, 9.0), ("wall:30", "sf"): (0.8, 8.0),  # mean 0.8, 8.5 s
             ("wall:100", "orca"): (0.8, 8.0), ("wall:100", "sf"): (0.8, 8.0)}  # mean 0.8, 8.0 s: chosen
    _fake_results(grid, tmp_path / "sweep", lambda c: dict(zip(("success_rate", "nav_time"),
                                                               table[c.guidance[0], c.human_model])))
    record = experiments.select(stages[1].selection, [(grid, tmp_path / "sweep")])
    assert record["chosen"] == {"guidance": ["wall:100"]}
    assert [c["admissible"] for c in record["candidates"]] == [True, True, True]
    test = experiments.expand(stages[2], tmp_path, {"wall": record})
    assert [c.guidance for c in test.cells] == [(), ("wall:100",)]

    tie = experiments.Selection("w", "sweep", "guidance", {}, {}, ("success_rate",))  # 0.8 twice: first listed
    assert experiments.select(tie, [(grid, tmp_path / "sweep")])["chosen"] == {"guidance": ["wall:30"]}
    none = experiments.Selection("w", "sweep", "guidance", {"success_rate": 0.95}, {}, ("success_rate",))
    with pytest.raises(GridError, match="no candidate of stage sweep meets"):
        experiments.select(none, [(grid, tmp_path / "sweep")])
    unknown = experiments.Selection("w", "sweep", "guidance", {}, {}, ("speed",))
    with pytest.raises(GridError, match="'speed' is neither a metric"):
        experiments.select(unknown, [(grid, tmp_path / "sweep")])


def test_a_layout_selection_ranks_on_the_candidates_fields(tmp_path):
    stages = experiments.parse_experiment({"stages": [
        _sweep([[]], corridor_widths=[5.0, 6.0], corridor_clearances=[0.5, 1.0]),
        {"name": "layout", "select": "sweep", "by": "layout", "at_most": {"success_rate": 0.1},
         "rank": ["corridor_width", "corridor_clearance"]},
        {"name": "test", "methods": ["qsm-a"], "scenarios": ["corridor"], "episodes": 5,
         "corridor_widths": ["{layout.corridor_width}"], "corridor_clearances": ["{layout.corridor_clearance}"]},
    ]}).stages
    grid = experiments.expand(stages[0], tmp_path, {})
    assert [(c.corridor_width, c.corridor_offset) for c in grid.cells] == [(5.0, 1.7), (5.0, 1.2), (6.0, 2.2),
                                                                           (6.0, 1.7)]
    passes = {(6.0, 2.2): 0.05, (6.0, 1.7): 0.4, (5.0, 1.7): 0.0, (5.0, 1.2): 0.02}  # 6 m, 1 m clear passes
    _fake_results(grid, tmp_path / "sweep", lambda c: {"success_rate": passes[c.corridor_width, c.corridor_offset]})
    record = experiments.select(stages[1].selection, [(grid, tmp_path / "sweep")])
    assert record["chosen"] == {"corridor_width": 6.0, "corridor_clearance": 0.5}
    (cell,) = experiments.expand(stages[2], tmp_path, {"layout": record}).cells
    assert (cell.corridor_width, cell.corridor_offset) == (6.0, 2.2)
    assert "--corridor-width 6 --corridor-offset 2.2" in cell.command()
    with pytest.raises(GridError, match="used field by field"):
        experiments.expand(experiments.Stage("t", {"methods": ["qsm-a"], "corridor_widths": ["{layout}"]}),
                           tmp_path, {"layout": record})


@pytest.mark.parametrize("stages, message", [
    ([{"name": "a", "methods": ["orca"], "guidance": [["{b}"]]}], "refers to {b}, which is not an earlier"),
    ([_sweep([[]]), {"name": "s", "select": "nope", "by": "guidance", "rank": ["success_rate"]}],
     "'select' must name earlier eval stages"),
    ([_sweep([[]]), {"name": "s", "select": "sweep", "by": "seed", "rank": ["success_rate"]}],
     "'by' must be one of guidance, policy, layout"),
    ([_sweep([[]]), {"name": "s", "select": "sweep", "by": "guidance"}], "'rank' lists the metrics"),
    ([_sweep([[]]), {"name": "s", "select": "sweep", "by": "guidance", "rank": "x", "top": 1}],
     "unknown key\\(s\\) top"),
    ([_sweep([[]]), _sweep([[]])], "names must be unique"),
    ([{"methods": ["orca"]}], "a mapping with a 'name'"),
    ([], "at least one stage"),
    ({"report": ["nope"]}, "'report' lists eval stages of this experiment; 'nope' is not one"),
])
def test_bad_experiment_specs_are_refused_with_the_reason(stages, message):
    spec = {"stages": [_sweep([[]])], **stages} if isinstance(stages, dict) else {"stages": stages}
    with pytest.raises(GridError, match=message):
        experiments.parse_experiment(spec)


def test_an_experiment_runs_its_stages_resumes_and_reuses_its_selection(tmp_path):
    spec = {"stages": [
        {"name": "sweep", "methods": ["orca"], "scenarios": ["corridor"], "corridor_widths": [4.0, 6.0],
         "split": "val", "episodes": 2},
        {"name": "widest", "select": "sweep", "by": "layout", "rank": ["corridor_width"]},
        {"name": "test", "methods": ["orca"], "scenarios": ["corridor"], "episodes": 2,
         "corridor_widths": ["{widest.corridor_width}"]},
    ], "report": ["test"]}
    path = tmp_path / "exp.yaml"
    path.write_text(yaml.safe_dump(spec))
    out = tmp_path / "exp"
    assert experiments.default_out(path) == out
    runner = CliRunner()
    dry = runner.invoke(main, ["grid", str(path), "--dry-run"])
    assert dry.exit_code == 0, dry.output
    assert "stage widest: selection by layout among the cells of sweep, not made yet" in dry.output
    assert "cells shown with the first candidate of widest" in dry.output
    first = runner.invoke(main, ["grid", str(path), "--local"])
    assert first.exit_code == 0, first.output
    record = json.loads((out / "widest.json").read_text())
    assert record["chosen"]["corridor_width"] == 6.0
    (test_file,) = (out / "test").glob("*.json")
    assert json.loads(test_file.read_text())["config"]["sim"]["corridor_width"] == 6.0
    assert (out / "report" / "table3_corridor.md").is_file()
    again = runner.invoke(main, ["grid", str(path), "--local"])
    assert again.exit_code == 0, again.output
    assert again.output.count("skipped (result present)") == 2 and "0 run" in again.output
    spec["stages"][0]["corridor_widths"] = [4.0, 6.0, 5.0]  # a candidate added since: the choice is not reused
    path.write_text(yaml.safe_dump(spec))
    widened = runner.invoke(main, ["grid", str(path), "--local"])
    assert widened.exit_code != 0 and "widest.json: the selection was made among other results (2 candidates " \
        "then, 3 now); delete the file to choose anew" in widened.output, widened.output
    assert json.loads((out / "widest.json").read_text()) == record


def test_every_shipped_experiment_spec_expands():
    specs = sorted((ROOT / "experiments").glob("*.yaml"))
    assert len(specs) >= 6
    for spec in specs:
        lines = experiments.dry_run(experiments.load_experiment(spec), experiments.default_out(spec))
        assert lines and lines[0].startswith("stage ")


def test_the_declared_shipping_rule_trades_half_a_point_of_success_for_return(tmp_path):
    """experiments/paper-schedule.yaml's `ship` rule on fixed results: seed 0 has the best success, seed 1 is
    within 0.5 points of it and earns more, seed 2 earns the most but is a point short; the shipped QSM-A is
    last in success."""
    spec = experiments.load_experiment(ROOT / "experiments" / "paper-schedule.yaml")
    stages = {s.name: s for s in spec.stages}
    per_policy = {"seed0": (0.990, 0.60), "seed1": (0.986, 0.63), "seed2": (0.979, 0.66), "qsm-a": (0.97, 0.59)}

    def metrics(cell):
        key = next(k for k in per_policy if k in cell.policy)
        success, ret = per_policy[key]
        return {"success_rate": success, "avg_return": ret}

    sources = []
    for name in stages["ship"].selection.sources:
        grid = experiments.expand(stages[name], tmp_path, {})
        _fake_results(grid, tmp_path / name, metrics)
        sources.append((grid, tmp_path / name))
    record = experiments.select(stages["ship"].selection, sources)
    assert record["chosen"]["policy"].endswith("qsm-a-seed1/best.safetensors")
    assert [c["admissible"] for c in record["candidates"]] == [True, True, False, False]
