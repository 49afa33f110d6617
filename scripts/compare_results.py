"""Do two folders of result files agree, cell by cell?

Pairs each result file under NEW with the file under OLD that ran the same evaluation (policy, simulator
parameters, cases, split, sampling seed, guidance and sampler; not the label, the command or the worker count) and
compares their aggregates (every metric but the speed) and, where both hold them, their per-case records. Prints
one line per NEW file (identical, differs with the metrics that differ, or unmatched) and the counts; exits 1 if
any pair differs.

    python scripts/compare_results.py NEW_DIR OLD_DIR      e.g. experiments/shipped docs/results
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

_IDENTITY = ("policy", "sim", "episodes", "first_case", "split", "eval_seed", "guidance", "guided_sampler",
             "guidance_samples")
_SPEED = {"episodes_per_s"}


def _results(folder: Path) -> list[tuple[Path, dict]]:
    out = []
    for path in sorted(folder.rglob("*.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if isinstance(data, dict) and isinstance(data.get("config"), dict) and "success_rate" in data:
            out.append((path, data))
    return out


def _identity(data: dict) -> str:
    config = data["config"]
    ident = {k: config.get(k) for k in _IDENTITY}
    ident["guidance"] = list(ident["guidance"] or [])
    if not ident["guidance"]:
        ident["guided_sampler"] = ident["guidance_samples"] = None  # unguided: the sampler plays no part
    return json.dumps(ident, sort_keys=True)


def _differences(new: dict, old: dict) -> list[str]:
    keys = sorted(k for k in new if k not in ("config", "records") and k not in _SPEED)
    diffs = [f"{k} {old.get(k)!r} -> {new[k]!r}" for k in keys if new[k] != old.get(k)]
    if "records" in new and "records" in old and new["records"] != old["records"]:
        diffs.append("per-case records")
    return diffs


def main(new_dir: str, old_dir: str) -> int:
    old = {}
    for path, data in _results(Path(old_dir)):
        old.setdefault(_identity(data), (path, data))
    counts = {"identical": 0, "differs": 0, "unmatched": 0}
    for path, data in _results(Path(new_dir)):
        match = old.get(_identity(data))
        if match is None:
            counts["unmatched"] += 1
            print(f"unmatched  {path}")
            continue
        diffs = _differences(data, match[1])
        counts["differs" if diffs else "identical"] += 1
        print(f"{'differs' if diffs else 'identical':<10} {path} = {match[0]}" + (f": {'; '.join(diffs)}" if diffs
                                                                                  else ""))
    print(f"{counts['identical']} identical, {counts['differs']} differ, {counts['unmatched']} without a match in "
          f"{old_dir}")
    return 1 if counts["differs"] else 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(sys.argv[1], sys.argv[2]))
