"""Packaging: the distribution name (colson on the package index is another project), torch as a range with the CPU
build pinned in constraints.txt, Python 3.10 and up, and the install commands that use them."""

import ast
import re
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest
from click.testing import CliRunner
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.version import Version

try:
    import tomllib
except ImportError:  # Python 3.10
    tomllib = pytest.importorskip("tomli")

ROOT = Path(__file__).resolve().parents[1]
DIST = "colson-nav"
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _requirement(requirements, name: str) -> Requirement:
    (found,) = [r for r in map(Requirement, requirements) if r.name == name]
    return found


def test_the_distribution_is_colson_nav_and_the_module_colson():
    assert PROJECT["name"] == DIST
    assert PROJECT["scripts"] == {"colson": "colson.cli:main"}
    assert (ROOT / "src" / "colson" / "__init__.py").is_file()  # the import name stays colson
    setup = ast.parse((ROOT / "deploy" / "ros2" / "colson_ros2" / "setup.py").read_text())
    (call,) = [n for n in ast.walk(setup) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup"]
    (requires,) = [ast.literal_eval(k.value) for k in call.keywords if k.arg == "install_requires"]
    assert DIST in requires and "colson" not in requires  # the ROS package depends on this project, not ColSON
    from colson.grid import RAY_MISSING

    assert f"pip install '{DIST}[grid]'" in RAY_MISSING


def test_torch_is_a_range_and_the_cpu_build_is_pinned_in_constraints():
    torch = _requirement(PROJECT["dependencies"], "torch")
    assert not any(s.operator in ("==", "===", "~=") for s in torch.specifier), torch
    assert Version("2.13.0") in torch.specifier and Version("2.4.0") in torch.specifier
    assert Version("2.3.1") not in torch.specifier and Version("3.0.0") not in torch.specifier
    pins = [line.strip() for line in (ROOT / "constraints.txt").read_text().splitlines()
            if line.strip() and not line.lstrip().startswith("#")]
    assert pins == ["torch==2.13.0"]
    assert Version("2.13.0") in torch.specifier  # the pin satisfies the range, so pip takes the file on disk


def test_python_3_10_is_allowed():
    python = SpecifierSet(PROJECT["requires-python"])
    assert "3.10.0" in python and "3.11.7" in python and "3.9.18" not in python


def test_the_install_commands_pin_torch_through_the_constraints():
    readme = (ROOT / "README.md").read_text()
    commands = re.findall(r"^python3 -m venv \.venv && .*$", readme, flags=re.M)
    assert len(commands) == 2
    for command in commands:
        assert re.search(r"pip install -c constraints\.txt -e (\.|\"\.\[test\]\") ", command), command
    ci = (ROOT / ".ci" / "run").read_text()
    installs = [line for line in ci.splitlines() if re.match(r"python -m pip install .*-e ", line)]
    assert len(installs) == 2 and all("-c constraints.txt" in line for line in installs)
    assert "vermin --no-tips --violations -t=3.10- src/" in ci


def test_the_installed_metadata_matches_pyproject():
    try:
        dist = metadata.distribution(DIST)
    except metadata.PackageNotFoundError:
        pytest.skip(f"{DIST} is not installed here (pip install -c constraints.txt -e .)")
    assert dist.metadata["Requires-Python"] == PROJECT["requires-python"]
    assert _requirement(dist.requires, "torch").specifier == _requirement(PROJECT["dependencies"], "torch").specifier
    res = CliRunner().invoke(__import__("colson.cli").cli.main, ["--version"])
    assert res.exit_code == 0 and res.output == f"colson, version {dist.version}\n", res.output


def test_no_other_project_installs_a_colson_module():
    """ColSON (PyPI `colson`, a parser) also installs a top-level `colson`; beside us one would overwrite or
    shadow the other. A stale egg-info of this project's old name is no clash."""
    summary = PROJECT["description"]
    for name in set(metadata.packages_distributions().get("colson", [])) - {DIST}:
        assert metadata.distribution(name).metadata["Summary"] == summary, \
            f"distribution {name!r} also installs a top-level colson module"


def test_the_code_runs_on_python_3_10():
    """A feature scan (a full 3.10 run needs a torch wheel for 3.10, which this machine lacks)."""
    vermin = shutil.which("vermin", path=str(Path(sys.executable).parent)) or shutil.which("vermin")
    if vermin is None:
        pytest.skip("vermin is not installed (pip install vermin; .ci/run does)")
    res = subprocess.run([vermin, "--no-tips", "--violations", "-t=3.10-", "src/",
                          "deploy/ros2/colson_ros2/colson_ros2"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
