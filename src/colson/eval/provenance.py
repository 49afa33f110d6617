"""What a result file records so that it can be re-verified: each case's record and the software and CPU it ran on.

A result's `records` are columns, one entry per case in case order:

    case, outcome, collision_kind, steps   integers (colson.sim.state Outcome and CollisionKind values)
    return                                  the case's discounted return, float64 as computed
    trajectory                              the first 16 hex digits of sha256 over the robot's positions and
                                            executed velocities (float64 bytes): any other action changes it

`colson report --verify` (`colson.api.verify_results`) re-runs a result's first cases from its recorded config
and compares these columns entry by entry.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
from importlib import metadata
from pathlib import Path

import numpy as np

from colson.eval.metrics import average_return
from colson.eval.records import EpisodeRecord

RECORD_COLUMNS = ("case", "outcome", "collision_kind", "steps", "return", "trajectory")


def trajectory_digest(record: EpisodeRecord) -> str:
    h = hashlib.sha256(np.ascontiguousarray(record.robot_pos, np.float64).tobytes())
    h.update(np.ascontiguousarray(record.robot_vel, np.float64).tobytes())
    return h.hexdigest()[:16]


def case_records(records: list[EpisodeRecord]) -> dict[str, list]:
    """The `records` columns (module docstring) of a list of episodes."""
    return {
        "case": [int(r.case) for r in records],
        "outcome": [int(r.outcome) for r in records],
        "collision_kind": [int(r.collision_kind) for r in records],
        "steps": [int(r.steps) for r in records],
        "return": [float(average_return(r.rewards, r.discount)) for r in records],
        "trajectory": [trajectory_digest(r) for r in records],
    }


def record_differences(stored: dict, fresh: dict) -> list[str]:
    """One line per case whose fresh record differs from the stored one (cases of `fresh` only), naming the
    columns that differ; a case that `stored` lacks is a difference too."""
    index = {c: i for i, c in enumerate(stored.get("case", []))}
    lines = []
    for j, case in enumerate(fresh["case"]):
        i = index.get(case)
        if i is None:
            lines.append(f"case {case}: not in the stored records")
            continue
        cols = [f"{col} {stored[col][i]!r} -> {fresh[col][j]!r}" for col in RECORD_COLUMNS[1:]
                if col not in stored or stored[col][i] != fresh[col][j]]
        if cols:
            lines.append(f"case {case}: " + ", ".join(cols))
    return lines


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _commit() -> str | None:
    """The checkout's commit (with '+dirty' for uncommitted changes), or None outside a git checkout."""
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        if sha.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, timeout=5)
        return sha.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def environment_info() -> dict:
    """Versions of colson and the libraries that compute a result, its commit, Python and the CPU model."""
    def version(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    return {"colson": version("colson-nav"), "commit": _commit(), "python": platform.python_version(),
            "numpy": version("numpy"), "numba": version("numba"), "torch": version("torch"),
            "cpu": _cpu_model(), "machine": platform.machine()}
