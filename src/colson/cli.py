"""`colson` command line: argument parsing only, everything else is in colson.api."""

from __future__ import annotations

import re
import signal
import sys
from pathlib import Path

import click

from colson.algos import ALGOS
from colson.guidance import GUIDED_SAMPLERS
from colson.sim.state import HUMAN_MODELS, KINEMATICS, SCENARIOS, SPLITS


# Library messages name config fields; on the command line the options are what the user typed.
_OPTION_OF_FIELD = {"num_humans": "--humans", "first_case": "--first-case", "episodes": "--episodes",
                    "batch_size": "--batch-size", "torch_threads": "--torch-threads", "workers": "--workers",
                    "corridor_width": "--corridor-width", "corridor_offset": "--corridor-offset",
                    "guidance_samples": "--guidance-samples", "seed": "--seed", "train_seed": "--train-seed",
                    "num_episodes": "--episodes", "case": "--case", "method": "--method", "policy": "--policy",
                    "device": "--device"}
_FIELD = re.compile(r"(" + "|".join(_OPTION_OF_FIELD) + r")\b")
DEVICES = ("cpu", "cuda", "auto")  # colson.api.DEVICES, named here so that --help loads no torch
# What a failing command may raise for bad input or a bad file (CheckpointError is a RuntimeError, OSError
# covers an output path through an existing file or a folder that cannot be written).
USER_ERRORS = (ValueError, KeyError, RuntimeError, OSError)


def _fail(exc: Exception):
    message = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    if isinstance(exc, OSError) and exc.filename is not None:
        message = f"{exc.filename}: {exc.strerror}"
    message = " ".join(line.strip() for line in message.splitlines() if line.strip())  # one line, always
    field = _FIELD.match(message)  # "num_humans must be ..." -> "--humans (num_humans) must be ..."
    if field:
        message = f"{_OPTION_OF_FIELD[field.group(1)]} ({field.group(1)}){message[field.end():]}"
    raise click.ClickException(message) from exc


def _guidance_option(ctx, param, terms: tuple[str, ...]) -> tuple[str, ...]:
    """--guidance as typed, once its terms parse (`colson.guidance.parse_guidance`): errors name the option."""
    if terms:
        from colson.guidance import parse_guidance

        try:
            parse_guidance(terms, field="--guidance")
        except ValueError as exc:
            _fail(exc)
    return terms


def _sim_options(f):
    f = click.option("--scenario", type=click.Choice(SCENARIOS), default="circle_crossing", show_default=True)(f)
    f = click.option("--human-model", type=click.Choice(HUMAN_MODELS), default="orca", show_default=True,
                     help="Pedestrian policy: ORCA or social force.")(f)
    f = click.option("--visible/--invisible", default=True, show_default=True,
                     help="Whether pedestrians see the robot.")(f)
    f = click.option("--humans", type=int, default=None, help="Number of pedestrians [scenario default].")(f)
    f = click.option("--kinematics", type=click.Choice(KINEMATICS), default=None,
                     help="Robot kinematics [the policy's own: as it was trained; holonomic for orca].")(f)
    f = click.option("--corridor-width", type=float, default=None,
                     help="Corridor scenario: metres between the walls [SimParams default].")(f)
    f = click.option("--corridor-offset", type=float, default=None,
                     help="Corridor scenario: metres the robot's route runs right of the centre line (0: on it) "
                          "[SimParams default].")(f)
    return f


def _device_option(command: str):
    """--device for `command`; eval and run act on the CPU only, which the help says."""
    if command == "train":
        help_ = ("Torch device: cpu, cuda (an error where torch sees no CUDA device) or auto (cuda where there is "
                 "one, else cpu). The learners act on the CPU for now, so cuda is refused and auto picks cpu.")
    else:
        help_ = ("Torch device. Evaluation acts through the row-exact compiled networks on the CPU, which keep each "
                 "case's bits independent of its batch: cpu and auto run on the CPU, cuda is refused.")
    return click.option("--device", type=click.Choice(DEVICES), default="cpu", show_default=True, help=help_)


def _sim_params(policy, scenario, human_model, visible, humans, kinematics, corridor_width=None,
                corridor_offset=None):
    """The episodes' SimParams; the robot (kinematics unless given, and its holonomic velocity bound) is the one
    `policy` was trained with."""
    from colson import api
    from colson.sim.state import HALLWAY_SCENARIOS, SimParams

    for option, value in (("--corridor-width", corridor_width), ("--corridor-offset", corridor_offset)):
        if value is not None and scenario not in HALLWAY_SCENARIOS:
            raise ValueError(f"{option} applies only to the scenarios with a corridor "
                             f"({', '.join(HALLWAY_SCENARIOS)}); got --scenario {scenario}")
    extra = {k: v for k, v in (("corridor_width", corridor_width), ("corridor_offset", corridor_offset))
             if v is not None}
    kinematics = api.trained_kinematics(policy) if kinematics is None else kinematics
    return SimParams.for_scenario(scenario, humans, human_model=human_model, robot_visible=visible,
                                  kinematics=kinematics,
                                  holonomic_limit=api.trained_holonomic_limit(policy, kinematics), **extra)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="colson-nav", prog_name="colson")
def main():
    """colson: controllable learning-based social navigation."""


@main.command("eval")
@click.option("--policy", default=None, help="orca, constant_velocity, qsm-a, qsm or a checkpoint path [qsm-a].")
@_sim_options
@click.option("--episodes", type=int, default=500, show_default=True)
@click.option("--first-case", type=int, default=0, show_default=True)
@click.option("--split", type=click.Choice(SPLITS), default="test", show_default=True)
@click.option("--guidance", multiple=True, callback=_guidance_option,
              help="NAME[:WEIGHT], repeatable: wall (corridor scenarios), companion (companion scenarios). A bare "
                   "NAME takes the policy's tuned weight (qsm-a: wall 300, companion 60); a policy without one "
                   "needs NAME:WEIGHT.")
@click.option("--guided-sampler", type=click.Choice(GUIDED_SAMPLERS), default="compiled", show_default=True,
              help="Guided chains compiled (each case independent of its batch) or through torch autograd.")
@click.option("--guidance-samples", type=int, default=1, show_default=True,
              help="Guided chains per robot; the one whose action has the lowest weighted guidance cost is executed.")
@click.option("--workers", type=int, default=1, show_default=True)
@click.option("--batch-size", type=int, default=256, show_default=True)
@click.option("--torch-threads", type=int, default=1, show_default=True, help="Per process, diffusion policies.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the policy's sampling noise.")
@click.option("--method", default=None, help="Display name in reports.")
@click.option("--train-seed", type=int, default=None, help="Training seed of the policy (multi-seed tables).")
@click.option("--json", "json_path", type=click.Path(dir_okay=False), default=None, help="Write metrics here.")
@click.option("--csv", "csv_path", type=click.Path(dir_okay=False), default=None, help="Write one row per episode.")
@click.option("--render", "render_path", type=click.Path(dir_okay=False), default=None,
              help="Draw the first episode's trajectories to this PNG/SVG/PDF.")
@click.option("--progress/--no-progress", default=True)
@_device_option("eval")
def eval_cmd(policy, scenario, human_model, visible, humans, kinematics, corridor_width, corridor_offset, episodes,
             first_case, split, guidance, guided_sampler, guidance_samples, workers, batch_size, torch_threads, seed,
             method, train_seed, json_path, csv_path, render_path, progress, device):
    """Evaluate a robot policy and print every metric."""
    from colson import api

    try:
        api.resolve_device(device, "eval")
        for option, path, suffixes in (("--json", json_path, None), ("--csv", csv_path, None),
                                       ("--render", render_path, api.STILL_SUFFIXES)):
            api.check_output_path(path, option, suffixes)
        policy = api.DEFAULT_POLICY if policy is None else policy
        spec = api.EvalSpec(policy=policy,
                            sim=_sim_params(policy, scenario, human_model, visible, humans, kinematics,
                                            corridor_width, corridor_offset),
                            episodes=episodes, first_case=first_case, split=split, seed=seed,
                            guidance=tuple(guidance), workers=workers, batch_size=batch_size,
                            torch_threads=torch_threads, method=method, train_seed=train_seed,
                            guided_sampler=guided_sampler, guidance_samples=guidance_samples)
        result, records = api.evaluate(spec, progress=progress)
    except USER_ERRORS as exc:
        _fail(exc)
    vis = "visible" if visible else "invisible"
    box = " | box robot (|vx|, |vy| <= v_pref)" if spec.sim.holonomic_limit == "box" else ""
    click.echo(f"{spec.policy} | {scenario} | {spec.sim.num_humans} {human_model} pedestrians | robot {vis}{box} | "
               f"{split} cases {first_case}..{first_case + episodes - 1}")
    click.echo(api.format_table(result))  # shown before any file is written, so a failing write loses nothing
    try:
        if json_path is not None:
            api.write_results(result, records, json_path=json_path)
            click.echo(f"wrote {json_path}")
        if csv_path is not None:
            api.write_results(result, records, csv_path=csv_path)
            click.echo(f"wrote {csv_path}")
        if render_path is not None:
            api.render_record(records[0], render_path, title=f"{spec.policy}, case {records[0].case}")
            click.echo(f"wrote {render_path}")
    except USER_ERRORS as exc:
        _fail(exc)


@main.command("run")
@click.option("--out", type=click.Path(file_okay=False), default="colson-output", show_default=True)
@click.option("--episodes", type=int, default=500, show_default=True)
@_device_option("run")
def run_cmd(out, episodes, device):
    """The main job: the shipped default policy on the default scenario; metrics table plus a picture."""
    from colson import api

    try:
        api.resolve_device(device, "run")
        out = api.check_output_path(out, "--out", folder=True)
        sim = _sim_params(api.DEFAULT_POLICY, "circle_crossing", "orca", True, None, None)  # the policy's robot
        result, records = api.evaluate(api.EvalSpec(sim=sim, episodes=episodes), progress=True)
    except USER_ERRORS as exc:
        _fail(exc)
    click.echo(f"{api.DEFAULT_POLICY} | circle_crossing | 5 orca pedestrians | robot visible | "
               f"test cases 0..{episodes - 1}")
    click.echo(api.format_table(result))  # shown before any file is written, so a failing write loses nothing
    try:
        api.write_results(result, records, out / "metrics.json", out / "episodes.csv")
        picture = api.render_record(records[0], out / "trajectory.png",
                                    title=f"{api.DEFAULT_POLICY}, test case {records[0].case}")
    except USER_ERRORS as exc:
        _fail(exc)
    click.echo(f"wrote {out / 'metrics.json'}, {out / 'episodes.csv'}, {picture}")


@main.command("report")
@click.argument("results_dirs", nargs=-1, required=True, type=click.Path())
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Output folder [the first RESULTS_DIR/report].")
@click.option("--verify", is_flag=True, default=False,
              help="Instead: re-run each result file under RESULTS_DIR (and its subfolders) from its recorded config "
                   "and list every case record that differs; exit 1 if any differs or cannot be checked.")
@click.option("--cases", type=click.IntRange(min=1), default=20, show_default=True,
              help="With --verify: first cases per file.")
@click.option("--allow-skipped", is_flag=True, default=False,
              help="With --verify: files that cannot be checked (no per-case records, policy file absent) do not "
                   "fail the run.")
@click.option("--match", multiple=True,
              help="With --verify, repeatable: only the result files whose path contains one of these.")
def report_cmd(results_dirs, out, verify, cases, allow_skipped, match):
    """Tables I-IV (Markdown and LaTeX) and figures from folders of `colson eval --json` files, read as one."""
    import time

    from colson import api

    if not verify:
        try:
            api.check_output_path(out, "--out", folder=True)
            paths = api.report([Path(d) for d in results_dirs], Path(out) if out else None)
        except USER_ERRORS as exc:
            _fail(exc)
        for p in paths:
            click.echo(f"wrote {p}")
        return
    t0 = time.perf_counter()

    def show(v):
        click.echo(f"{v.status:<15}{v.path}" + (f" ({v.cases} cases)" if v.cases else ""))
        for line in v.differences:
            click.echo(f"    {line}")

    try:
        files = [f for d in results_dirs for f in api.result_files(Path(d))
                 if not match or any(m in str(f) for m in match)]
        if not files:
            raise ValueError(f"--match: no result file under {' '.join(results_dirs)} contains {' or '.join(match)}")
        found = api.verify_results(files, cases, progress=show)
    except USER_ERRORS as exc:
        _fail(exc)
    count = {s: sum(v.status == s for v in found) for s in ("identical", "differs", "no-records", "missing-policy")}
    skipped = count["no-records"] + count["missing-policy"]
    click.echo(f"verified {len(found)} result files, {sum(v.cases for v in found)} cases in "
               f"{time.perf_counter() - t0:.0f} s: {count['identical']} identical, {count['differs']} differ, "
               f"{skipped} not checked (no per-case records: {count['no-records']}, policy file absent: "
               f"{count['missing-policy']})")
    if count["differs"] or (skipped and not allow_skipped):
        sys.exit(1)


@main.command("render")
@click.option("--policy", default=None, help="As for eval [qsm-a].")
@_sim_options
@click.option("--case", type=int, default=0, show_default=True, help="Test case to draw.")
@click.option("--guidance", multiple=True, callback=_guidance_option,
              help="NAME[:WEIGHT]; with --compare, drawn beside the unguided run.")
@click.option("--compare/--no-compare", default=False, help="Guided and unguided side by side.")
@click.option("--guided-sampler", type=click.Choice(GUIDED_SAMPLERS), default="compiled", show_default=True,
              help="As for eval.")
@click.option("--guidance-samples", type=int, default=1, show_default=True, help="As for eval.")
@click.option("--seed", type=int, default=0, show_default=True)
@click.option("--out", type=click.Path(dir_okay=False), required=True,
              help="PNG/SVG/PDF picture, or GIF/MP4 animation (not with --compare).")
def render_cmd(policy, scenario, human_model, visible, humans, kinematics, corridor_width, corridor_offset, case,
               guidance, compare, guided_sampler, guidance_samples, seed, out):
    """Draw an episode's trajectories, or animate it (by the --out suffix)."""
    from colson import api

    try:
        api.check_output_path(out, "--out", api.STILL_SUFFIXES if compare else
                              api.STILL_SUFFIXES + api.ANIMATION_SUFFIXES)
        policy = api.DEFAULT_POLICY if policy is None else policy
        sim = _sim_params(policy, scenario, human_model, visible, humans, kinematics, corridor_width, corridor_offset)
        paths = api.render(policy, sim, case, tuple(guidance), compare,
                           seed, Path(out), guided_sampler, guidance_samples)
    except USER_ERRORS as exc:
        _fail(exc)
    for p in paths:
        click.echo(f"wrote {p}")


@main.command("train")
@click.option("--algo", type=click.Choice(list(ALGOS)), default=None,
              help="Learner [the --config file's, else qsm-a].")
@click.option("--config", "config_path", type=click.Path(exists=True, dir_okay=False), default=None,
              help="YAML TrainConfig [configs/ALGO.yaml defaults].")
@click.option("--seed", type=int, default=None, help="Training seed [the config's seed; a preset's is 0].")
@click.option("--episodes", type=int, default=None,
              help="Training episodes [config]; with --resume, extend the run to this many.")
@click.option("--out", type=click.Path(file_okay=False), default=None, help="Run folder.")
@click.option("--resume", "resume_dir", type=click.Path(file_okay=False), default=None,
              help="Continue the run in this folder from its last checkpoint.")
@click.option("--progress/--no-progress", default=True)
@_device_option("train")
@click.argument("overrides", nargs=-1, metavar="[KEY=VALUE]...")
@click.pass_context
def train_cmd(ctx, algo, config_path, seed, episodes, out, resume_dir, progress, device, overrides):
    """Train a policy: Q-score matching (qsm), annealed QSM (qsm-a), or a baseline: DIPO (dipo), AWAC (awac),
    AWR (awr), BC (bc), QVPO (qvpo), QVWR (qvwr), CAWR (cawr, provisional).

    KEY=VALUE pairs change config fields by their dotted names on top of --config (or the preset), checked as
    the file is: `colson train --config configs/qsm-a-cpu.yaml learner.actor_lr=1e-4 sim.num_humans=10`.

    SIGINT (Ctrl-C) or SIGTERM writes a checkpoint to resume from and exits 130 or 143 (128 + the signal); one
    before the first checkpoint (during the pre-fill) leaves nothing to resume."""
    from colson import api

    if resume_dir is not None:
        options = {"algo": "--algo", "config_path": "--config", "seed": "--seed", "out": "--out"}
        given = [option for name, option in options.items()
                 if ctx.get_parameter_source(name) is not click.core.ParameterSource.DEFAULT]
        given += ["KEY=VALUE overrides"] if overrides else []
        if given:
            raise click.UsageError(f"--resume continues a run with its own config; leave out {', '.join(given)} "
                                   "(only --episodes, to extend it, --progress and --device apply)")
    from colson.training import TrainingInterrupted

    try:
        api.check_output_path(out, "--out", folder=True)
        path = api.train(algo, config_path, seed, episodes, out, resume_dir, progress, device=device,
                         raise_on_signal=True, overrides=overrides)
    except TrainingInterrupted as stop:  # checkpoint written; exit as a shell expects of a signalled process
        click.echo(f"run folder: {stop.path.parent} (interrupted, resume with --resume)")
        sys.exit(stop.exit_code)
    except KeyboardInterrupt:  # Ctrl-C before the loop's handler is in place: nothing written to resume from
        click.echo("interrupted before the training loop began; this run wrote no checkpoint", err=True)
        sys.exit(128 + signal.SIGINT)
    except USER_ERRORS as exc:
        _fail(exc)
    state = "interrupted, resume with --resume" if path.name.startswith("last.") else f"policy {path.name}"
    click.echo(f"run folder: {path.parent} ({state})")


@main.command("export")
@click.argument("checkpoint", type=click.Path(dir_okay=False))
@click.option("--out", type=click.Path(dir_okay=False), required=True,
              help="The copy, a .safetensors path (its .json sidecar beside it).")
@click.option("--guidance", multiple=True, callback=_guidance_option,
              help="A tuned weight the copy carries, NAME:WEIGHT (chosen on val); repeat for several. A bare "
                   "--guidance NAME given to eval or run with the copy takes it.")
def export_cmd(checkpoint, out, guidance):
    """Copy a trained policy with its tuned guidance weights: how a policy is shipped or handed on."""
    from colson import api

    try:
        terms = api.parse_guidance(guidance)
        if any(t.weight is None for t in terms):
            raise ValueError("--guidance must give each weight as NAME:WEIGHT here; got "
                             f"{', '.join(t.name for t in terms if t.weight is None)}")
        path = api.export_policy(checkpoint, out, {t.name: t.weight for t in terms})
    except USER_ERRORS as exc:
        _fail(exc)
    click.echo(f"wrote {path} (guidance weights: {api.guidance_weights(str(path)) or 'none'})")


@main.command("grid")
@click.argument("spec_path", type=click.Path(exists=True, dir_okay=False))
@click.option("--out", type=click.Path(file_okay=False), default=None,
              help="Results folder, one JSON per cell [results/SPEC_STEM; an experiment's: beside its spec].")
@click.option("--local", is_flag=True, help="Run the cells one after another in this process, without Ray.")
@click.option("--num-cpus", type=click.IntRange(min=1), default=None, help="CPUs of the local Ray instance [all].")
@click.option("--address", default=None, help="Ray cluster to join (auto or HOST:PORT) instead of a local one.")
@click.option("--dry-run", is_flag=True, help="List the cells and whether each is done; run nothing.")
def grid_cmd(spec_path, out, local, num_cpus, address, dry_run):
    """Run a grid of evaluations or trainings from a YAML/JSON spec, or an experiment (a spec with `stages`,
    colson.experiments); finished cells are skipped on a rerun."""
    import yaml

    from colson import experiments, grid

    if local and address:
        raise click.UsageError("--local runs without Ray; leave out --address")
    try:
        from colson import api

        spec = yaml.safe_load(Path(spec_path).read_text())
        staged = experiments.is_experiment(spec)
        if staged:
            out = Path(out) if out else experiments.default_out(spec_path)
            experiment = experiments.parse_experiment(spec, base_dir=Path(spec_path).parent)
        else:
            out = Path(out) if out else Path("results") / Path(spec_path).stem
            g = grid.parse_grid(spec, base_dir=Path(spec_path).parent)
        if dry_run:
            if staged:
                for line in experiments.dry_run(experiment, out):
                    click.echo(line)
                return
            for cell in g.cells:
                done = "done" if grid.result_path(cell, out).is_file() else "todo"
                click.echo(f"  {done}  {cell.name}  ({cell.command()})")
            click.echo(f"grid: {len(g.cells)} cells -> {out}")
            return
        api.check_output_path(out, "--out", folder=True)
        if staged:
            reports = experiments.run_experiment(experiment, out, local=local, num_cpus=num_cpus, address=address,
                                                 echo=click.echo)
            failed = False
            for r in reports:
                if r.summary is not None:
                    click.echo(grid.format_summary(r.grid, r.summary, hint=False))
                    failed = failed or bool(r.summary.failed)
            if failed:
                sys.exit(1)
            return
        summary = grid.run_grid(g, out, local=local, num_cpus=num_cpus, address=address, echo=click.echo)
    except yaml.YAMLError as exc:
        _fail(ValueError(f"{spec_path}: not a YAML/JSON file ({exc})"))
    except USER_ERRORS as exc:
        _fail(exc)
    click.echo(grid.format_summary(g, summary))
    if summary.failed:
        sys.exit(1)


if __name__ == "__main__":
    sys.exit(main())
