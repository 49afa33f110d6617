"""`colson export` / `api.export_policy`: a trained policy copied with its tuned guidance weights, as shipped."""

import torch
from click.testing import CliRunner

from colson import api
from colson.cli import main
from colson.policy import load_policy
from colson.pretrained import PRETRAINED_DIR, SHIPPED


def test_an_exported_policy_acts_as_the_original_and_carries_its_weights(tmp_path):
    src = PRETRAINED_DIR / SHIPPED["qsm-a"]
    out = tmp_path / "mine.safetensors"
    r = CliRunner().invoke(main, ["export", str(src), "--out", str(out), "--guidance", "wall:250",
                                  "--guidance", "companion:40"])
    assert r.exit_code == 0, r.output
    assert api.guidance_weights(str(out)) == {"wall": 250.0, "companion": 40.0}
    a, b = load_policy(str(out)), load_policy("qsm-a")
    assert a.config == b.config
    for (name, x), (_, y) in zip(a.actor.state_dict().items(), b.actor.state_dict().items()):
        assert torch.equal(x, y), name
    assert api.fill_guidance_weights(("wall",), str(out)) == ("wall:250",)
    api.export_policy(out, out, {})  # in place, the weights replaced
    assert api.guidance_weights(str(out)) == {}


def test_export_refuses_bad_input_by_name(tmp_path):
    src = str(PRETRAINED_DIR / SHIPPED["qsm-a"])
    runner = CliRunner()
    for args, message in (
            (["--out", str(tmp_path / "x.pt")], "out must be a .safetensors path"),
            (["--out", str(tmp_path / "x.safetensors"), "--guidance", "wall"], "NAME:WEIGHT"),
            (["--out", str(tmp_path / "x.safetensors"), "--guidance", "walls:3"], "--guidance"),
    ):
        r = runner.invoke(main, ["export", src, *args])
        assert r.exit_code != 0 and message in r.output, r.output
    assert not (tmp_path / "x.safetensors").exists()
