"""Re-run every result file's recorded `colson eval` command, rewriting the file (the command's own --json).

Which result files would change if they were made again with the current code? This re-makes them: each file
under RESULTS_DIR (subfolders too) whose command is a `colson eval` writing that very file and whose policy is
here is re-run as recorded (an argument list, no shell); the others are listed and left alone. Afterwards
`colson report --verify RESULTS_DIR` checks them, and `git diff` shows what moved.

    python scripts/rerun_results.py docs/results [--only SUBSTRING ...] [--dry-run]
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

from colson.api import result_files


def plan(results_dir: Path, only: list[str]) -> tuple[list[tuple[Path, list[str]]], list[tuple[Path, str]]]:
    runs, skipped = [], []
    for path in result_files(results_dir):
        if only and not any(s in str(path) for s in only):
            continue
        config = json.loads(path.read_text())["config"]
        argv = shlex.split(config.get("command") or "")
        if argv[:2] != ["colson", "eval"] or "--json" not in argv:
            skipped.append((path, "no recorded colson eval command"))
            continue
        if Path(argv[argv.index("--json") + 1]).resolve() != path.resolve():
            skipped.append((path, "its command writes another file"))
            continue
        policy = str(config["policy"])
        if policy.endswith(".safetensors") and not Path(policy).is_file():
            skipped.append((path, f"policy file {policy} is not here"))
            continue
        runs.append((path, argv))
    return runs, skipped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("results_dir", type=Path)
    ap.add_argument("--only", nargs="*", default=[], help="Only files whose path contains one of these.")
    ap.add_argument("--dry-run", action="store_true")
    args = ap.parse_args()
    runs, skipped = plan(args.results_dir, args.only)
    for path, why in skipped:
        print(f"left alone  {path}: {why}")
    exe = shutil.which("colson") or sys.exit("the colson command is not on PATH")
    t_all = time.perf_counter()
    for k, (path, argv) in enumerate(runs, 1):
        if args.dry_run:
            print(f"would run   {shlex.join(argv)}")
            continue
        t0 = time.perf_counter()
        subprocess.run([exe, *argv[1:]], check=True, stdout=subprocess.DEVNULL)
        print(f"[{k}/{len(runs)}] {time.perf_counter() - t0:6.1f} s  {path}", flush=True)
    print(f"{len(runs)} re-run, {len(skipped)} left alone, {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
