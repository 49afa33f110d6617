"""The library API behind the command line: evaluate, train, report, render.

Each function takes plain values or a config dataclass and returns results; `cli.py` only parses arguments.
"""

from __future__ import annotations

import csv
import functools
import io
import math
import os
import shlex
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from colson.eval import ANIMATION_SUFFIXES, STILL_SUFFIXES
from colson.eval.metrics import CORE_KEYS, aggregate
from colson.eval.provenance import case_records, environment_info, record_differences
from colson.eval.records import EpisodeRecord
from colson.eval.rollouts import ConstantVelocityRobot, OrcaRobot, evaluate as run_evaluation
from colson.guidance import GUIDED_SAMPLERS, check_samples
from colson.io import atomic_write_json, atomic_write_text
from colson.sim.state import MAX_SEED, SPLIT_SIZE, SPLITS, SimParams

BUILTIN_POLICIES = {"orca": OrcaRobot, "constant_velocity": ConstantVelocityRobot}
DEFAULT_POLICY = "qsm-a-crowd"
"""The policy `colson run`, eval and render take without --policy, and the ROS 2 node's default: the one for
deployment, trained among 5-20 pedestrians of both models, visible and invisible (docs/RESULTS.md, "A crowd
policy"); the paper-protocol `qsm-a` is what the paper's tables compare."""
DEFAULT_ALGO = "qsm-a"
"""What `colson train` trains without --algo or --config."""
DEVICES = ("cpu", "cuda", "auto")
"""What --device takes (`resolve_device`)."""
CUDA_COMMANDS: tuple[str, ...] = ()
"""Commands whose work can run on a CUDA device. None yet: evaluation acts through the row-exact compiled
networks (numba, CPU), and the learners hand their actions to numpy and draw their noise from CPU generators."""
GUIDANCE_WEIGHTS_KEY = "guidance_weights"
"""Sidecar key of a policy's tuned guidance weights, {name: weight} (chosen on the val split), which a guidance
term without a weight takes (`guidance_weights`, `fill_guidance_weights`)."""


@dataclass
class EvalSpec:
    """One evaluation: a policy on a range of cases of one scenario."""

    policy: str = DEFAULT_POLICY
    """orca, constant_velocity, a shipped policy name (qsm-a, qsm) or a checkpoint path."""
    sim: SimParams = field(default_factory=SimParams)
    """Scenario, pedestrian model, visibility, number of pedestrians."""
    episodes: int = 500
    """Number of cases."""
    first_case: int = 0
    """First case index of the split."""
    split: str = "test"
    """test (the paper's 500 cases), val or train."""
    seed: int = 0
    """Seeds the policy's sampling noise, per case."""
    guidance: tuple[str, ...] = ()
    """Guidance terms NAME[:WEIGHT], e.g. wall:300 companion:60 (diffusion policies only); a bare NAME takes the
    policy's tuned weight (`guidance_weights`), and is refused for a policy without one."""
    workers: int = 1
    """Worker processes; outcomes equal one worker's (continuous metrics to float32 rounding)."""
    batch_size: int = 256
    """Cases stepped together per worker."""
    torch_threads: int = 1
    """Torch intra-op threads per process for diffusion policies."""
    method: str | None = None
    """Display name in reports (defaults to the policy name)."""
    train_seed: int | None = None
    """Training seed of the evaluated policy, for multi-seed tables (default: a trained policy's own)."""
    guided_sampler: str = "compiled"
    """compiled or torch (`colson.guidance.rollout.GuidedDiffusionRobot`): guided chains compiled, each case
    independent of its batch and worker, or through autograd (the oracle; earlier releases' rows)."""
    guidance_samples: int = 1
    """Guided chains per robot, the one of lowest weighted guidance cost executed (1: the paper's sampler;
    `colson.guidance.rollout.GuidedDiffusionRobot`)."""

    def __post_init__(self) -> None:
        if not (isinstance(self.policy, str) and self.policy):
            raise ValueError(f"policy must be a non-empty string (a rollout policy, a shipped name or a checkpoint "
                             f"path); got {self.policy!r}")
        if not isinstance(self.sim, SimParams):
            raise ValueError(f"sim must be a SimParams; got {type(self.sim).__name__}")
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {', '.join(SPLITS)}; got {self.split!r}")
        for name in ("episodes", "first_case", "workers", "torch_threads", "batch_size", "seed", "guidance_samples"):
            if isinstance(getattr(self, name), bool):  # True is an int to Python, not a count to a user
                raise ValueError(f"{name} must be an integer; got {getattr(self, name)!r}")
        check_seed(self.seed, "seed")
        if self.train_seed is not None:
            check_seed(self.train_seed, "train_seed")
        if self.method is not None and not isinstance(self.method, str):
            raise ValueError(f"method must be a string or None; got {self.method!r}")
        if isinstance(self.guidance, str) or not isinstance(self.guidance, (tuple, list)):
            raise ValueError(f"guidance must be a tuple of NAME[:WEIGHT] strings; got {self.guidance!r}")
        if not (isinstance(self.episodes, int) and self.episodes >= 1):
            raise ValueError(f"episodes must be an integer >= 1; got {self.episodes!r}")
        size = SPLIT_SIZE[self.split]
        if not (isinstance(self.first_case, int) and 0 <= self.first_case < size):
            raise ValueError(f"first_case must be an integer from 0 to {size - 1} (split {self.split!r} has {size} "
                             f"cases); got {self.first_case!r}")
        if self.first_case + self.episodes > size:  # named by episodes: `colson run` has no --first-case
            left = (f"cases {self.first_case}..{size - 1} of split {self.split!r}" if self.first_case
                    else f"split {self.split!r} has {size} cases")
            raise ValueError(f"episodes must be at most {size - self.first_case} ({left}); got {self.episodes}")
        if not (isinstance(self.workers, int) and self.workers >= 1):
            raise ValueError(f"workers must be an integer >= 1; got {self.workers!r}")
        if not (isinstance(self.torch_threads, int) and self.torch_threads >= 1):
            raise ValueError(f"torch_threads must be an integer >= 1; got {self.torch_threads!r}")
        if not (isinstance(self.batch_size, int) and self.batch_size >= 1):
            raise ValueError(f"batch_size must be an integer >= 1; got {self.batch_size!r}")
        parse_guidance(self.guidance)
        if self.guided_sampler not in GUIDED_SAMPLERS:
            raise ValueError(f"guided_sampler must be one of {', '.join(GUIDED_SAMPLERS)}; got {self.guided_sampler!r}")
        check_guidance_samples(self.guidance_samples, self.guidance)


def check_seed(seed, name: str = "seed") -> int:
    """A seed must be an integer in 0..MAX_SEED (numpy's and torch's generators take it); returns it."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"{name} must be an integer in 0..{MAX_SEED}; got {seed!r}")
    return int(seed)


def check_guidance_samples(samples, guidance) -> None:
    """Best-of-N guided chains (EvalSpec.guidance_samples) need an integer N >= 1, and a term to rank them by."""
    if check_samples(samples) > 1 and not guidance:
        raise ValueError(f"guidance_samples ranks guided chains by their cost, so it needs a guidance term; got "
                         f"{samples} without one")


def parse_guidance(terms, weights: dict[str, float] | None = None, policy: str | None = None):
    """`colson.guidance.parse_guidance`, the one parser of guidance terms: 'wall:2' -> Term('wall', 2.0); a bare
    'wall' takes weights['wall'], the policy's tuned weight (`guidance_weights`), or with weights None keeps
    weight None (a check of the terms' form only). Raises ValueError naming what is allowed."""
    from colson.guidance import parse_guidance as parse

    return parse(terms, weights, policy=policy)


def _policy_file(policy: str) -> Path | None:
    """The checkpoint a policy name or path stands for (None for a rollout policy or nothing there)."""
    if policy in BUILTIN_POLICIES:
        return None
    from colson.pretrained import PRETRAINED_DIR, SHIPPED

    path = PRETRAINED_DIR / SHIPPED[policy] if policy in SHIPPED else Path(policy)
    return path if path.suffix == ".safetensors" and path.is_file() else None


def _is_weight(value) -> bool:
    """A guidance weight: a finite number >= 0 (not a bool)."""
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value) and value >= 0


def guidance_weights(policy: str) -> dict[str, float]:
    """The tuned guidance weights a policy carries in its checkpoint's sidecar (key GUIDANCE_WEIGHTS_KEY), which a
    bare guidance term takes: {} for a policy without them, a rollout policy or a path with no checkpoint.

    Raises:
        colson.checkpoint.CheckpointError: the sidecar's entry is not {name: finite number >= 0}.
    """
    import json

    from colson.checkpoint import CheckpointError, sidecar_path
    from colson.guidance import GUIDANCE_NAMES

    path = _policy_file(policy)
    if path is None or not sidecar_path(path).is_file():
        return {}  # load_policy names what is missing
    try:
        meta = json.loads(sidecar_path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}  # load_policy refuses the file
    found = meta.get(GUIDANCE_WEIGHTS_KEY, {}) if isinstance(meta, dict) else {}
    ok = isinstance(found, dict) and all(k in GUIDANCE_NAMES and _is_weight(v) for k, v in found.items())
    if not ok:
        raise CheckpointError(f"{sidecar_path(path)}: {GUIDANCE_WEIGHTS_KEY} must map guidance names "
                              f"({', '.join(GUIDANCE_NAMES)}) to finite numbers >= 0; got {found!r}")
    return {k: float(v) for k, v in found.items()}


def export_policy(checkpoint: str | Path, out: str | Path, weights: dict[str, float] | None = None) -> Path:
    """Write the policy of `checkpoint` (a run's best.safetensors, say) to `out` (.safetensors, sidecar beside it)
    with its tuned guidance weights, {name: weight >= 0} chosen on the val split, which a bare guidance term then
    takes: how a policy is shipped (into `colson.pretrained`) or handed on. The copy is written atomically and
    loads as the original does; the weights replace any the original carried."""
    from colson import checkpoint as ckpt
    from colson.guidance import GUIDANCE_NAMES

    out = Path(out)
    if out.suffix != ".safetensors":
        raise ValueError(f"out must be a .safetensors path; got {str(out)!r}")
    weights = dict(weights or {})
    for name, w in weights.items():
        if name not in GUIDANCE_NAMES:
            raise ValueError(f"guidance weight name must be one of {', '.join(GUIDANCE_NAMES)}; got {name!r}")
        if not _is_weight(w):
            raise ValueError(f"guidance weight {name} must be a finite number >= 0; got {w!r}")
    state, meta, _ = ckpt.load(checkpoint)
    if meta.get("kind") != "policy":
        raise ValueError(f"{checkpoint}: not a policy checkpoint (kind {meta.get('kind')!r}); export a run's "
                         f"best.safetensors")
    meta = {k: v for k, v in meta.items() if k not in ("format_version", "tensor_bytes", "sha256", "has_replay",
                                                          "state")}
    meta[GUIDANCE_WEIGHTS_KEY] = {name: float(w) for name, w in weights.items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    return ckpt.save(out, state, meta)


def fill_guidance_weights(terms, policy: str) -> tuple[str, ...]:
    """The terms with each bare NAME given the policy's tuned weight ('wall' -> 'wall:300' for qsm-a); terms with
    a weight stay as written. Raises ValueError for a bare name the policy has no weight for."""
    terms = tuple(str(t) for t in terms)
    if all(":" in t for t in terms):
        return terms
    parsed = parse_guidance(terms, guidance_weights(policy), policy)
    return tuple(t if ":" in t else f"{name}:{_number_text(w)}" for t, (name, w) in zip(terms, parsed))


def _number_text(x: float) -> str:
    """Shortest text that reads back as x: 300.0 -> '300', 0.1 -> '0.1'."""
    short = f"{x:g}"
    return short if float(short) == x else repr(x)


def check_guidance_applies(terms, sim: SimParams) -> None:
    """Refuse guidance the scenario gives nothing to act on: wall guidance without walls (only the corridor
    scenarios have them), companion guidance without a companion target (`Cost.scenarios` of
    `colson.guidance.COSTS`). A weight of 0 (off) passes."""
    from colson.guidance import COSTS

    for name, weight in parse_guidance(terms):
        cost = COSTS[name]
        if weight != 0 and sim.scenario not in cost.scenarios:
            raise ValueError(f"guidance {name} needs {cost.needs}, which only the {' and '.join(cost.scenarios)} "
                             f"scenarios have; got scenario {sim.scenario}")


def _trained_sim(policy: str) -> dict:
    """The sim section of a policy's sidecar, read without loading the weights; {} for the rollout policies (orca)
    and anything without a readable sidecar, whose loading then says what is wrong."""
    from colson import checkpoint as ckpt

    path = _policy_file(policy)
    try:
        sim = ckpt.read_meta(path).get("config", {}).get("sim", {}) if path is not None else {}
    except (ckpt.CheckpointError, OSError):
        return {}
    return sim if isinstance(sim, dict) else {}


def trained_kinematics(policy: str) -> str:
    """The kinematics a policy name or checkpoint path was trained with (its sidecar's sim.kinematics); holonomic
    for the rollout policies (orca) and anything without a sidecar."""
    kinematics = _trained_sim(policy).get("kinematics", "holonomic")
    return kinematics if isinstance(kinematics, str) else "holonomic"


def trained_holonomic_limit(policy: str, kinematics: str = "holonomic") -> str:
    """The holonomic velocity bound (disc or box) a policy was trained with, for a robot of `kinematics`; disc
    for a unicycle robot, the rollout policies and anything without a sidecar."""
    limit = _trained_sim(policy).get("holonomic_limit", "disc") if kinematics == "holonomic" else "disc"
    return limit if isinstance(limit, str) else "disc"


def check_kinematics(robot, sim: SimParams) -> None:
    """Refuse to run a trained policy under other kinematics than it was trained with (its training config's
    sim.kinematics and sim.holonomic_limit): a holonomic policy's velocities are not unicycle commands, and a
    policy trained to use the box's diagonals would be scored on a robot that cannot. Rollout policies take
    either."""
    trained = getattr(getattr(robot, "policy", None), "config", None)
    if trained is None:
        return
    name = getattr(robot, "name", "the policy")
    if trained.sim.kinematics != sim.kinematics:
        raise ValueError(f"kinematics must be {trained.sim.kinematics} for {name!r}, which was trained with it: its "
                         f"velocities are not {sim.kinematics} commands; got {sim.kinematics}")
    if trained.sim.holonomic_limit != sim.holonomic_limit:
        raise ValueError(f"holonomic_limit must be {trained.sim.holonomic_limit} for {name!r}, which was trained "
                         f"with it; got {sim.holonomic_limit}")


def resolve_device(device: str, command: str) -> str:
    """The torch device a command runs on: cpu, cuda, or auto (cuda where CUDA is available and the command can
    use it, else cpu).

    Raises:
        ValueError: an unknown device; cuda where torch sees no CUDA device; cuda for a command that runs on the
            CPU only (all of them for now, see CUDA_COMMANDS).
    """
    if device not in DEVICES:
        raise ValueError(f"device must be one of {', '.join(DEVICES)}; got {device!r}")
    if device == "cpu" or (device == "auto" and command not in CUDA_COMMANDS):
        return "cpu"
    import torch

    available = torch.cuda.is_available()
    if device == "auto":
        return "cuda" if available else "cpu"
    if not available:
        raise ValueError(f"device must be cpu or auto here: torch {torch.__version__} sees no CUDA device (a CPU "
                         f"build of torch, or no GPU or driver); got 'cuda'")
    if command not in CUDA_COMMANDS:
        why = ("it acts through the row-exact compiled networks, which run on the CPU" if command in ("eval", "run")
               else "its learners act and draw their noise on the CPU")
        raise ValueError(f"device must be cpu or auto for colson {command}, which runs on the CPU only ({why}); "
                         f"got 'cuda'")
    return "cuda"


def make_policy(name: str, guidance: tuple[str, ...] = (), torch_threads: int = 1,
                guided_sampler: str = "compiled", guidance_samples: int = 1):
    """Build a robot policy for rollouts from a name or a checkpoint path (guided_sampler and guidance_samples:
    see EvalSpec). A guidance term without a weight takes the policy's tuned one (`fill_guidance_weights`)."""
    if name in BUILTIN_POLICIES:
        if guidance:
            raise ValueError(f"guidance applies to diffusion policies only, not to {name!r}")
        return BUILTIN_POLICIES[name]()
    import torch

    from colson.eval.rollouts import TrainedRobot
    from colson.guidance.rollout import GuidedDiffusionRobot
    from colson.policy import BestOfNPolicy, GaussianPolicy, load_policy

    torch.set_num_threads(torch_threads)
    try:
        policy = load_policy(name)
    except FileNotFoundError as exc:  # load_policy knows the checkpoints; the rollout policies are named here
        raise FileNotFoundError(f"{exc}; or a rollout policy: {', '.join(BUILTIN_POLICIES)}") from None
    if isinstance(policy, GaussianPolicy):
        if guidance:
            raise ValueError(f"guidance applies to diffusion policies only; {name!r} is a Gaussian policy "
                             f"({policy.config.algo})")
        return TrainedRobot(policy, name=name)
    if isinstance(policy, BestOfNPolicy) and guidance:
        raise ValueError(f"guidance is not available for {name!r} ({policy.config.algo}), whose action is the best "
                         f"of several chains by Q")
    terms = parse_guidance(fill_guidance_weights(guidance, name))
    return GuidedDiffusionRobot(policy, terms, name=name, sampler=guided_sampler, samples=guidance_samples)


def evaluate(spec: EvalSpec, progress: bool = False) -> tuple[dict, list[EpisodeRecord]]:
    """Run an evaluation; returns (result object as written to JSON, episode records).

    Refused before any episode (ValueError): guidance the scenario cannot apply (`check_guidance_applies`), a bare
    guidance term the policy has no tuned weight for, other kinematics than the policy was trained with. The
    result records the guidance with the weights it ran with ('wall' as 'wall:300').
    """
    # fail early, in this process: a bad policy name or checkpoint, guidance it takes no weight for, or that cannot
    # apply here
    robot = make_policy(spec.policy, tuple(spec.guidance), spec.torch_threads, spec.guided_sampler,
                        spec.guidance_samples)
    check_guidance_applies(spec.guidance, spec.sim)
    check_kinematics(robot, spec.sim)
    guidance = fill_guidance_weights(spec.guidance, spec.policy) if spec.guidance else ()
    factory = functools.partial(make_policy, spec.policy, guidance, spec.torch_threads,
                                spec.guided_sampler, spec.guidance_samples)
    train_seed = spec.train_seed
    if train_seed is None and hasattr(robot, "policy"):  # a trained policy knows its own training seed
        train_seed = robot.policy.config.seed
    cases = range(spec.first_case, spec.first_case + spec.episodes)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=spec.episodes, desc="episodes", unit="ep", file=sys.stderr, leave=False)
    records, seconds = run_evaluation(factory, spec.sim, cases, spec.split, spec.batch_size, spec.seed,
                                      spec.workers, bar.update if bar else None)
    if bar:
        bar.close()
    metrics = aggregate(records, spec.sim.time_limit, seconds)
    metrics.update(_extra_metrics(records))
    metrics["config"] = {
        "policy": spec.policy, "method": spec.method or spec.policy, "seed": train_seed,
        "human_model": spec.sim.human_model, "visible": spec.sim.robot_visible, "humans": spec.sim.num_humans,
        "scenario": spec.sim.scenario, "guidance": " ".join(guidance) or None,
        **({"guided_sampler": spec.guided_sampler, "guidance_samples": spec.guidance_samples} if spec.guidance
           else {}), "episodes": spec.episodes,
        "first_case": spec.first_case, "split": spec.split, "eval_seed": spec.seed,
        "command": " ".join(shlex.quote(a) for a in ["colson", *sys.argv[1:]]) if sys.argv else None,
        "sim": asdict(spec.sim), "environment": environment_info(),
    }
    metrics["records"] = case_records(records)
    return metrics, records


def _extra_metrics(records: list[EpisodeRecord]) -> dict:
    try:
        from colson.eval.social_metrics import aggregate_social
    except ImportError:
        return {}
    return aggregate_social(records)


def write_results(result: dict, records: list[EpisodeRecord], json_path=None, csv_path=None) -> None:
    """Write the aggregated object as JSON and one CSV row per episode, atomically. An OSError names the path
    asked for, not the temporary file the atomic write goes through."""
    if json_path:
        with _naming(json_path):
            atomic_write_json(json_path, _json_safe(result))
    if csv_path:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["case", "outcome", "collision_kind", "time", "steps", "return"])
        from colson.eval.metrics import average_return

        for r in records:
            w.writerow([r.case, r.outcome, r.collision_kind, f"{r.time:.2f}", r.steps,
                        f"{average_return(r.rewards, r.discount):.6f}"])
        with _naming(csv_path):
            atomic_write_text(csv_path, buf.getvalue())


class _naming:
    """Re-raise an OSError of a write as one about `path` itself."""

    def __init__(self, path):
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if isinstance(exc, OSError) and exc.filename != str(self.path):
            raise OSError(exc.errno, exc.strerror or str(exc), str(self.path)) from exc
        return False


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def format_table(result: dict) -> str:
    """A plain two-column table of every metric, percentages for rates."""
    lines = []
    for k, v in result.items():
        if k in ("config", "records"):
            continue
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            text = "n/a"
        elif k.endswith("_rate"):
            text = f"{100 * v:.2f} %"
        elif isinstance(v, float):
            text = f"{v:.4f}"
        else:
            text = str(v)
        lines.append(f"{k:<28}{text:>14}")
    return "\n".join(lines)


NAME_MAX = 255
"""Bytes in one file or folder name on the usual file systems (ext4, xfs, btrfs, tmpfs, APFS)."""
TEMP_NAME_EXTRA = 14
"""Bytes the atomic write adds to a file's name for its temporary file (`colson.io`: '.NAME.XXXXXXXX.tmp')."""


def check_output_path(path, option: str, suffixes: tuple[str, ...] | None = None,
                      folder: bool = False) -> Path | None:
    """Refuse, before any work, an output path that cannot be written, with a ValueError naming `option` (a CLI
    option or an argument): an empty path; a suffix outside `suffixes`; a name over NAME_MAX bytes (a file's
    leaving room for its temporary file); an existing folder where a file is asked for (or a file where a
    folder is); a parent that is a file; or a place where nothing can be created, found by creating and
    removing a probe file in the nearest folder that exists (a system folder such as /proc, a read-only
    mount).

    Args:
        path: the output path, or None (nothing to check).
        option: how the message names it.
        suffixes: the allowed suffixes (lower case, with the dot), None for any.
        folder: True for an output folder (created if absent), False for a file.

    Returns:
        the path as a Path (None for None).
    """
    if path is None:
        return None
    what = "folder" if folder else "file"
    if not isinstance(path, (str, os.PathLike)):
        raise ValueError(f"{option} must be a path to a {what}; got {path!r}")
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    if not text.strip():
        raise ValueError(f"{option} must name a {what}; got an empty path {text!r}")
    if "\0" in text:
        raise ValueError(f"{option} must not hold a NUL character; got {text!r}")
    if not folder and (text.endswith(("/", os.sep)) or os.path.basename(text) in (".", "..")):
        raise ValueError(f"{option} must name a file, not a folder; got {text!r}")
    path = Path(text)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise ValueError(f"{option} {path}: the suffix must be one of {', '.join(suffixes)}")
    for part in path.parts:
        limit = NAME_MAX if (folder or part != path.name) else NAME_MAX - TEMP_NAME_EXTRA
        size = len(os.fsencode(part))
        if size > limit:
            room = "" if limit == NAME_MAX else ", leaving room for the temporary file of the atomic write"
            raise ValueError(f"{option}: a file or folder name may have at most {limit} bytes{room}; "
                             f"{part[:24]}...{part[-8:]} has {size}")
    if path.exists():
        if folder and not path.is_dir():
            raise ValueError(f"{option} {path}: is a file, not a folder")
        if not folder and path.is_dir():
            raise ValueError(f"{option} {path}: is a folder, not a file")
    nearest = path if folder and path.is_dir() else None
    if nearest is None:
        for parent in path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise ValueError(f"{option} {path}: {parent} is a file, not a folder")
                nearest = parent
                break
    if nearest is not None:
        _probe(nearest, option, path)
    return path


def _probe(folder: Path, option: str, path: Path) -> None:
    """Create and remove a file in `folder`, or a ValueError saying why nothing can be written there."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".colson-probe-")
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(f"{option} {path}: cannot write in {folder} ({reason})") from None
    os.close(fd)
    os.unlink(probe)


def render_record(record: EpisodeRecord, path, title: str | None = None) -> Path:
    """Trajectory picture (PNG/SVG) or animation (GIF/MP4) of one recorded episode, by the path's suffix."""
    from colson.eval import render as r

    path = Path(path)
    with _naming(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix.lower() in ANIMATION_SUFFIXES:
            r.animate(record, path)
        else:
            r.render_trajectory(record, path, title=title)
    return path


def render(policy: str, sim: SimParams, case: int, guidance: tuple[str, ...], compare: bool, seed: int,
           out: Path, guided_sampler: str = "compiled", guidance_samples: int = 1) -> list[Path]:
    """Play one test case and draw it; with `compare`, the unguided and guided runs side by side."""
    from colson.eval import render as r
    from colson.eval.rollouts import run_episodes

    # Every argument up front: with `compare`, a bad guidance term would otherwise fail after the first run.
    if not (isinstance(policy, str) and policy):
        raise ValueError(f"policy must be a non-empty string (a rollout policy, a shipped name or a checkpoint "
                         f"path); got {policy!r}")
    if not isinstance(sim, SimParams):
        raise ValueError(f"sim must be a SimParams; got {type(sim).__name__}")
    size = SPLIT_SIZE["test"]
    if isinstance(case, bool) or not isinstance(case, (int, np.integer)) or not 0 <= case < size:
        raise ValueError(f"case must be an integer from 0 to {size - 1} (the test split's cases); got {case!r}")
    check_seed(seed, "seed")
    parse_guidance(guidance)
    if guided_sampler not in GUIDED_SAMPLERS:
        raise ValueError(f"guided_sampler must be one of {', '.join(GUIDED_SAMPLERS)}; got {guided_sampler!r}")
    check_guidance_samples(guidance_samples, guidance)
    out = check_output_path(out, "out", STILL_SUFFIXES if compare else STILL_SUFFIXES + ANIMATION_SUFFIXES)
    if compare and not guidance:
        raise ValueError("--compare needs at least one --guidance term")
    guided = make_policy(policy, tuple(guidance), guided_sampler=guided_sampler, guidance_samples=guidance_samples)
    check_guidance_applies(guidance, sim)
    check_kinematics(guided, sim)
    guidance = fill_guidance_weights(guidance, policy) if guidance else ()

    def play(robot):
        return run_episodes(robot, sim, [case], seed=seed)[0]

    if compare:
        recs = [play(make_policy(policy, (), guided_sampler=guided_sampler, guidance_samples=guidance_samples)),
                play(guided)]
        chains = f", best of {guidance_samples}" if guidance_samples > 1 else ""
        titles = ["w/o guidance", "w/ guidance (" + " ".join(guidance) + chains + ")"]
        with _naming(out):
            out.parent.mkdir(parents=True, exist_ok=True)
            r.render_side_by_side(recs, titles, out)
        return [out]
    return [render_record(play(guided), out, title=f"{policy}, {sim.scenario}, case {case}")]


TIMING_KEYS = ("episodes_per_s",)
"""Aggregates that measure the machine, not the policy; re-verification leaves them out."""


@dataclass
class Verification:
    """`verify_results`' finding for one result file."""

    path: Path
    status: str
    """identical, differs, no-records (written before per-case records were kept) or missing-policy."""
    cases: int = 0
    """Cases re-run."""
    differences: list[str] = field(default_factory=list)


def _spec_from_result(config: dict, cases: int) -> EvalSpec:
    """The EvalSpec that reproduces a result's first `cases` cases, from its recorded config."""
    from colson.config import from_dict

    guidance = tuple((config.get("guidance") or "").split())
    return EvalSpec(policy=config["policy"], sim=from_dict(config["sim"], SimParams),
                    episodes=min(cases, config["episodes"]), first_case=config["first_case"],
                    split=config.get("split", "test"), seed=config.get("eval_seed", 0), guidance=guidance,
                    guided_sampler=config.get("guided_sampler", "compiled"),
                    guidance_samples=config.get("guidance_samples", 1), method=config.get("method"),
                    train_seed=config.get("seed"))


def result_files(results_dir: Path) -> list[Path]:
    """The evaluation results under `results_dir` and its subfolders: JSON objects with a recorded config
    (policy and simulator), sorted by path. Other JSON (checkpoint sidecars, report outputs) is left out."""
    import json

    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        raise ValueError(f"{results_dir}: not a folder of results")
    out = []
    for path in sorted(results_dir.rglob("*.json")):
        try:
            obj = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        config = obj.get("config") if isinstance(obj, dict) else None
        if isinstance(config, dict) and "policy" in config and isinstance(config.get("sim"), dict):
            out.append(path)
    if not out:
        raise ValueError(f"{results_dir}: no result files (write them with `colson eval --json FILE`)")
    return out


def verify_results(paths, cases: int = 20, progress=None) -> list[Verification]:
    """Re-run the first `cases` cases of each result file from its recorded config and compare every case's
    record (`colson.eval.provenance`); where all of a file's cases are re-run, its aggregates too (but the
    timing ones). A result whose policy file is not here, or which holds no per-case records, is reported as
    such, not compared.

    Args:
        paths: result JSON files.
        cases: cases per file (the first ones of its range).
        progress: optional callable(Verification) called as each file is done.
    """
    import json

    if not (isinstance(cases, int) and cases >= 1):
        raise ValueError(f"cases must be an integer >= 1; got {cases!r}")
    out = []
    for path in paths:
        path = Path(path)
        obj = json.loads(path.read_text())
        config = obj.get("config", {})
        policy = str(config.get("policy", ""))
        if policy.endswith(".safetensors") and not Path(policy).is_file():
            found = Verification(path, "missing-policy", differences=[f"policy file {policy} is not here"])
        elif "records" not in obj:
            found = Verification(path, "no-records")
        else:
            spec = _spec_from_result(config, cases)
            fresh = _json_safe(evaluate(spec)[0])  # as it would be written
            lines = record_differences(obj["records"], fresh["records"])
            if spec.episodes == config["episodes"]:
                lines += [f"{k}: {obj.get(k)!r} -> {fresh[k]!r}" for k in fresh
                          if k not in ("config", "records", *TIMING_KEYS) and obj.get(k) != fresh[k]]
            found = Verification(path, "differs" if lines else "identical", spec.episodes, lines)
        out.append(found)
        if progress is not None:
            progress(found)
    return out


def report(results_dir: Path | list[Path], out_dir: Path | None = None) -> list[Path]:
    """Tables and figures from a folder (or folders) of evaluation results (see colson.eval.report)."""
    from colson.eval.report import write_report

    return write_report(results_dir, out_dir)


def train(algo: str | None = None, config_path=None, seed: int | None = None, episodes: int | None = None, out=None,
          resume_dir=None, progress: bool = True, device: str = "cpu", raise_on_signal: bool = False,
          overrides=()) -> Path:
    """Train a learner from a YAML config (algo None: the file's) or its shipped preset, with KEY=VALUE
    `overrides` on top (`colson.config.parse_overrides`), or resume a run folder (`episodes`: extend it). `seed`
    None keeps the config's own (a preset's is 0).
    Returns best.safetensors, or last.safetensors when interrupted (with
    `raise_on_signal`, raises `colson.training.TrainingInterrupted` then instead; device: `resolve_device`)."""
    from colson import config as cfgmod

    device = resolve_device(device, "train")
    if resume_dir is not None:
        from colson import training

        run = Path(resume_dir)
        return training.train(training.load_run_config(run), run, resume=True, progress=progress, extend_to=episodes,
                              device=device, raise_on_signal=raise_on_signal)
    if algo is None and config_path is None:
        algo = DEFAULT_ALGO
    cfg = cfgmod.load_train_config(algo, config_path, overrides)  # algo None: the config file's own
    cfg = cfgmod.with_overrides(cfg, seed=seed, episodes=episodes)  # refused here, before the trainer loads
    run = check_output_path(out, "out", folder=True) if out else Path("runs") / f"{cfg.algo}-seed{cfg.seed}"
    from colson import training

    return training.train(cfg, run, resume=False, progress=progress, device=device, raise_on_signal=raise_on_signal)


__all__ = ["EvalSpec", "evaluate", "write_results", "format_table", "make_policy", "parse_guidance", "CORE_KEYS",
           "check_output_path", "check_seed", "STILL_SUFFIXES", "ANIMATION_SUFFIXES", "guidance_weights",
           "fill_guidance_weights", "export_policy", "check_guidance_applies", "check_kinematics", "trained_kinematics",
           "trained_holonomic_limit", "resolve_device", "DEVICES"]
