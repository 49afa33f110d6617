"""Result files carry each case's record and their provenance; `colson report --verify` re-runs and compares."""

import json

from click.testing import CliRunner

from colson.cli import main
from colson.eval.provenance import RECORD_COLUMNS


def _eval(path, *extra):
    res = CliRunner().invoke(main, ["eval", "--episodes", "12", "--no-progress", "--json", str(path), *extra])
    assert res.exit_code == 0, res.output
    return json.loads(path.read_text())


def _verify(folder, *extra):
    return CliRunner().invoke(main, ["report", "--verify", str(folder), "--cases", "6", *extra])


def test_a_result_records_every_case_and_where_it_ran(tmp_path):
    data = _eval(tmp_path / "r.json", "--policy", "orca", "--humans", "10")
    records = data["records"]
    assert tuple(records) == RECORD_COLUMNS and records["case"] == list(range(12))
    assert all(len(records[c]) == 12 for c in RECORD_COLUMNS)
    assert sum(o == 1 for o in records["outcome"]) == round(12 * data["success_rate"])
    env = data["config"]["environment"]
    assert {"colson", "commit", "numpy", "numba", "torch", "cpu"} <= set(env) and env["numba"]


def test_verify_passes_on_fresh_results_and_names_each_case_that_differs(tmp_path):
    _eval(tmp_path / "orca.json", "--policy", "orca", "--humans", "10")
    _eval(tmp_path / "qsm-a.json", "--policy", "qsm-a", "--first-case", "40")
    res = _verify(tmp_path)
    assert res.exit_code == 0, res.output
    assert "2 identical, 0 differ" in res.output and "(6 cases)" in res.output
    data = json.loads((tmp_path / "orca.json").read_text())
    data["records"]["steps"][3] += 1
    data["records"]["trajectory"][5] = "0" * 16
    (tmp_path / "orca.json").write_text(json.dumps(data))
    res = _verify(tmp_path)
    assert res.exit_code == 1
    assert "case 3: steps" in res.output and "case 5: trajectory" in res.output and "1 differ" in res.output


def test_verify_compares_the_aggregates_when_it_reruns_every_case(tmp_path):
    data = _eval(tmp_path / "r.json", "--policy", "orca", "--episodes", "6")
    data["nav_time"] += 1.0
    (tmp_path / "r.json").write_text(json.dumps(data))
    res = _verify(tmp_path)
    assert res.exit_code == 1 and "nav_time:" in res.output


def test_files_it_cannot_check_are_listed_and_fail_unless_allowed(tmp_path):
    data = _eval(tmp_path / "r.json", "--policy", "orca", "--episodes", "6")
    old = dict(data)
    del old["records"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    gone = dict(data, config=dict(data["config"], policy=str(tmp_path / "missing.safetensors")))
    (tmp_path / "gone.json").write_text(json.dumps(gone))
    (tmp_path / "notes.json").write_text(json.dumps({"kind": "policy"}))  # not a result: ignored
    res = _verify(tmp_path)
    assert res.exit_code == 1
    assert "no per-case records: 1, policy file absent: 1" in res.output and "1 identical" in res.output
    assert _verify(tmp_path, "--allow-skipped").exit_code == 0


def test_verify_refuses_a_folder_without_results(tmp_path):
    res = _verify(tmp_path)
    assert res.exit_code != 0 and "no result files" in res.output
    res = CliRunner().invoke(main, ["report", "--verify", str(tmp_path), "--cases", "0"])
    assert res.exit_code != 0 and "cases" in res.output


def test_match_picks_the_files_to_verify(tmp_path):
    _eval(tmp_path / "orca.json", "--policy", "orca", "--episodes", "6")
    _eval(tmp_path / "cv.json", "--policy", "constant_velocity", "--episodes", "6")
    res = _verify(tmp_path, "--match", "cv.json")
    assert res.exit_code == 0 and "verified 1 result files" in res.output and "cv.json" in res.output
    res = _verify(tmp_path, "--match", "nothing-like-it")
    assert res.exit_code != 0 and "--match" in res.output
