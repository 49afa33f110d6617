import json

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
    assert r.exit_code != 0 and "500 cases" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--humans", "-1"])
    assert r.exit_code != 0 and "num_humans" in r.output
    r = CliRunner().invoke(main, ["eval", "--policy", "orca", "--guidance", "wall"])
    assert r.exit_code != 0 and "diffusion policies" in r.output
