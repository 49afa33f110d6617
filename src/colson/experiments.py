"""Experiments: grids run as ordered stages, with selection stages that choose on val what later stages use.

An experiment spec is a grid spec (`colson.grid`) with a `stages` list instead of axes. Each stage is either a
grid (eval or train, the keys of `colson.grid` plus `name`), run into OUT/<name>/ with resume, or a selection:

    stages:
      - name: sweep                          # an eval grid on the val split
        methods: [qsm-a]
        scenarios: [corridor]
        guidance: [["wall:30"], ["wall:100"], ["wall:300"]]
        split: val
        episodes: 1000
      - name: wall                           # a selection: writes OUT/wall.json
        select: sweep                        # the stage (or list of stages) whose cells it chooses among
        by: guidance                         # the candidate axis: guidance, policy or layout
        at_least: {success_rate: 0.0}        # constraints on a candidate's mean metrics (also at_most)
        near_best: {success_rate: 0.005}     # then: within this of the best candidate's value
        rank: [success_rate, -nav_time]      # maximised in turn ("-": minimised); ties keep the listed order
      - name: test
        methods: [qsm-a]
        scenarios: [corridor]
        guidance: [["{wall}"]]               # the chosen guidance terms, spliced into the list

A candidate is the group of the selected stages' cells that share one value of `by` (every other axis, e.g. the
four Table I-II conditions, averaged over, each cell counting once); `rank` may also name the candidate's own
fields (corridor_width, corridor_clearance). Later stages refer to a selection as "{NAME}" (its `by` value:
guidance terms are spliced into the list that holds the placeholder, a policy replaces it) or "{NAME.FIELD}" (one
field of the chosen candidate: policy, method, guidance, corridor_width, corridor_clearance); "{out}" anywhere in
a string is the experiment's results folder. A selection is made once: its file is reused on a rerun, so a rerun
resumes the later stages instead of choosing again, and only while its candidates' results are those it was made
among (a seed trained since is an error: delete the file to choose anew).

`report: [STAGE, ...]` beside `stages` names the eval stages whose results make the experiment's tables and figures:
once they are all done, `colson report` on those folders, read as one, writes OUT/report/.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from colson.grid import Cell, Grid, GridError, GridSummary, parse_grid, result_path, run_grid
from colson.io import atomic_write_json

SELECT_KEYS = ("name", "select", "by", "at_least", "at_most", "near_best", "rank")
SELECT_BY = ("guidance", "policy", "layout")
_PLACEHOLDER = re.compile(r"^\{([a-z0-9_-]+)(?:\.([a-z_]+))?\}$")
_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


@dataclass(frozen=True)
class Selection:
    """A selection stage: choose one `by` value among the cells of the stages `sources`."""

    name: str
    sources: tuple[str, ...]
    by: str
    at_least: dict
    at_most: dict
    rank: tuple[str, ...]
    near_best: dict = field(default_factory=dict)
    """metric -> tolerance: after the bounds, only candidates within it of the best value of that metric."""

    def __post_init__(self) -> None:
        if isinstance(self.sources, str):
            object.__setattr__(self, "sources", (self.sources,))


@dataclass
class Stage:
    name: str
    spec: dict | None = None
    """The grid keys of a grid stage (placeholders unresolved); None for a selection."""
    selection: Selection | None = None
    base_dir: Path | None = None
    """Folder that a train stage's relative `config` paths are read from (the spec's)."""


def is_experiment(spec) -> bool:
    return isinstance(spec, dict) and "stages" in spec


@dataclass
class Experiment:
    stages: list[Stage]
    report: tuple[str, ...] = ()
    """Eval stages whose folders `colson report` reads into OUT/report/."""


def parse_experiment(spec: dict, base_dir: Path | None = None) -> Experiment:
    """Validate the stage list (names, references, selection keys) and the report's stages; grid keys are
    checked when a stage is expanded, once the selections it refers to exist (`expand`)."""
    unknown = sorted(set(spec) - {"stages", "report"})
    if unknown:
        raise GridError(f"an experiment spec has the keys stages and report; got also {', '.join(map(str, unknown))}")
    raw = spec["stages"]
    if not isinstance(raw, list) or not raw:
        raise GridError("'stages' must list at least one stage")
    stages: list[Stage] = []
    seen: dict[str, Stage] = {}
    for k, entry in enumerate(raw):
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) or not _NAME.match(entry["name"]):
            raise GridError(f"stage {k + 1}: a mapping with a 'name' of lower-case letters, digits, - and _")
        name = entry["name"]
        if name in seen or name == "out":
            raise GridError(f"stage {name!r}: names must be unique and not 'out'")
        if "select" in entry:
            stage = Stage(name, selection=_parse_selection(entry, seen))
        else:
            stage = Stage(name, spec={key: v for key, v in entry.items() if key != "name"}, base_dir=base_dir)
            for ref in _references(stage.spec):
                if ref not in seen or seen[ref].selection is None:
                    raise GridError(f"stage {name!r} refers to {{{ref}}}, which is not an earlier selection stage")
        seen[name] = stage
        stages.append(stage)
    report = spec.get("report", [])
    report = [report] if isinstance(report, str) else report
    for name in report:
        if name not in seen or seen[name].spec is None or seen[name].spec.get("mode", "eval") != "eval":
            raise GridError(f"'report' lists eval stages of this experiment; {name!r} is not one")
    return Experiment(stages, tuple(report))


def load_experiment(path: str | os.PathLike) -> Experiment:
    """Read an experiment spec (YAML); relative `config` paths are taken from its folder, as `load_grid` does."""
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise GridError(f"{path}: not a YAML/JSON file ({exc})") from None
    return parse_experiment(spec, base_dir=path.parent)


def default_out(path: str | os.PathLike) -> Path:
    """Results beside the spec: experiments/density.yaml -> experiments/density/."""
    path = Path(path)
    return path.parent / path.stem


def _parse_selection(entry: dict, seen: dict[str, Stage]) -> Selection:
    name = entry["name"]
    unknown = sorted(set(entry) - set(SELECT_KEYS))
    if unknown:
        raise GridError(f"selection {name!r}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(SELECT_KEYS)}")
    sources = entry["select"] if isinstance(entry["select"], list) else [entry["select"]]
    for source in sources:
        if source not in seen or seen[source].spec is None or seen[source].spec.get("mode", "eval") != "eval":
            raise GridError(f"selection {name!r}: 'select' must name earlier eval stages; got {source!r}")
    by = entry.get("by")
    if by not in SELECT_BY:
        raise GridError(f"selection {name!r}: 'by' must be one of {', '.join(SELECT_BY)}; got {by!r}")
    bounds = {}
    for key in ("at_least", "at_most", "near_best"):
        value = entry.get(key, {})
        if not isinstance(value, dict) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                  for v in value.values()):
            raise GridError(f"selection {name!r}: {key!r} maps metric names to numbers; got {value!r}")
        bounds[key] = dict(value)
    rank = entry.get("rank")
    rank = [rank] if isinstance(rank, str) else rank
    if not rank or not all(isinstance(r, str) and r.lstrip("-") for r in rank):
        raise GridError(f"selection {name!r}: 'rank' lists the metrics or fields to maximise in turn ('-NAME' to "
                        f"minimise); got {entry.get('rank')!r}")
    return Selection(name, tuple(sources), by, bounds["at_least"], bounds["at_most"], tuple(rank),
                     bounds["near_best"])


def _references(value) -> set[str]:
    if isinstance(value, str):
        m = _PLACEHOLDER.match(value)
        return {m.group(1)} - {"out"} if m else set()
    if isinstance(value, dict):
        return set().union(*(_references(v) for v in value.values())) if value else set()
    if isinstance(value, list):
        return set().union(*(_references(v) for v in value)) if value else set()
    return set()


def _substitute(value, chosen: dict[str, dict], out: str):
    """The stage spec with its placeholders replaced (module docstring)."""
    if isinstance(value, dict):
        return {k: _substitute(v, chosen, out) for k, v in value.items()}
    if isinstance(value, list):
        items = []
        for v in value:
            new = _substitute(v, chosen, out)
            if isinstance(v, str) and _PLACEHOLDER.match(v) and isinstance(new, list):
                items.extend(new)  # guidance terms, spliced
            else:
                items.append(new)
        return items
    if isinstance(value, str):
        m = _PLACEHOLDER.match(value)
        if m and m.group(1) != "out":
            record = chosen[m.group(1)]
            field = m.group(2) or record["by"]
            if field == "layout":
                raise GridError(f"{value}: a layout selection is used field by field, "
                                f"{{{m.group(1)}.corridor_width}} and {{{m.group(1)}.corridor_clearance}}")
            if field not in record["chosen"]:
                raise GridError(f"{value}: the selection has no field {field!r}; it has "
                                f"{', '.join(record['chosen'])}")
            return record["chosen"][field]
        return value.replace("{out}", out)
    return value


def _candidate(cell: Cell, by: str) -> dict:
    from colson.sim.state import SimParams

    if by == "guidance":
        return {"guidance": list(cell.guidance)}
    if by == "policy":
        return {"policy": cell.policy, "method": cell.method}
    width = SimParams.corridor_width if cell.corridor_width is None else cell.corridor_width
    offset = SimParams.corridor_offset if cell.corridor_offset is None else cell.corridor_offset
    return {"corridor_width": width, "corridor_clearance": round(width / 2 - SimParams.robot_radius - offset, 3)}


def select(selection: Selection, sources: list[tuple[Grid, Path]]) -> dict:
    """Group the source stages' cells (each stage's grid and results folder) by candidate, average their
    metrics, keep those within the bounds and near the best, and take the first by `rank` (ties: the candidate
    listed first). Returns the record written to NAME.json."""
    groups: dict[str, dict] = {}
    for grid, results_dir in sources:
        for cell in grid.cells:
            cand = _candidate(cell, selection.by)
            key = json.dumps(cand, sort_keys=True)
            group = groups.setdefault(key, {"candidate": cand, "cells": [], "results": []})
            group["cells"].append(cell.name)
            group["results"].append(json.loads(result_path(cell, results_dir).read_text()))
    rows = []
    for order, group in enumerate(groups.values()):
        metrics = {}
        for k in group["results"][0]:
            values = [r.get(k) for r in group["results"]]
            if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
                metrics[k] = sum(values) / len(values)
        rows.append({"candidate": group["candidate"], "metrics": metrics, "cells": group["cells"], "order": order})

    def value(row, name):
        if name in row["candidate"]:
            return row["candidate"][name]
        if name not in row["metrics"]:
            raise GridError(f"selection {selection.name!r}: {name!r} is neither a metric of the results nor a "
                            f"field of the candidates ({', '.join(row['candidate'])})")
        return row["metrics"][name]

    def bounded(row):
        return (all(value(row, k) >= v for k, v in selection.at_least.items())
                and all(value(row, k) <= v for k, v in selection.at_most.items()))

    inside = [r for r in rows if bounded(r)]
    best = {k: max(value(r, k) for r in inside) for k in selection.near_best} if inside else {}

    def admissible(row):
        return bounded(row) and all(value(row, k) >= best[k] - tol for k, tol in selection.near_best.items())

    def key(row):
        return tuple(-value(row, r) if not r.startswith("-") else value(row, r[1:]) for r in selection.rank) + (
            row["order"],)

    kept = sorted((r for r in rows if admissible(r)), key=key)
    if not kept:
        raise GridError(f"selection {selection.name!r}: no candidate of stage {', '.join(selection.sources)} "
                        f"meets at_least {selection.at_least} and at_most {selection.at_most}; widen the sweep")
    chosen = dict(kept[0]["candidate"])
    return {"name": selection.name, "sources": list(selection.sources), "by": selection.by, "chosen": chosen,
            "rule": {"at_least": selection.at_least, "at_most": selection.at_most,
                     "near_best": selection.near_best, "rank": list(selection.rank)},
            "candidates": [{**r["candidate"], **{k: r["metrics"][k] for k in _shown(selection) if k in r["metrics"]},
                            "admissible": admissible(r)} for r in rows]}


def _shown(selection: Selection) -> list[str]:
    names = [r.lstrip("-") for r in selection.rank] + [*selection.at_least, *selection.at_most, *selection.near_best]
    return list(dict.fromkeys([*names, "success_rate", "collision_rate", "nav_time", "avg_return"]))


def expand(stage: Stage, out: Path, chosen: dict[str, dict]) -> Grid:
    """A grid stage with its placeholders resolved, as a `Grid`."""
    spec = _substitute(stage.spec, chosen, str(out))
    try:
        return parse_grid(spec, base_dir=stage.base_dir)
    except GridError as exc:
        raise GridError(f"stage {stage.name!r}: {exc}") from None


@dataclass
class StageReport:
    name: str
    grid: Grid | None = None
    summary: GridSummary | None = None
    chosen: dict | None = None


def run_experiment(experiment: Experiment, out: str | os.PathLike, local: bool = False,
                   num_cpus: int | None = None, address: str | None = None,
                   echo: Callable[[str], None] = print) -> list[StageReport]:
    """Run the stages in order, each grid into OUT/<name>/ (finished cells skipped), each selection into
    OUT/<name>.json (reused when present), then the report. Stops at the first stage with a failed cell."""
    stages = experiment.stages
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    chosen: dict[str, dict] = {}
    grids: dict[str, Grid] = {}
    reports = []
    for stage in stages:
        if stage.selection is not None:
            path = out / f"{stage.name}.json"
            fresh = select(stage.selection, [(grids[s], out / s) for s in stage.selection.sources])
            if path.is_file():
                record = json.loads(path.read_text())
                _check_same_candidates(record, fresh, path)
            else:
                record = fresh
                atomic_write_json(path, record)
            chosen[stage.name] = record
            echo(f"stage {stage.name}: chose {json.dumps(record['chosen'])} -> {path}")
            reports.append(StageReport(stage.name, chosen=record))
            continue
        grid = grids[stage.name] = expand(stage, out, chosen)
        echo(f"stage {stage.name}: {_cells(grid)} -> {out / stage.name}")
        summary = run_grid(grid, out / stage.name, local=local, num_cpus=num_cpus, address=address, echo=echo)
        reports.append(StageReport(stage.name, grid=grid, summary=summary))
        if summary.failed:
            return reports
    if experiment.report:
        from colson.eval.report import write_report

        written = write_report([out / name for name in experiment.report], out / "report")
        echo(f"report: {len(written)} files -> {out / 'report'}")
    return reports


def _cells(grid: Grid) -> str:
    return f"{len(grid.cells)} cell{'' if len(grid.cells) == 1 else 's'}"


def _check_same_candidates(stored: dict, fresh: dict, path: Path) -> None:
    """A stored selection is reused only over the results it was made among: when the source stages now hold
    others (a seed trained since, a cell re-made), choosing again could pick differently, so it is an error."""
    was, now = stored.get("candidates", []), json.loads(json.dumps(fresh["candidates"]))
    if was != now:
        what = (f"{len(was)} candidates then, {len(now)} now" if len(was) != len(now)
                else "its candidates' results differ")
        raise GridError(f"{path}: the selection was made among other results ({what}); delete the file to "
                        f"choose anew")


def dry_run(experiment: Experiment, out: str | os.PathLike) -> list[str]:
    """Per stage, its cells and whether each is done; a stage after a selection not yet made is listed with the
    selection's first candidate standing in, and says so."""
    stages = experiment.stages
    out = Path(out)
    lines: list[str] = []
    chosen: dict[str, dict] = {}
    grids: dict[str, Grid] = {}
    for stage in stages:
        if stage.selection is not None:
            path = out / f"{stage.name}.json"
            if path.is_file():
                chosen[stage.name] = json.loads(path.read_text())
                lines.append(f"stage {stage.name}: chose {json.dumps(chosen[stage.name]['chosen'])} ({path})")
            else:
                first = grids[stage.selection.sources[0]].cells[0]
                chosen[stage.name] = {"by": stage.selection.by, "chosen": _candidate(first, stage.selection.by),
                                      "pending": True}
                lines.append(f"stage {stage.name}: selection by {stage.selection.by} among the cells of "
                             f"{', '.join(stage.selection.sources)}, not made yet (rank {list(stage.selection.rank)})")
            continue
        grid = grids[stage.name] = expand(stage, out, chosen)
        pending = sorted(r for r in _references(stage.spec) if chosen[r].get("pending"))
        note = f" (cells shown with the first candidate of {', '.join(pending)})" if pending else ""
        lines.append(f"stage {stage.name}: {_cells(grid)} -> {out / stage.name}{note}")
        for cell in grid.cells:
            done = "done" if result_path(cell, out / stage.name).is_file() else "todo"
            lines.append(f"  {done}  {cell.name}  ({cell.command()})")
    if experiment.report:
        lines.append(f"report: stages {', '.join(experiment.report)} -> {out / 'report'}")
    return lines


__all__ = ["Experiment", "Selection", "Stage", "StageReport", "is_experiment", "parse_experiment", "load_experiment",
           "default_out", "expand", "select", "run_experiment", "dry_run"]
