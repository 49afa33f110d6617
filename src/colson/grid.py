"""Run a grid of evaluations (or trainings) as independent cells, serially or as Ray tasks.

A grid spec (YAML or JSON) gives a list along each axis; every combination is one cell, run as one
`colson.api.evaluate` (or one `colson.api.train` with `mode: train`). Each result is written atomically to
OUT_DIR/<cell name>.json, the name a pure function of what decides the result, so running the same grid again
skips the cells already done and an interrupted grid resumes where it stopped. The folder is what
`colson report OUT_DIR` reads.

Eval spec (only `methods` is required; lists may be given as a single value):

    methods:                       # policies: a name, or {method: LABEL, policy: NAME_OR_PATH}
      - orca
      - {method: QSM-A, policy: "runs/qsm-a-seed{seed}/best.safetensors"}
    seeds: [0, 1, 2]               # the sampling seed, and the training seed where {seed} is in the path
    human_models: [orca, sf]
    visibility: [visible, invisible]
    humans: [5, 10]                # default: the scenario's crowd (SCENARIO_HUMANS: corridor 3, else 4-5)
    scenarios: [circle_crossing]
    corridor_widths: [5.0, 6.0]    # hallway scenarios: widths (m), default SimParams.corridor_width
    corridor_clearances: [0.5, 1]  # with widths: route-to-right-wall clearance (m), setting corridor_offset
    kinematics: [unicycle]         # default: each policy's own (its training config's), as colson eval takes it
    guidance: [[], ["wall:1.0"]]   # each entry is one variant: a list of NAME[:WEIGHT] terms
    guided_sampler: compiled       # or torch (colson eval --guided-sampler); part of a guided cell's name
    guidance_samples: 1            # guided chains per robot (colson eval --guidance-samples)
    episodes: 500
    first_case: 0
    split: test
    eval_seed: null                # sampling seed of every cell (default: the cell's seed)
    workers: 1                     # per cell; also the CPUs a Ray task asks for unless cpus_per_cell is set
    batch_size: 256
    torch_threads: 1
    cpus_per_cell: null

ORCA and constant_velocity are deterministic: they get one cell whatever `seeds` holds, and no guidance
variant (guidance steers diffusion policies only).

Train spec: `mode: train`, `methods` are algorithms (qsm, qsm-a, dipo, awac, awr, bc, qvpo), with `seeds`, `config` (a
TrainConfig YAML, or a mapping of algorithm to YAML such as {qsm-a: configs/qsm-a-cpu.yaml, bc:
configs/bc-cpu.yaml}; default the shipped preset), `train_episodes` and `cpus_per_cell`. A cell trains into
OUT_DIR/runs/ALGO-seedN/ (resuming from its last checkpoint when one is there), writes its summary to
OUT_DIR/train/<name>.json and copies its progress log to OUT_DIR/<name>.csv, which `colson report` draws as a
training curve. An eval grid then points at the results as {method: QSM-A, policy:
"OUT_DIR/runs/qsm-a-seed{seed}/best.safetensors"}. On a cluster OUT_DIR must be on a filesystem that every node
shares.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
import shlex
import socket
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from colson.guidance import GUIDED_SAMPLERS, parse_guidance
from colson.io import atomic_write_json, atomic_write_text
from colson.sim.state import HUMAN_MODELS, KINEMATICS, SCENARIO_HUMANS, SCENARIOS, SPLITS, SimParams

MODES = ("eval", "train")
EVAL_KEYS = ("mode", "methods", "seeds", "human_models", "visibility", "humans", "scenarios", "corridor_widths",
             "corridor_clearances", "kinematics", "guidance", "guided_sampler", "guidance_samples", "episodes",
             "first_case", "split", "eval_seed", "workers", "batch_size", "torch_threads", "cpus_per_cell")
TRAIN_KEYS = ("mode", "methods", "seeds", "config", "train_episodes", "cpus_per_cell")
METHOD_KEYS = ("method", "policy")
VISIBILITY = {"visible": True, "invisible": False}
RAY_MISSING = ("colson grid runs its cells on Ray, which is not installed: pip install -e '.[grid]' "
               "(or pip install 'colson-nav[grid]'), or pass --local to run the cells one after another here")


class GridError(ValueError):
    """A grid spec that cannot be run, or a missing Ray; the message says what to change."""


@dataclass(frozen=True)
class Cell:
    """One point of the grid: everything that decides its result, nothing that only decides its speed."""

    mode: str
    method: str
    """Display name in reports (eval) or the algorithm (train)."""
    policy: str
    """Policy name or checkpoint path with {seed} filled in (eval); the algorithm (train)."""
    seed: int | None
    """Training seed of the policy, where the spec's path names one ({seed}); else None, and the result records
    the checkpoint's own seed (a shipped policy's included)."""
    scenario: str = "circle_crossing"
    human_model: str = "orca"
    visible: bool = True
    humans: int = 5
    guidance: tuple[str, ...] = ()
    episodes: int = 500
    first_case: int = 0
    split: str = "test"
    eval_seed: int = 0
    config: str | None = None
    """Train mode: TrainConfig YAML path (None: the shipped preset)."""
    config_digest: str | None = None
    """Train mode: hash of that file's text, so an edited config names a new cell."""
    train_episodes: int | None = None
    guided_sampler: str | None = None
    """Guided eval cells: compiled or torch (`colson eval --guided-sampler`); None where no sampler is guided."""
    guidance_samples: int | None = None
    """Guided eval cells with best-of-N chains (`colson eval --guidance-samples`); None: one chain."""
    corridor_width: float | None = None
    """Hallway width (m) where the spec sets one (`corridor_widths`); None: SimParams' default."""
    corridor_offset: float | None = None
    """The robot's route offset from the hallway's centre line (m), from `corridor_clearances`; None: default."""
    kinematics: str | None = None
    """holonomic or unicycle where the spec sets it; None: the policy's own (`colson.api.trained_kinematics`)."""

    @property
    def name(self) -> str:
        """File stem: readable axes, then a hash of every field so that no two cells share a name."""
        fields = asdict(self)
        if self.config_digest is not None:
            del fields["config"]  # the file's content names the cell, not where it was read from
        if self.guided_sampler is None:
            del fields["guided_sampler"]  # unguided cells keep the names they had before the field existed
        if self.guidance_samples is None:
            del fields["guidance_samples"]  # so do one-chain cells
        for name in ("corridor_width", "corridor_offset", "kinematics"):
            if fields[name] is None:
                del fields[name]  # and cells in the default hallway, or on the policy's own kinematics
        ident = json.dumps(fields, sort_keys=True, separators=(",", ":"))
        digest = hashlib.sha1(ident.encode()).hexdigest()[:8]
        if self.mode == "train":
            parts = ["train", self.policy, f"seed{self.seed}"]
        else:
            parts = [self.method, self.scenario, self.human_model, "visible" if self.visible else "invisible",
                     f"n{self.humans}"]
            if self.seed is not None:
                parts.append(f"seed{self.seed}")
            if self.corridor_width is not None:
                parts.append(f"w{self.corridor_width:g}")
            if self.corridor_offset is not None:
                parts.append(f"o{self.corridor_offset:g}")
            if self.kinematics is not None:
                parts.append(self.kinematics)
            if self.guidance:
                parts.append("g-" + "+".join(self.guidance))
        return "_".join(_slug(p) for p in parts) + "_" + digest

    def command(self, out_dir: str | os.PathLike | None = None) -> str:
        """The single `colson` command that reproduces this cell (a train cell's run folder under `out_dir`)."""
        if self.mode == "train":
            args = ["colson", "train", "--algo", self.policy, "--seed", str(self.seed)]
            if out_dir is not None:
                args += ["--out", str(train_run_dir(self, out_dir))]
            if self.config:
                args += ["--config", self.config]
            if self.train_episodes is not None:
                args += ["--episodes", str(self.train_episodes)]
            return shlex.join(args)
        args = ["colson", "eval", "--policy", self.policy, "--method", self.method, "--scenario", self.scenario,
                "--human-model", self.human_model, "--visible" if self.visible else "--invisible",
                "--humans", str(self.humans), "--episodes", str(self.episodes), "--first-case",
                str(self.first_case), "--split", self.split, "--seed", str(self.eval_seed)]
        if self.seed is not None:
            args += ["--train-seed", str(self.seed)]
        if self.corridor_width is not None:
            args += ["--corridor-width", f"{self.corridor_width:g}"]
        if self.corridor_offset is not None:
            args += ["--corridor-offset", f"{self.corridor_offset:g}"]
        if self.kinematics is not None:
            args += ["--kinematics", self.kinematics]
        for term in self.guidance:
            args += ["--guidance", term]
        if self.guided_sampler is not None:
            args += ["--guided-sampler", self.guided_sampler]
        if self.guidance_samples is not None:
            args += ["--guidance-samples", str(self.guidance_samples)]
        return shlex.join(args)


@dataclass(frozen=True)
class Grid:
    """The expanded grid: its cells in spec order, plus the settings that change speed but not results."""

    cells: tuple[Cell, ...]
    workers: int = 1
    batch_size: int = 256
    torch_threads: int = 1
    cpus_per_cell: float = 1


@dataclass
class GridSummary:
    """What a run did, per cell name."""

    out_dir: Path
    ran: dict[str, dict] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9._+-]+", "-", str(text).lower()).strip("-") or "x"


def _as_list(spec: dict, key: str, default: list) -> list:
    value = spec.get(key, default)
    value = list(value) if isinstance(value, (list, tuple)) else [value]
    if not value:
        raise GridError(f"grid key {key!r} must list at least one value")
    unique: dict[str, object] = {}
    for v in value:  # repeats dropped, first occurrences' order kept
        unique.setdefault(json.dumps(v, sort_keys=True, default=str), v)
    return list(unique.values())


def _int(key: str, value, low: int = 0, allow_none: bool = False):
    if value is None and allow_none:
        return None
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
        raise GridError(f"grid key {key!r} needs integers >= {low}; got {value!r}")
    return value


def _choices(key: str, values: list, allowed: tuple[str, ...]) -> list:
    for v in values:
        if v not in allowed:
            raise GridError(f"grid key {key!r} must hold values from {', '.join(allowed)}; got {v!r}")
    return values


def _method(entry) -> tuple[str, str]:
    """A methods entry -> (display name, policy)."""
    from colson import api
    from colson.pretrained import SHIPPED

    if isinstance(entry, dict):
        unknown = sorted(set(entry) - set(METHOD_KEYS))
        if unknown or "policy" not in entry:
            raise GridError(f"a methods entry is a policy name or a mapping with keys {', '.join(METHOD_KEYS)} "
                            f"(policy required); got keys {', '.join(map(str, entry))}")
        policy, method = entry["policy"], entry.get("method")
    else:
        policy, method = entry, None
    if not (isinstance(policy, str) and policy):
        raise GridError(f"a method's policy must be a non-empty string; got {policy!r}")
    # Checked here, not when a cell runs: a misspelt name would otherwise fail every one of its cells.
    named = (*api.BUILTIN_POLICIES, *SHIPPED)
    if policy not in named and not policy.endswith(".safetensors"):
        raise GridError(f"a method's policy must be one of {', '.join(named)} or a checkpoint path ending in "
                        f".safetensors; got {policy!r}")
    if method is None:
        if policy not in named:
            raise GridError(f"the checkpoint path {policy!r} needs a display name: "
                            f"{{method: NAME, policy: {policy!r}}}")
        method = policy
    return str(method), policy


def parse_grid(spec: dict, base_dir: Path | None = None) -> Grid:
    """Validate a grid spec and expand it into cells.

    Args:
        spec: the mapping read from YAML/JSON (see the module docstring).
        base_dir: folder that relative `config` paths (train mode) are read from (default: the working one).

    Returns:
        The grid, cells in the order of the axes as listed.

    Raises:
        GridError: unknown keys (the message lists the allowed ones) or values out of range.
    """
    if not isinstance(spec, dict):
        raise GridError(f"a grid spec is a mapping of keys to values; got {type(spec).__name__}")
    mode = spec.get("mode", "eval")
    if mode not in MODES:
        raise GridError(f"grid key 'mode' must be one of {', '.join(MODES)}; got {mode!r}")
    allowed = EVAL_KEYS if mode == "eval" else TRAIN_KEYS
    unknown = [k for k in spec if k not in allowed]
    if unknown:
        raise GridError(f"unknown grid key(s) {', '.join(map(str, unknown))} for mode {mode}; "
                        f"allowed: {', '.join(allowed)}")
    if "methods" not in spec:
        raise GridError("a grid spec needs 'methods' (policies to evaluate, or algorithms to train)")
    seeds = [_int("seeds", s) for s in _as_list(spec, "seeds", [0])]
    cpus = spec.get("cpus_per_cell")
    if cpus is not None and not (isinstance(cpus, (int, float)) and not isinstance(cpus, bool) and cpus > 0):
        raise GridError(f"grid key 'cpus_per_cell' must be a number > 0; got {cpus!r}")
    if mode == "train":
        return _parse_train(spec, seeds, cpus, base_dir)
    return _parse_eval(spec, seeds, cpus)


def _parse_train(spec: dict, seeds: list[int], cpus, base_dir: Path | None) -> Grid:
    from colson.algos import ALGOS

    algos = _choices("methods", _as_list(spec, "methods", []), ALGOS)
    config = spec.get("config")
    if isinstance(config, dict):  # one config per algorithm; the others take their preset
        unknown = sorted(set(config) - set(algos))
        if unknown:
            raise GridError(f"grid key 'config': {', '.join(map(str, unknown))} not among the methods "
                            f"({', '.join(algos)})")
        per_algo = {a: _config_file(config.get(a), f"config.{a}", base_dir) for a in algos}
    else:
        per_algo = dict.fromkeys(algos, _config_file(config, "config", base_dir))
    episodes = _int("train_episodes", spec.get("train_episodes"), low=1, allow_none=True)
    cells = tuple(Cell(mode="train", method=a, policy=a, seed=s, config=per_algo[a][0], config_digest=per_algo[a][1],
                       train_episodes=episodes) for a, s in itertools.product(algos, seeds))
    return Grid(cells=cells, cpus_per_cell=cpus or 1)


def _config_file(config, key: str, base_dir: Path | None) -> tuple[str | None, str | None]:
    """(path, digest of its text and of every file its `base:` chain names) of a train config, so that an edit
    in a base names new cells too; (None, None) for the preset."""
    if config is None:
        return None, None
    if not isinstance(config, (str, os.PathLike)):
        raise GridError(f"grid key '{key}' must be a TrainConfig YAML path or a mapping of algorithm to path; "
                        f"got {config!r}")
    path = Path(config) if base_dir is None or Path(config).is_absolute() else Path(base_dir) / config
    if not path.is_file():
        raise GridError(f"grid key '{key}': no such file {path}")
    from colson.config import ConfigError, config_files

    try:
        texts = b"".join(p.read_bytes() for p in config_files(path))
    except ConfigError as e:
        raise GridError(f"grid key '{key}': {e}") from None
    return str(path), hashlib.sha1(texts).hexdigest()[:12]


def _parse_eval(spec: dict, seeds: list[int], cpus) -> Grid:
    from colson import api

    methods = [_method(m) for m in _as_list(spec, "methods", [])]
    models = _choices("human_models", _as_list(spec, "human_models", ["orca"]), HUMAN_MODELS)
    scenarios = _choices("scenarios", _as_list(spec, "scenarios", ["circle_crossing"]), SCENARIOS)
    visibility = []
    for v in _as_list(spec, "visibility", ["visible"]):
        if isinstance(v, bool):
            visibility.append(v)
        elif v in VISIBILITY:
            visibility.append(VISIBILITY[v])
        else:
            raise GridError(f"grid key 'visibility' must hold values from visible, invisible (or true, false); "
                            f"got {v!r}")
    humans = [_int("humans", h, allow_none=True) for h in _as_list(spec, "humans", [None])]
    layouts = _corridor_layouts(spec)
    kinematics = [k if k is None else _choices("kinematics", [k], KINEMATICS)[0]
                  for k in _as_list(spec, "kinematics", [None])]
    variants = []
    for g in _as_list(spec, "guidance", [()]):
        terms = tuple(str(t) for t in (g.split() if isinstance(g, str) else g))
        try:
            parse_guidance(terms, field="grid key 'guidance'")
        except ValueError as exc:
            raise GridError(str(exc)) from None
        variants.append(terms)
    sampler = spec.get("guided_sampler", "compiled")
    if sampler not in GUIDED_SAMPLERS:
        raise GridError(f"grid key 'guided_sampler' must be one of {', '.join(GUIDED_SAMPLERS)}; got {sampler!r}")
    samples = _int("guidance_samples", spec.get("guidance_samples", 1), low=1)
    split = spec.get("split", "test")
    if split not in SPLITS:
        raise GridError(f"grid key 'split' must be one of {', '.join(SPLITS)}; got {split!r}")
    episodes = _int("episodes", spec.get("episodes", 500), low=1)
    first_case = _int("first_case", spec.get("first_case", 0))
    eval_seed = _int("eval_seed", spec.get("eval_seed"), allow_none=True)
    workers = _int("workers", spec.get("workers", 1), low=1)
    batch_size = _int("batch_size", spec.get("batch_size", 256), low=1)
    torch_threads = _int("torch_threads", spec.get("torch_threads", 1), low=1)

    cells = []
    for (method, policy), scenario, model, visible, n, (width, offset), kin, guidance, seed in itertools.product(
            methods, scenarios, models, visibility, humans, layouts, kinematics, variants, seeds):
        builtin = policy in api.BUILTIN_POLICIES
        if builtin and (guidance or seed != seeds[0]):
            continue  # deterministic and unguidable: one cell covers every seed
        cell = Cell(mode="eval", method=method, policy=policy.replace("{seed}", str(seed)),
                    seed=seed if "{seed}" in policy else None, scenario=scenario, human_model=model, visible=visible,
                    humans=(SCENARIO_HUMANS[scenario] if n is None else n), guidance=guidance,
                    episodes=episodes, first_case=first_case, split=split,
                    eval_seed=seed if eval_seed is None else eval_seed,
                    guided_sampler=sampler if guidance else None,
                    guidance_samples=samples if guidance and samples > 1 else None,
                    corridor_width=width, corridor_offset=offset, kinematics=kin)
        try:
            _eval_spec(cell, Grid(cells=()))  # range checks of EvalSpec and SimParams, up front
        except ValueError as exc:
            raise GridError(f"cell {cell.name}: {exc}") from None
        cells.append(cell)
    if not cells:
        raise GridError("the grid has no cells: built-in policies (orca, constant_velocity) take no guidance, "
                        "so add the unguided variant [] to 'guidance' or a diffusion policy to 'methods'")
    return Grid(cells=tuple(cells), workers=workers, batch_size=batch_size, torch_threads=torch_threads,
                cpus_per_cell=cpus or workers)


def _corridor_layouts(spec: dict) -> list[tuple[float | None, float | None]]:
    """(width, route offset) pairs of the hallway axes: each of `corridor_widths` with each of
    `corridor_clearances`, a clearance c (m between the robot's route and the right-hand wall) giving the route
    offset width / 2 - robot radius - c, rounded to the millimetre. Absent axes keep SimParams' defaults."""
    def numbers(key):
        values = _as_list(spec, key, [None])
        for v in values:
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0):
                raise GridError(f"grid key {key!r} needs numbers > 0 (metres); got {v!r}")
        return values

    widths, clearances = numbers("corridor_widths"), numbers("corridor_clearances")
    if clearances != [None] and widths == [None]:
        raise GridError("grid key 'corridor_clearances' needs 'corridor_widths' beside it (the offset depends on "
                        "the width)")
    radius = SimParams.robot_radius
    return [(None if w is None else float(w), None if c is None else round(w / 2 - radius - c, 3))
            for w, c in itertools.product(widths, clearances)]


def load_grid(path: str | os.PathLike) -> Grid:
    """Read a YAML or JSON grid spec (relative `config` paths are taken from the spec's folder)."""
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())  # YAML is a superset of JSON
    except yaml.YAMLError as exc:
        raise GridError(f"{path}: not a YAML/JSON file ({exc})") from None
    return parse_grid(spec, base_dir=path.parent)


def _eval_spec(cell: Cell, grid: Grid):
    from colson import api

    layout = {k: v for k, v in (("corridor_width", cell.corridor_width), ("corridor_offset", cell.corridor_offset))
              if v is not None}
    kinematics = cell.kinematics or api.trained_kinematics(cell.policy)  # as colson eval defaults it
    sim = SimParams(scenario=cell.scenario, human_model=cell.human_model, robot_visible=cell.visible,
                    num_humans=cell.humans, kinematics=kinematics,
                    holonomic_limit=api.trained_holonomic_limit(cell.policy, kinematics), **layout)
    return api.EvalSpec(policy=cell.policy, sim=sim, episodes=cell.episodes, first_case=cell.first_case,
                        split=cell.split, seed=cell.eval_seed, guidance=cell.guidance, workers=grid.workers,
                        batch_size=grid.batch_size, torch_threads=grid.torch_threads, method=cell.method,
                        train_seed=cell.seed, guided_sampler=cell.guided_sampler or "compiled",
                        guidance_samples=cell.guidance_samples or 1)


def result_path(cell: Cell, out_dir: str | os.PathLike) -> Path:
    """Where a cell's result lives; its presence marks the cell done."""
    out = Path(out_dir)
    return (out / "train" if cell.mode == "train" else out) / f"{cell.name}.json"


def train_run_dir(cell: Cell, out_dir: str | os.PathLike) -> Path:
    """OUT_DIR/runs/ALGO-seedSEED, the name `colson train` uses, so that an eval grid can point at
    OUT_DIR/runs/ALGO-seed{seed}/best.safetensors. A changed config finds the old run there and fails to resume
    it (the configs differ) rather than overwriting it."""
    return Path(out_dir) / "runs" / f"{cell.policy}-seed{cell.seed}"


def run_cell(cell: Cell, grid: Grid, out_dir: str) -> dict:
    """Run one cell in this process and return its result object (the caller writes it).

    Train cells also return the progress log's text under "_progress_csv" for the caller to copy.
    """
    from colson import api

    if cell.mode == "eval":
        result, _ = api.evaluate(_eval_spec(cell, grid), progress=False)
        result["config"]["command"] = cell.command()  # not this worker's argv
        return result
    run_dir = train_run_dir(cell, out_dir)
    resume = (run_dir / "last.safetensors").is_file()
    best = api.train(cell.policy, config_path=cell.config, seed=cell.seed, episodes=cell.train_episodes,
                     out=run_dir, resume_dir=run_dir if resume else None, progress=False)
    if Path(best).name != "best.safetensors":  # training stops early on SIGINT/SIGTERM, returning last.*
        raise RuntimeError(f"training was interrupted ({best} written); run the grid again to resume it")
    progress = run_dir / "progress.csv"
    return {"mode": "train", "algo": cell.policy, "seed": cell.seed, "run_dir": str(run_dir), "policy": str(best),
            "resumed": resume, "command": cell.command(out_dir), "cell": asdict(cell),
            "_progress_csv": progress.read_text() if progress.is_file() else None}


def _write(cell: Cell, result: dict, out_dir: Path) -> None:
    from colson import api

    csv_text = result.pop("_progress_csv", None)
    if csv_text:
        atomic_write_text(out_dir / f"{cell.name}.csv", csv_text)
    path = result_path(cell, out_dir)
    if cell.mode == "eval":
        api.write_results(result, [], json_path=path)
    else:
        atomic_write_json(path, result)


def run_grid(grid: Grid, out_dir: str | os.PathLike, local: bool = False, num_cpus: int | None = None,
             address: str | None = None, echo: Callable[[str], None] = print) -> GridSummary:
    """Run every cell whose result file is absent; write each result as it arrives.

    Args:
        grid: from `parse_grid` / `load_grid`.
        out_dir: results folder (created).
        local: run the cells one after another in this process, without Ray.
        num_cpus: CPUs of the local Ray instance (default: all); ignored with `address`.
        address: a running Ray cluster ("auto" or host:port) instead of a local instance.
        echo: receives one line per finished cell.

    Returns:
        The summary. A failed cell leaves no result (so the next run retries it), and its traceback in
        OUT_DIR/errors/<name>.txt.

    Raises:
        GridError: Ray is needed (not `local`) but not installed.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = GridSummary(out_dir=out)
    todo = []
    for cell in grid.cells:
        if result_path(cell, out).is_file():
            summary.skipped.append(cell.name)
        else:
            todo.append(cell)
    total = len(todo)

    def finished(cell: Cell, result: dict | None, error: str | None) -> None:
        err_path = out / "errors" / f"{cell.name}.txt"
        if error is None:
            _write(cell, result, out)
            summary.ran[cell.name] = result
            err_path.unlink(missing_ok=True)
            status = "done"
        else:
            atomic_write_text(err_path, error)
            summary.failed[cell.name] = error.strip().splitlines()[-1] if error.strip() else "failed"
            status = "FAILED"
        echo(f"[{len(summary.ran) + len(summary.failed)}/{total}] {status} {cell.name}")

    if local:
        for cell in todo:
            try:
                result = run_cell(cell, grid, str(out))
            except Exception:  # one bad cell must not stop the others
                finished(cell, None, traceback.format_exc())
            else:
                finished(cell, result, None)
        return summary
    _run_on_ray(todo, grid, out, num_cpus, address, finished)
    return summary


def check_address(address: str, timeout: float = 5.0) -> None:
    """Fail fast on a HOST:PORT nobody listens on: Ray's own client retries such an address for minutes.

    "auto" and ray:// client addresses are left to Ray, which resolves them itself.
    """
    if address == "auto" or "://" in address:
        return
    host, colon, port = address.rpartition(":")
    if not colon or not host or not port.isdigit():
        raise GridError(f"address must be auto or HOST:PORT of a Ray head node (ray start --head prints it); "
                        f"got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise GridError(f"no Ray cluster answers at {address} ({exc.strerror or exc}); start one there with "
                        f"`ray start --head --port {port}`, or leave out --address to run on this machine") from None


def _run_on_ray(todo: list[Cell], grid: Grid, out: Path, num_cpus: int | None, address: str | None,
                finished: Callable) -> None:
    try:
        import ray
    except ImportError:
        raise GridError(RAY_MISSING) from None
    if not todo:
        return
    started = not ray.is_initialized()
    if started:
        if address:
            check_address(address)
            ray.init(address=address)
        else:
            ray.init(num_cpus=num_cpus or os.cpu_count(), include_dashboard=False)
    try:
        task = ray.remote(num_cpus=grid.cpus_per_cell, max_retries=0)(run_cell)
        pending = {task.remote(cell, grid, str(out)): cell for cell in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                cell = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # RayTaskError carries the remote traceback in its text
                    finished(cell, None, str(exc))
                else:
                    finished(cell, result, None)
    finally:
        if started:
            ray.shutdown()


def format_summary(grid: Grid, summary: GridSummary, hint: bool = True) -> str:
    """One line per cell (status, success rate where known), then the totals and (with hint) the next command."""
    lines = []
    for cell in grid.cells:
        name = cell.name
        if name in summary.failed:
            lines.append(f"  failed   {name}: {summary.failed[name]}")
            continue
        status = "skipped" if name in summary.skipped else "done"
        result = summary.ran.get(name)
        if result is None:
            try:
                result = json.loads(result_path(cell, summary.out_dir).read_text())
            except (OSError, json.JSONDecodeError):
                result = {}
        sr = result.get("success_rate")
        extra = f"  success {100 * sr:6.2f} %" if isinstance(sr, (int, float)) else ""
        lines.append(f"  {status:<8} {name}{extra}")
    lines.append(f"grid: {len(grid.cells)} cells, {len(summary.ran)} run, {len(summary.skipped)} skipped "
                 f"(result present), {len(summary.failed)} failed -> {summary.out_dir}")
    if summary.failed:
        lines.append(f"tracebacks in {summary.out_dir / 'errors'}; run the grid again to retry the failed cells")
    if hint and any(c.mode == "eval" for c in grid.cells):
        lines.append(f"tables: colson report {summary.out_dir}")
    return "\n".join(lines)


__all__ = ["Cell", "Grid", "GridError", "GridSummary", "parse_grid", "load_grid", "run_grid", "run_cell",
           "result_path", "train_run_dir", "format_summary"]
