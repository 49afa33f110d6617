"""experiments/candidates/manifest.json lists every candidate checkpoint kept in the repository, and says true."""

import hashlib
import json
from pathlib import Path

import pytest

from colson.config import TrainConfig, from_dict, load_train_config, to_dict, with_overrides

ROOT = Path(__file__).resolve().parents[1]
FOLDER = ROOT / "experiments" / "candidates"


def _manifest():
    return json.loads((FOLDER / "manifest.json").read_text())


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def test_every_checkpoint_is_listed_once():
    listed = sorted(e["checkpoint"] for e in _manifest())
    found = sorted(str(p.relative_to(ROOT)) for p in FOLDER.rglob("*.safetensors"))
    assert listed == found


@pytest.mark.parametrize("entry", _manifest(), ids=lambda e: e["name"])
def test_an_entry_matches_its_checkpoint(entry):
    path = ROOT / entry["checkpoint"]
    assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]
    side = json.loads(path.with_suffix(".json").read_text())
    assert side["val"] == entry["val"] and side["episodes"] == entry["episodes"]
    cfg = from_dict(TrainConfig.migrate(side["config"]), TrainConfig)
    assert (cfg.algo, cfg.seed) == (entry["algo"], entry["seed"])
    ref = with_overrides(load_train_config(entry["algo"], ROOT / entry["config"]), seed=entry["seed"])
    ours, theirs = _flat(to_dict(cfg)), _flat(to_dict(ref))
    assert {k: v for k, v in ours.items() if theirs.get(k) != v} == entry["differs_from_config"]
