"""Regenerate the paper's tables and figure from a directory of ``colson eval --json`` results.

Each ``*.json`` file at the top level of the results directory is one evaluation run: aggregated metrics at
the top level (rates as fractions) and a ``config`` object saying which cell of which table the run fills.
Runs that differ only in ``config.seed`` are the seeds of one cell and are reduced to mean ± population std
(:func:`colson.eval.social_metrics.aggregate_seeds`). Runs of one training seed that differ in ``config.eval_seed``
(the sampling seed, e.g. a grid over seeds of one fixed policy) are repeats: they are pooled into that seed's
value first (rates and metrics weighted by episodes, exec. time by successful episodes), so the ± stays a spread
over training seeds. What is written, to ``results_dir/report`` unless told
otherwise:

- Table I / II (circle crossing, 5 ORCA / social-force pedestrians): methods by visible and invisible
  success, collision, exec. time and return, as ``table1_orca_circle.{md,tex}`` and ``table2_sf_circle``;
- Table III (corridor): success, Col-P, Col-W, exec. time, return, without and with guidance;
- Table IV (companion): success, collision, exec. time, return and Fréchet distance;
- composed guidance (corridor_companion, wall and companion terms together; the paper has no such table):
  Table III's columns and the Fréchet distance;
- the success rate against the number of pedestrians (circle crossing, visible and invisible panels), one
  ``fig_success_vs_humans_<model>.{png,svg}`` per pedestrian model with at least two crowd sizes;
- ``training_curves.{png,svg}`` from the ``*.csv`` training logs at the top level (success rate against
  episodes);
- ``report.md``, all of the above on one page.

A table or figure whose results are absent is skipped; a directory from which nothing can be made, or any
file that cannot be read as described, raises :class:`ReportError` naming the file and the problem.
"""

from __future__ import annotations

import csv
import json
import math
import re
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from colson.eval.social_metrics import aggregate_seeds
from colson.io import atomic_savefig, atomic_write_text

RATE_KEYS = ("success_rate", "collision_rate", "human_collision_rate", "wall_collision_rate", "timeout_rate")
"""Required metrics that are fractions in [0, 1]."""
VALUE_KEYS = ("nav_time", "avg_return", "total_reward", "danger_frequency", "min_separation", "episodes_per_s")
"""Required metrics that are numbers (null or NaN where undefined, e.g. no danger steps)."""
OPTIONAL_VALUE_KEYS = ("frechet_distance",)
HUMAN_MODELS = ("orca", "sf")
TABLE_HUMANS = 5
"""Crowd size of Tables I and II."""

# Row order of the paper's Tables I and II, on names lower-cased and stripped of punctuation.
PAPER_ORDER = ("orca", "bc", "awr", "cawr", "qvwr", "qwr", "awac", "dipo", "qvpo", "qsm", "qsma")


class ReportError(ValueError):
    """A results directory that cannot be turned into a report; the message names the file and the problem."""


@dataclass(frozen=True)
class RunConfig:
    """The ``config`` object of a results file: which table cell the run fills and how it was made."""

    policy: str
    method: str
    """Display name, the table's row label."""
    seed: int | None
    human_model: str
    visible: bool
    humans: int
    scenario: str
    guidance: str | None
    """The terms, e.g. "wall:300"; with " best-of-N" appended for runs of N guided chains per robot
    (`guidance_samples` in the file, optional, 1 where absent)."""
    episodes: int
    first_case: int
    command: str | None
    """The exact command line, quoted under each table (null when it was not recorded)."""
    eval_seed: int = 0
    """Sampling seed (`colson eval --seed`); optional in the file, 0 where absent."""


@dataclass(frozen=True)
class Result:
    """One evaluation run: its file, its metrics (every top-level key but config) and its config."""

    path: Path
    metrics: dict
    config: RunConfig


# ---------------------------------------------------------------------------------------------------------------
# Loading and validation


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


_CONFIG_CHECKS: dict[str, tuple[str, Callable]] = {
    "policy": ("a string", lambda v: isinstance(v, str) and v != ""),
    "method": ("a non-empty string", lambda v: isinstance(v, str) and v != ""),
    "seed": ("an integer or null", lambda v: v is None or _is_int(v)),
    "human_model": ("one of orca, sf", lambda v: v in HUMAN_MODELS),
    "visible": ("true or false", lambda v: isinstance(v, bool)),
    "humans": ("an integer >= 0", lambda v: _is_int(v) and v >= 0),
    "scenario": ("a non-empty string", lambda v: isinstance(v, str) and v != ""),
    "guidance": ("a string or null", lambda v: v is None or isinstance(v, str)),
    "episodes": ("an integer >= 1", lambda v: _is_int(v) and v >= 1),
    "first_case": ("an integer >= 0", lambda v: _is_int(v) and v >= 0),
    "command": ("a string or null", lambda v: v is None or isinstance(v, str)),
}


def _validate(path: Path, obj) -> Result:
    if not isinstance(obj, dict):
        raise ReportError(f"{path}: expected one JSON object, got {type(obj).__name__}")
    required = ("episodes", *RATE_KEYS, *VALUE_KEYS, "config")
    missing = [k for k in required if k not in obj]
    if missing:
        raise ReportError(f"{path}: missing required key(s) {', '.join(missing)}")
    if not (_is_int(obj["episodes"]) and obj["episodes"] >= 1):
        raise ReportError(f"{path}: 'episodes' must be an integer >= 1; got {obj['episodes']!r}")
    for key in RATE_KEYS:
        v = obj[key]
        if not (_is_number(v) and 0.0 <= v <= 1.0):
            raise ReportError(f"{path}: '{key}' must be a fraction in [0, 1]; got {v!r}")
    for key in VALUE_KEYS + OPTIONAL_VALUE_KEYS:
        if key in obj and not (obj[key] is None or _is_number(obj[key])):
            raise ReportError(f"{path}: '{key}' must be a number or null; got {obj[key]!r}")
    config = obj["config"]
    if not isinstance(config, dict):
        raise ReportError(f"{path}: 'config' must be an object; got {config!r}")
    missing = [k for k in _CONFIG_CHECKS if k not in config]
    if missing:
        raise ReportError(f"{path}: config is missing key(s) {', '.join(missing)}")
    for key, (expected, ok) in _CONFIG_CHECKS.items():
        if not ok(config[key]):
            raise ReportError(f"{path}: config '{key}' must be {expected}; got {config[key]!r}")
    eval_seed = config.get("eval_seed", 0)
    if not _is_int(eval_seed):
        raise ReportError(f"{path}: config 'eval_seed' must be an integer; got {eval_seed!r}")
    samples = config.get("guidance_samples", 1)
    if not (_is_int(samples) and samples >= 1):
        raise ReportError(f"{path}: config 'guidance_samples' must be an integer >= 1; got {samples!r}")
    fields = {k: config[k] for k in _CONFIG_CHECKS}
    if fields["guidance"] is not None and samples > 1:  # a best-of-N guided run is a row of its own
        fields["guidance"] = f"{fields['guidance']} best-of-{samples}"
    metrics = {k: v for k, v in obj.items() if k != "config"}
    return Result(path=path, metrics=metrics, config=RunConfig(**fields, eval_seed=eval_seed))


def load_results(results_dir: Path) -> list[Result]:
    """Read and validate every ``*.json`` at the top level of ``results_dir``, sorted by file name.

    Raises:
        ReportError: the directory is missing or holds no JSON, or a file is not valid JSON, lacks a
            required key or has a value of the wrong type.
    """
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        what = "is a file, not a folder of results" if results_dir.exists() else "results directory does not exist"
        raise ReportError(f"{results_dir}: {what}")
    files = sorted(results_dir.glob("*.json"))
    if not files:
        raise ReportError(f"{results_dir}: no *.json results (write them with `colson eval --json FILE`)")
    results = []
    for path in files:
        try:
            obj = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ReportError(f"{path}: not a readable JSON file ({exc})") from None
        results.append(_validate(path, obj))
    return results


@dataclass(frozen=True)
class TrainingLog:
    path: Path
    episode: np.ndarray
    """(L,) episode counts."""
    success: np.ndarray
    """(L,) success rates as fractions."""


def _norm(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", name.strip().lower()).strip("_")


def load_training_logs(results_dir: Path) -> list[TrainingLog]:
    """Read the ``*.csv`` training logs at the top level of ``results_dir``.

    A log has an ``episode`` (or ``episodes``) column and a success-rate column: ``success_rate``,
    ``success`` or any column ending in ``success_rate`` (e.g. ``val_success_rate``), holding fractions.
    Rows with an empty success cell (steps logged between evaluations) are skipped. A CSV without an
    episode column is not a training log and is ignored.

    Raises:
        ReportError: a log without a success column, with a non-numeric value, or with a success rate
            outside [0, 1].
    """
    logs = []
    for path in sorted(Path(results_dir).glob("*.csv")):
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header is None:
                continue
            names = [_norm(h) for h in header]
            ep_col = next((i for i, n in enumerate(names) if n in ("episode", "episodes")), None)
            if ep_col is None:
                continue
            exact = [i for i, n in enumerate(names) if n in ("success_rate", "success")]
            suffix = [i for i, n in enumerate(names) if n.endswith("success_rate")]
            if not (exact or suffix):
                raise ReportError(f"{path}: training log has an episode column but no success-rate column "
                                  f"(columns: {', '.join(header)})")
            sr_col = (exact or suffix)[0]
            episode, success = [], []
            for line, row in enumerate(reader, start=2):
                if not row or len(row) <= max(ep_col, sr_col) or row[sr_col].strip() == "":
                    continue
                try:
                    e, s = float(row[ep_col]), float(row[sr_col])
                except ValueError:
                    raise ReportError(f"{path}, line {line}: non-numeric episode or success rate "
                                      f"({row[ep_col]!r}, {row[sr_col]!r})") from None
                if not 0.0 <= s <= 1.0:
                    raise ReportError(f"{path}, line {line}: success rate must be a fraction in [0, 1]; got {s}")
                episode.append(e)
                success.append(s)
        if episode:
            logs.append(TrainingLog(path, np.array(episode), np.array(success)))
    return logs


# ---------------------------------------------------------------------------------------------------------------
# Tables


@dataclass(frozen=True)
class Column:
    key: str
    markdown: str
    latex: str
    scale: float
    digits: int
    better: str
    """Which mean is bold: "max" or "min"."""


SUCCESS = Column("success_rate", "Success [%] ↑", r"Success [\%] $\uparrow$", 100.0, 2, "max")
COLLISION = Column("collision_rate", "Collision [%] ↓", r"Collision [\%] $\downarrow$", 100.0, 2, "min")
COL_P = Column("human_collision_rate", "Col-P [%] ↓", r"Col-P [\%] $\downarrow$", 100.0, 2, "min")
COL_W = Column("wall_collision_rate", "Col-W [%] ↓", r"Col-W [\%] $\downarrow$", 100.0, 2, "min")
TIME = Column("nav_time", "Exec. time [s] ↓", r"Exec. time [s] $\downarrow$", 1.0, 2, "min")
RETURN = Column("avg_return", "Return ↑", r"Return $\uparrow$", 1.0, 3, "max")
FD = Column("frechet_distance", "FD [m] ↓", r"FD [m] $\downarrow$", 1.0, 2, "min")


@dataclass
class Cell:
    results: list[Result]
    """One per training seed, its sampling repeats pooled (`_pool_repeats`)."""
    stats: dict[str, tuple[float, float]]
    runs: list[Result]
    """Every file behind the cell, for the provenance lines."""


@dataclass
class Row:
    label: str
    reference: bool
    cells: list[Cell | None]
    """One per column group; None where the group has no run."""


@dataclass
class Table:
    stem: str
    title: str
    caption: str
    label: str
    groups: list[str]
    """Column-group titles ("Visible", "Invisible"); one empty title for a single group."""
    columns: list[Column]
    rows: list[Row]


def _rank(result: Result) -> int:
    names = (result.config.policy, re.sub(r"\(.*?\)", "", result.config.method))
    ranks = [PAPER_ORDER.index(n) for n in (re.sub(r"[^a-z0-9]", "", s.lower()) for s in names) if n in PAPER_ORDER]
    return min(ranks, default=len(PAPER_ORDER))


def _is_reference(result: Result) -> bool:
    # Rule-based rows ("ORCA (for reference)") are printed but never bolded, as in the paper.
    return _norm(result.config.policy) == "orca" or "reference" in result.config.method.lower()


def _pool_repeats(runs: list[Result]) -> Result:
    """One training seed's runs under several sampling seeds -> one result: every numeric metric weighted by
    episodes (exact for rates on equal case sets), exec. time by successful episodes (exact: it is a mean over
    them; None where no run has a success); a metric that is None in any run is None (as NaN in the seed mean)."""
    if len(runs) == 1:
        return runs[0]
    episodes = np.array([r.metrics["episodes"] for r in runs], float)
    metrics: dict = {"episodes": int(episodes.sum())}
    for key in runs[0].metrics:
        values = [r.metrics.get(key) for r in runs]
        if key == "episodes" or not all(v is None or _is_number(v) for v in values):
            continue
        if key == "nav_time":
            won = [(v, n * r.metrics["success_rate"]) for v, n, r in zip(values, episodes, runs)
                   if v is not None and r.metrics["success_rate"] > 0]
            metrics[key] = float(np.average([v for v, _ in won], weights=[w for _, w in won])) if won else None
        elif any(v is None for v in values):
            metrics[key] = None
        else:
            metrics[key] = float(np.average(values, weights=episodes))
    return Result(path=runs[0].path, metrics=metrics, config=runs[0].config)


def _make_cell(results: list[Result], where: str) -> Cell:
    by_seed: dict = defaultdict(dict)  # training seed -> {sampling seed: run}
    for r in results:
        seed, sampling = r.config.seed, r.config.eval_seed
        if sampling in by_seed[seed]:
            raise ReportError(f"{by_seed[seed][sampling].path} and {r.path} are both {where}, seed {seed}, "
                              f"sampling seed {sampling}; keep one, or give them different seeds")
        by_seed[seed][sampling] = r
    order = sorted(by_seed, key=lambda s: (s is None, s or 0))
    runs = [by_seed[s][e] for s in order for e in sorted(by_seed[s])]
    pooled = [_pool_repeats([by_seed[s][e] for e in sorted(by_seed[s])]) for s in order]
    return Cell(pooled, aggregate_seeds([r.metrics for r in pooled]), runs)


def _circle_table(results: list[Result], model: str, number: int) -> Table | None:
    chosen = [r for r in results if r.config.scenario == "circle_crossing" and r.config.human_model == model
              and r.config.humans == TABLE_HUMANS]
    if not chosen:
        return None
    rows_by_key: dict[tuple, dict[bool, list[Result]]] = defaultdict(lambda: defaultdict(list))
    for r in chosen:
        rows_by_key[(r.config.method, r.config.guidance)][r.config.visible].append(r)
    rows = []
    for (method, guidance), by_vis in sorted(rows_by_key.items(),
                                             key=lambda kv: (_rank(_first(kv[1])), kv[0][0], kv[0][1] or "")):
        label = method if guidance is None else f"{method} + {guidance} guidance"
        cells = [_make_cell(by_vis[vis], f"{label} ({'visible' if vis else 'invisible'})") if by_vis.get(vis)
                 else None for vis in (True, False)]
        rows.append(Row(label, _is_reference(_first(by_vis)), cells))
    crowd = "ORCA" if model == "orca" else "social force"
    caption = f"Numerical comparison in circle crossing scenario with {TABLE_HUMANS} {crowd} pedestrians"
    return Table(stem=f"table{number}_{model}_circle", title=f"Table {'I' * number}: {caption}", caption=caption,
                 label=f"tab:{'orca' if model == 'orca' else 'socialforce'}_circle", groups=["Visible", "Invisible"],
                 columns=[SUCCESS, COLLISION, TIME, RETURN], rows=rows)


def _first(by_group: dict) -> Result:
    return next(r for rs in by_group.values() for r in rs)


def _single_group_table(results: list[Result], scenario: str, stem: str, title: str, caption: str, label: str,
                        columns: list[Column]) -> Table | None:
    chosen = [r for r in results if r.config.scenario == scenario]
    if not chosen:
        return None
    fields = ("method", "guidance", "human_model", "visible", "humans")
    groups: dict[tuple, list[Result]] = defaultdict(list)
    for r in chosen:
        groups[tuple(getattr(r.config, f) for f in fields)].append(r)
    varies = {f: len({k[i] for k in groups}) > 1 for i, f in enumerate(fields)}
    guided = {k[1] for k in groups if k[1] is not None}

    def describe(key: tuple) -> str:
        method, guidance, model, visible, humans = key
        parts = [method] if varies["method"] else []
        if guidance is None:
            parts.append("w/o guidance")
        else:
            parts.append("w/ guidance" + (f" ({guidance})" if len(guided) > 1 else ""))
        if varies["human_model"]:
            parts.append("ORCA" if model == "orca" else "SF")
        if varies["visible"]:
            parts.append("visible" if visible else "invisible")
        if varies["humans"]:
            parts.append(f"{humans} humans")
        return ", ".join(parts)

    def order(item):
        key, rs = item
        return (_rank(rs[0]), key[0], key[1] is not None, key[1] or "", key[2], not key[3], key[4])

    rows = []
    for key, rs in sorted(groups.items(), key=order):
        label_text = describe(key)
        rows.append(Row(label_text, _is_reference(rs[0]), [_make_cell(rs, label_text)]))
    return Table(stem=stem, title=title, caption=caption, label=label, groups=[""], columns=columns, rows=rows)


def build_tables(results: list[Result]) -> list[Table]:
    """The paper's Tables I-IV that the results can fill, in order, then composed guidance (no paper table)."""
    tables = [
        _circle_table(results, "orca", 1),
        _circle_table(results, "sf", 2),
        _single_group_table(results, "corridor", "table3_corridor",
                            "Table III: Numerical comparison in environments with static obstacles",
                            "Numerical comparison in environments with static obstacles", "tab:wall_guidance",
                            [SUCCESS, COL_P, COL_W, TIME, RETURN]),
        _single_group_table(results, "companion", "table4_companion",
                            "Table IV: Numerical comparison for companion tasks",
                            "Numerical comparison for companion tasks", "tab:accompany",
                            [SUCCESS, COLLISION, TIME, RETURN, FD]),
        _single_group_table(results, "corridor_companion", "composed_guidance",
                            "Composed guidance: the hallway with a companion target",
                            "Wall and companion guidance composed, in the hallway with a companion target",
                            "tab:composed_guidance", [SUCCESS, COL_P, COL_W, TIME, RETURN, FD]),
    ]
    return [t for t in tables if t is not None]


def _value(cell: Cell | None, col: Column) -> tuple[float, float] | None:
    if cell is None or col.key not in cell.stats:
        return None
    if col is TIME:
        # Time counts successful episodes only; a seed without any holds the time limit, not a time (n/a).
        times = [r.metrics["nav_time"] for r in cell.results if r.metrics["success_rate"] > 0]
        if not times:
            return math.nan, math.nan
        return float(np.mean(times)), float(np.std(times))
    mean, std = cell.stats[col.key]
    return mean * col.scale, std * col.scale


def _seed_note(cell: Cell | None, col: Column) -> str:
    """' (k of n seeds)' where the mean leaves seeds out: an exec. time over the seeds with any success."""
    if cell is None or col is not TIME or col.key not in cell.stats:
        return ""
    used = sum(r.metrics["success_rate"] > 0 for r in cell.results)
    return f" ({used} of {len(cell.results)} seeds)" if 0 < used < len(cell.results) else ""


def _bold_mask(table: Table) -> list[list[list[bool]]]:
    """[row][group][column] True where the (displayed) mean is the best among the non-reference rows."""
    mask = [[[False] * len(table.columns) for _ in table.groups] for _ in table.rows]
    for g in range(len(table.groups)):
        for c, col in enumerate(table.columns):
            shown = {}
            for i, row in enumerate(table.rows):
                v = _value(row.cells[g], col)
                if not row.reference and v is not None and math.isfinite(v[0]):
                    shown[i] = round(v[0], col.digits)
            if len(shown) < 2:
                continue
            best = (max if col.better == "max" else min)(shown.values())
            for i, v in shown.items():
                mask[i][g][c] = v == best
    return mask


def _fmt(v: tuple[float, float] | None, digits: int, bold: bool, latex: bool) -> str:
    if v is None:
        return "--" if latex else "–"
    mean, std = v
    if not math.isfinite(mean):
        return "n/a"
    m, s = f"{mean:.{digits}f}", f"{std:.{digits}f}"
    if latex:
        return rf"$ \mathbf{{{m}}} \pm \mathbf{{{s}}} $" if bold else rf"$ {m} \pm {s} $"
    return f"**{m} ± {s}**" if bold else f"{m} ± {s}"


def _provenance(table: Table) -> list[str]:
    """One line per cell: which runs (seeds, episodes) fill it, then their command lines."""
    lines = []
    for row in table.rows:
        for group, cell in zip(table.groups, row.cells):
            if cell is None:
                continue
            where = f"{row.label}, {group.lower()}" if group else row.label
            seeds = [r.config.seed for r in cell.results]
            seed_text = "no seed" if seeds == [None] else "seeds " + ", ".join(
                "none" if s is None else str(s) for s in seeds)
            if len(cell.runs) > len(cell.results):
                sampling = sorted({r.config.eval_seed for r in cell.runs})
                seed_text += f", sampling seeds {', '.join(map(str, sampling))} pooled"
            cases = sorted({(r.config.first_case, r.config.episodes) for r in cell.runs})
            span = "; ".join(f"cases {a}..{a + n - 1}" for a, n in cases)
            lines.append(f"{where}: {seed_text} ({span})")
            lines.extend(f"    {r.config.command or f'(command not recorded; {r.path.name})'}" for r in cell.runs)
    return lines


STD_NOTE = ("Mean ± population std (ddof = 0) over seeds; a single seed shows ± 0. Rates in %, exec. time over "
            "successful episodes only, so a seed without any success has no time and is left out of its mean "
            "(marked 'k of n seeds').")


def table_markdown(table: Table) -> str:
    """The table as a GitHub-flavoured Markdown section, with the commands that produced each row."""
    mask = _bold_mask(table)
    headers = ["Method"] + [f"{g} {c.markdown}".strip() for g in table.groups for c in table.columns]
    out = [f"## {table.title}", "", "| " + " | ".join(headers) + " |",
           "|" + "|".join([":--"] + [":-:"] * (len(headers) - 1)) + "|"]
    for i, row in enumerate(table.rows):
        cells = [row.label.replace("|", r"\|")]
        for g, cell in enumerate(row.cells):
            cells += [_fmt(_value(cell, col), col.digits, mask[i][g][c], latex=False) + _seed_note(cell, col)
                      for c, col in enumerate(table.columns)]
        out.append("| " + " | ".join(cells) + " |")
    out += ["", STD_NOTE, "", "Produced by:", "",
            "```"] + _provenance(table) + ["```", ""]
    return "\n".join(out)


_LATEX_SPECIAL = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
                  "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(ch, ch) for ch in text)


def table_latex(table: Table) -> str:
    """The table as a LaTeX float in the paper's layout (booktabs), commands as trailing comments."""
    mask = _bold_mask(table)
    n = len(table.columns)
    two = len(table.groups) > 1
    # Two groups get an empty spacer column between them, like the paper's lccccccccc.
    spec = "l" + ("c" * n + "c" + "c" * n if two else "c" * n)
    env = "table*" if two else "table"
    out = ["% Requires \\usepackage{booktabs}.", f"\\begin{{{env}}}[ht]", "    \\centering",
           f"    \\caption{{{_latex_escape(table.caption)}}}", f"    \\label{{{table.label}}}",
           f"    \\begin{{tabular}}{{{spec}}}", "        \\toprule"]
    if two:
        out.append(f"        & \\multicolumn{{{n}}}{{c}}{{{table.groups[0]}}} & & "
                   f"\\multicolumn{{{n}}}{{c}}{{{table.groups[1]}}} \\\\")
        out.append(f"        \\cmidrule{{2-{n + 1}}} \\cmidrule{{{n + 3}-{2 * n + 2}}}")
        header = " & ".join(c.latex for c in table.columns)
        out.append(f"        Method & {header} & & {header} \\\\")
    else:
        out.append("        Method & " + " & ".join(c.latex for c in table.columns) + " \\\\")
    out.append("        \\midrule")
    for i, row in enumerate(table.rows):
        groups = []
        for g, cell in enumerate(row.cells):
            groups.append(" & ".join(_fmt(_value(cell, col), col.digits, mask[i][g][c], latex=True)
                                     + _seed_note(cell, col) for c, col in enumerate(table.columns)))
        out.append(f"        {_latex_escape(row.label)} & " + " & & ".join(groups) + " \\\\")
    out += ["        \\bottomrule", "    \\end{tabular}", f"\\end{{{env}}}",
            f"% {STD_NOTE}", "% Produced by:"]
    out += [f"% {line}" for line in _provenance(table)]
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------------------------------
# Figures


def _figure(figsize: tuple[float, float]):
    # A bare Figure on an Agg canvas: no pyplot state, no backend switch for the caller, no display needed.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, out_dir: Path, stem: str) -> list[Path]:
    # Same results, same bytes: no date in the SVG and fixed SVG element ids, so a regenerated report only
    # shows up in a diff where a number moved.
    from matplotlib import rc_context

    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.svg"]
    with rc_context({"svg.hashsalt": "colson"}):
        for p in paths:
            atomic_savefig(fig, p, dpi=150, bbox_inches="tight",
                           metadata={"Date": None} if p.suffix == ".svg" else None)
    return paths


def _method_colour(k: int, n: int):
    """The k-th of n distinct colours: matplotlib's ten cycle colours, then tab20's lighter shades, so that no two
    methods of one figure share a colour up to 20 methods."""
    if n <= 10:
        return f"C{k}"
    from matplotlib import colormaps

    return colormaps["tab20"]((2 * k + (k >= 10)) % 20)  # dark shades first (tab10's), then the light ones


def plot_success_vs_humans(results: list[Result], out_dir: Path) -> list[Path]:
    """Success rate against crowd size for the unguided circle-crossing runs, one figure per pedestrian model.

    Upper panel visible, lower panel invisible (the paper's figure layout); one line per method with its
    seed mean and ± std error bars. A model needs at least two crowd sizes to get a figure.
    """
    written = []
    for model in HUMAN_MODELS:
        chosen = [r for r in results if r.config.scenario == "circle_crossing" and r.config.human_model == model
                  and r.config.guidance is None]
        if len({r.config.humans for r in chosen}) < 2:
            continue
        by_method: dict[str, list[Result]] = defaultdict(list)
        for r in chosen:
            by_method[r.config.method].append(r)
        methods = sorted(by_method, key=lambda m: (_rank(by_method[m][0]), m))
        fig = _figure((7.5, 7.0))
        axes = fig.subplots(2, 1, sharex=True)
        crowd = "ORCA" if model == "orca" else "social-force"
        for ax, visible in zip(axes, (True, False)):
            for k, method in enumerate(methods):
                points = defaultdict(list)
                for r in by_method[method]:
                    if r.config.visible == visible:
                        points[r.config.humans].append(r)
                if not points:
                    continue
                xs = sorted(points)
                cells = [_make_cell(points[x], f"{method}, {x} {crowd} humans, "
                                               f"{'visible' if visible else 'invisible'}") for x in xs]
                mean = [100 * c.stats["success_rate"][0] for c in cells]
                std = [100 * c.stats["success_rate"][1] for c in cells]
                # Rule-based reference rows are dashed so the learned methods stand out.
                ls = "--" if _is_reference(by_method[method][0]) else "-"
                ax.errorbar(xs, mean, yerr=std, marker="o", ms=4, capsize=3, lw=1.5, ls=ls,
                            color=_method_colour(k, len(methods)), label=method)
            ax.set_title(f"{'Visible' if visible else 'Invisible'} ({crowd} pedestrians)")
            ax.set_ylabel("Success rate [%]")
            ax.set_ylim(-2, 102)
            ax.grid(alpha=0.3)
            if not ax.lines:
                ax.text(0.5, 0.5, "no results", ha="center", va="center", transform=ax.transAxes, color="0.5")
        axes[1].set_xlabel("Number of pedestrians")
        axes[1].set_xticks(sorted({r.config.humans for r in chosen}))
        handles, labels = axes[0].get_legend_handles_labels()
        h1, l1 = axes[1].get_legend_handles_labels()
        for h, lab in zip(h1, l1):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
        fig.legend(handles, labels, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
        fig.tight_layout()
        written += _save(fig, out_dir, f"fig_success_vs_humans_{model}")
    return written


def plot_training_curves(logs: list[TrainingLog], out_dir: Path) -> list[Path]:
    """Success rate against training episodes, one line per log (labelled by file name)."""
    if not logs:
        return []
    fig = _figure((7.0, 4.0))
    ax = fig.subplots()
    for k, log in enumerate(logs):
        order = np.argsort(log.episode, kind="stable")
        ax.plot(log.episode[order], 100 * log.success[order], lw=1.3, color=f"C{k % 10}", label=log.path.stem)
    ax.set_xlabel("Training episodes")
    ax.set_ylabel("Success rate [%]")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(frameon=False, fontsize="small")
    fig.tight_layout()
    return _save(fig, out_dir, "training_curves")


# ---------------------------------------------------------------------------------------------------------------


def write_report(results_dir: Path | list[Path], out_dir: Path | None = None) -> list[Path]:
    """Write the paper's tables (Markdown and LaTeX) and figures from a results directory (or several, read as
    one: an experiment's stages).

    Args:
        results_dir: directory (or list of them) whose top-level ``*.json`` files are ``colson eval --json``
            outputs and whose top-level ``*.csv`` files (if any) are training logs.
        out_dir: where to write; ``report`` in the (first) results directory by default. Created if needed.

    Returns:
        The files written: per table ``<stem>.md`` and ``<stem>.tex``, the figures as PNG and SVG, the
        README's headline table ``headline.md`` (where the shipped QSM-A's results are all there), and
        ``report.md`` last.

    Raises:
        ReportError: the directory or one of its files is malformed (the message names the file), two
            runs fill the same table cell with the same seed, or no table or figure can be made.
    """
    dirs = [Path(d) for d in ([results_dir] if isinstance(results_dir, (str, Path)) else results_dir)]
    if not dirs:
        raise ReportError("no results directory given")
    results = [r for d in dirs for r in load_results(d)]
    logs = [log for d in dirs for log in load_training_logs(d)]
    results_dir = dirs[0] if len(dirs) == 1 else ", ".join(map(str, dirs))
    tables = build_tables(results)
    out_dir = dirs[0] / "report" if out_dir is None else Path(out_dir)
    created = not out_dir.exists()
    out_dir.mkdir(parents=True, exist_ok=True)

    written: list[Path] = []
    sections = ["# COLSON evaluation report", "", f"From `{results_dir}` ({len(results)} runs).", ""]
    for table in tables:
        md = table_markdown(table)
        for suffix, text in ((".md", md), (".tex", table_latex(table))):
            path = out_dir / f"{table.stem}{suffix}"
            atomic_write_text(path, text)
            written.append(path)
        sections.append(md)
    figures = plot_success_vs_humans(results, out_dir) + plot_training_curves(logs, out_dir)
    if not tables and not figures:
        if created:
            out_dir.rmdir()  # nothing was written: leave no empty folder behind
        found = sorted({(r.config.scenario, r.config.human_model, r.config.humans) for r in results})
        raise ReportError(f"{results_dir}: no result fills a table or figure (found scenario, human model, "
                          f"humans = {found}; tables need circle_crossing with {TABLE_HUMANS} humans, corridor, "
                          "companion or corridor_companion; the figure needs circle_crossing at two or more crowd "
                          "sizes)")
    written += figures
    for fig in figures:
        if fig.suffix == ".png":
            sections += [f"![{fig.stem}]({fig.name})", ""]
    from colson.eval.headline import headline_markdown

    headline = headline_markdown(results, dirs, out_dir)
    if headline:
        path = out_dir / "headline.md"
        atomic_write_text(path, headline + "\n")
        written.append(path)
    report = out_dir / "report.md"
    atomic_write_text(report, "\n".join(sections))
    written.append(report)
    return written
