"""The first `colson run` after install against a warm one: where the cold start's seconds go.

Runs `colson run --episodes E` twice in fresh processes, first on an empty numba cache (a fresh install: no
compiled kernel on disk), then on the cache the first run filled, and prints both wall times, their ratio, and
the first run's numba compile time per kernel (numba's own compile events, inclusive of the kernels each one
compiles into itself). The load average is printed beside them: numbers from a busy machine read high.

    python benchmarks/cold_start.py [--episodes 500]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_CHILD = r"""
import collections, json, sys, time
from numba.core import event

totals = collections.Counter()

class Pair(event.Listener):  # a compile's start and end events carry the same data object
    def __init__(self):
        self.open = {}
    def on_start(self, ev):
        self.open[id(ev.data)] = time.perf_counter()
    def on_end(self, ev):
        d = ev.data["dispatcher"]
        name = f"{d.py_func.__module__}.{d.py_func.__qualname__}" if hasattr(d, "py_func") else str(d)
        totals[name] += time.perf_counter() - self.open.pop(id(ev.data), time.perf_counter())

event.register("numba:compile", Pair())
from colson.cli import main
try:
    main(sys.argv[2:], standalone_mode=False)
finally:
    json.dump(dict(totals), open(sys.argv[1], "w"))
"""


def _run(episodes: int, cache: Path, out: Path, times: Path) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _CHILD, str(times), "run", "--out", str(out), "--episodes", str(episodes)],
                   env=env, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=500, help="colson run's --episodes (default: its own 500)")
    parser.add_argument("--top", type=int, default=12, help="kernels listed")
    args = parser.parse_args()
    import json

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cold = _run(args.episodes, tmp / "numba", tmp / "cold", tmp / "cold.json")
        compiled = json.loads((tmp / "cold.json").read_text())
        warm = _run(args.episodes, tmp / "numba", tmp / "warm", tmp / "warm.json")
        recompiled = sum(json.loads((tmp / "warm.json").read_text()).values())
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; colson run --episodes {args.episodes}")
    print(f"first run (empty numba cache): {cold:6.1f} s")
    print(f"second run (cache filled):     {warm:6.1f} s   ({recompiled:.1f} s compiling)")
    print(f"first / second:                {cold / warm:6.2f}")
    print("first run's compile time by kernel (inclusive of what it compiles into itself):")
    for name, s in sorted(compiled.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"  {s:6.2f} s  {name}")


if __name__ == "__main__":
    main()
