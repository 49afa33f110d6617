import re
import subprocess
import sys
from pathlib import Path


def test_the_learner_registry_loads_no_torch():
    code = ("import sys, colson.algos; assert colson.algos.REGISTRY['qsm-a'].family == 'diffusion'; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_sim_never_imports_torch():
    code = ("import sys, colson.sim.env, colson.sim.crowd, colson.sim.check, colson.eval.rollouts; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


LAYERS = (
    ("io", "pretrained"),
    ("sim",),
    ("eval",),
    ("nets",),
    ("algos",),
    ("config", "checkpoint"),
    ("guidance",),
    ("envs", "vector_env"),
    ("policy",),
    ("training",),
    ("api",),
    ("grid",),
    ("experiments",),
    ("cli", "__main__"),
)
"""The layers of docs/DESIGN.md, lowest first: a module may import from its own unit and from lower layers only
(a unit is a subpackage or a top-level module of colson)."""


def _imports():
    """(importing unit, imported unit, file, line) for every import of a colson module inside src/colson, at any
    depth (function-level imports count: a lazy import upward is still a dependency upward)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "src" / "colson"
    units = {p.stem for p in root.glob("*.py")} | {p.name for p in root.iterdir() if (p / "__init__.py").is_file()}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        src = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                # `from colson import api` names the unit in the imported name
                targets = ([f"colson.{a.name}" for a in node.names] if node.module == "colson"
                           else [node.module])
            else:
                continue
            for name in targets:
                parts = name.split(".")
                if parts[0] == "colson" and len(parts) > 1 and parts[1] in units:
                    yield src, parts[1], rel, node.lineno


def test_every_unit_is_in_a_layer():
    placed = {u for layer in LAYERS for u in layer}
    missing = {src for src, *_ in _imports()} - placed - {"__init__"}
    assert not missing, f"place {sorted(missing)} in LAYERS (and in docs/DESIGN.md's layer list)"


def test_imports_point_down_the_layers():
    rank = {u: i for i, layer in enumerate(LAYERS) for u in layer}
    upward = [f"{rel}:{line} ({src}) imports colson.{dst}" for src, dst, rel, line in _imports()
              if src != "__init__" and src != dst and rank[dst] >= rank[src] and
              not (rank[dst] == rank[src] and {src, dst} <= set(LAYERS[rank[src]]))]
    assert not upward, "imports against the layer order:\n" + "\n".join(upward)


def test_scripts_are_indexed_diagnostics_that_take_arguments_not_environment_variables():
    root = Path(__file__).resolve().parents[1] / "scripts"
    index = (root / "README.md").read_text()
    for path in sorted(root.iterdir()):
        if path.name in ("README.md", "__pycache__"):
            continue
        assert f"`{path.name}`" in index, f"scripts/README.md does not list {path.name}"
        text = path.read_text()
        assert not re.search(r"\$\{[A-Z_]+:-|os\.environ|getenv\(", text), f"{path.name} reads the environment"
