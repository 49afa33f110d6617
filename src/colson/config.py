"""Configuration: YAML round trips for any dataclass, and the training configuration.

`to_yaml(cfg)` writes every field (nested dataclasses as mappings, tuples as lists); `from_yaml(text_or_path,
cls)` reads it back, filling absent fields with their defaults and rejecting unknown keys with the allowed ones
named. Values only: no object tags, no evaluation. `from_yaml(to_yaml(cfg), type(cfg)) == cfg` for every config.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from colson.algos import ALGOS, learner_spec
from colson.algos.common import LearnerConfig
from colson.sim.state import MAX_SEED, SPLIT_SIZE, SimParams


class ConfigError(ValueError):
    """A config file or mapping that does not fit its dataclass."""


# ---------------------------------------------------------------------------------------------------------------
# Generic dataclass <-> plain data


def to_dict(obj) -> dict:
    """Dataclass -> nested dict of plain YAML/JSON values (tuples become lists)."""

    def conv(v):
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {str(k): conv(x) for k, x in v.items()}
        return v

    if not (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        raise TypeError(f"to_dict needs a dataclass instance; got {type(obj).__name__}")
    return conv(obj)


def _convert(value, tp, where: str):
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is typing.Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"{where}: cannot be null")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {type(value).__name__}")
        return from_dict(value, tp, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if args and len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
        item_types = args or (typing.Any,) * len(value)
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, item_types)))
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
        return [_convert(v, args[0] if args else typing.Any, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            if isinstance(value, str):  # YAML 1.1 reads "1e-3" as a string
                try:
                    return float(value)
                except ValueError:
                    pass
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def from_dict(data: dict, cls, where: str = ""):
    """Nested dict -> dataclass `cls`; absent keys take their defaults, unknown keys raise ConfigError."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a mapping, got {type(data).__name__}")
    if hasattr(cls, "migrate"):  # an older layout of the same config, e.g. a format-1 policy's sidecar
        data = cls.migrate(data)
    hints = dict(typing.get_type_hints(cls))
    if hasattr(cls, "field_types"):  # fields whose type depends on another field's value
        hints.update(cls.field_types(data))
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = [k for k in data if k not in names]
    if unknown:
        prefix = f"{where}." if where else ""
        raise ConfigError(f"unknown key {prefix}{unknown[0]!s} in {cls.__name__}; allowed keys: {', '.join(names)}")
    kwargs = {}
    for name in names:
        if name in data:
            kwargs[name] = _convert(data[name], hints[name], f"{where}.{name}" if where else name)
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        if isinstance(e, ConfigError):
            raise
        message = str(e)
        head = message.split(" ", 1)[0]
        if where and head in names:  # "gamma must be ..." in sim -> "sim.gamma must be ..."
            raise ConfigError(f"{where}.{message}") from e
        raise ConfigError(f"{where or cls.__name__}: {message}") from e


def to_yaml(obj) -> str:
    """Dataclass -> YAML text with every field, in declaration order."""
    return yaml.safe_dump(to_dict(obj), sort_keys=False, default_flow_style=False)


def from_yaml(source: str | Path, cls, overrides: dict | None = None):
    """YAML text or a path to a .yaml/.yml file -> dataclass `cls` (validated by its __post_init__).

    A file may name a `base:` (a path relative to it, or a name that `cls.named_base` knows, e.g. a preset) and
    state only what differs: mappings merge key by key, anything else replaces. `overrides` (nested, e.g. from
    `parse_overrides`) go on top, validated with the rest.
    """
    if isinstance(source, Path) or (isinstance(source, str) and "\n" not in source
                                    and source.endswith((".yaml", ".yml"))):
        path = Path(source)
        data, where = _read_layers(path, cls, ()), f" in {path}"
    else:
        try:
            data, where, path = yaml.safe_load(source), "", None
        except yaml.YAMLError as e:
            raise ConfigError(f"invalid YAML: {e}") from e
    if overrides:
        data = merge(data or {}, overrides)
    if not where:
        return from_dict(data or {}, cls)
    try:
        return from_dict(data, cls)
    except ConfigError as e:  # name the file too: "configs/x.yaml: sim.gamma must be in (0, 1]; got 5.0"
        raise ConfigError(f"{path}{' with the overrides' if overrides else ''}: {e}") from e


def _read_layers(path: Path, cls, seen: tuple[Path, ...]) -> dict:
    """A config file's mapping with its `base:` chain merged underneath."""
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path}")
    if path.resolve() in seen:
        chain = " -> ".join(str(p) for p in (*seen, path.resolve()))
        raise ConfigError(f"config files name each other as base in a cycle: {chain}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"invalid YAML in {path}: {e}") from e
    if data is None:  # an empty file is a mistake, not a request for the bare defaults
        raise ConfigError(f"config file {path} is empty; give at least the keys that differ from the defaults")
    if not isinstance(data, dict) or "base" not in data:
        return data
    data = dict(data)
    base = data.pop("base")
    if not isinstance(base, str) or not base:
        raise ConfigError(f"{path}: base must name a config file or a preset; got {base!r}")
    if base.endswith((".yaml", ".yml")):
        under = _read_layers(path.parent / base, cls, (*seen, path.resolve()))
    elif hasattr(cls, "named_base"):
        under = cls.named_base(base, where=f"{path}: base")
    else:
        raise ConfigError(f"{path}: base must be a .yaml file next to it; got {base!r}")
    return merge(under, data)


def config_files(path: str | Path) -> list[Path]:
    """A config file and the files its `base:` chain names, in that order (a preset name ends the chain): every
    file whose text decides the config."""
    chain = [Path(path)]
    while True:
        try:
            data = yaml.safe_load(chain[-1].read_text())
        except (OSError, yaml.YAMLError) as e:
            raise ConfigError(f"cannot read {chain[-1]}: {e}") from e
        base = data.get("base") if isinstance(data, dict) else None
        if not (isinstance(base, str) and base.endswith((".yaml", ".yml"))):
            return chain
        nxt = chain[-1].parent / base
        if nxt.resolve() in {c.resolve() for c in chain}:
            raise ConfigError(f"config files name each other as base in a cycle: "
                              f"{' -> '.join(str(c) for c in (*chain, nxt))}")
        chain.append(nxt)


def merge(base: dict, over: dict) -> dict:
    """`over` on top of `base`: nested mappings merge key by key, any other value replaces."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out


def parse_overrides(items) -> dict:
    """["learner.actor_lr=1e-4", "sim.num_humans=10"] -> a nested mapping for `from_yaml(..., overrides=)`; each
    value is read as YAML (numbers, true/false, [lists]), then checked by the config like a file's."""
    out: dict = {}
    for item in items:
        key, sep, text = str(item).partition("=")
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(f"override {item!r} must be KEY=VALUE with a dotted key, e.g. learner.actor_lr=1e-4")
        try:
            value = yaml.safe_load(text) if text else ""
        except yaml.YAMLError as e:
            raise ConfigError(f"override {item!r}: its value is not YAML ({e})") from None
        node = out
        *parents, leaf = key.split(".")
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r} sets inside {part}, which another override set to a value")
        node[leaf] = value
    return out


def replace(obj, **changes):
    """dataclasses.replace that also accepts dotted names: replace(cfg, **{"learner.batch_size": 64})."""
    nested: dict[str, dict] = {}
    flat = {}
    for key, value in changes.items():
        head, _, rest = key.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            flat[key] = value
    for head, sub in nested.items():
        flat[head] = replace(getattr(obj, head), **sub)
    return dataclasses.replace(obj, **flat)


# ---------------------------------------------------------------------------------------------------------------
# Training configuration


def _check_int(obj, name: str, low: int, where: str = "") -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise ValueError(f"{where}{name} must be an integer >= {low}; got {v!r}")


def _non_finite_field(obj, prefix: str = "") -> tuple[str, float] | None:
    """The dotted name and value of the first NaN or infinite float in a (nested) config, or None."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            found = _non_finite_field(value, f"{prefix}{f.name}.")
            if found:
                return found
        for i, v in enumerate(value if isinstance(value, tuple) else (value,)):
            if isinstance(v, float) and not math.isfinite(v):
                return (f"{prefix}{f.name}" + (f"[{i}]" if isinstance(value, tuple) else ""), v)
    return None


@dataclass(frozen=True)
class TrainingCrowd:
    """One part of a mixed training batch (`TrainConfig.crowds`): `TrainConfig.sim` with these fields changed,
    stepped on `envs` of the batch's rows (`colson.sim.env.MixedCrowdEnv`)."""

    envs: int = 1
    """Rows of the training batch that play this crowd."""
    num_humans: int = 5
    """Pedestrians per episode."""
    human_model: str = "orca"
    """orca or sf."""
    robot_visible: bool = True
    """Whether the pedestrians see the robot."""
    scenario: str = "circle_crossing"
    """A scenario of `colson.sim.scenarios` (circle_crossing, square_crossing, ...)."""

    def params(self, base: SimParams) -> SimParams:
        """`base` with this part's crowd."""
        return base.replace(num_humans=self.num_humans, human_model=self.human_model,
                            robot_visible=self.robot_visible, scenario=self.scenario)


@dataclass(frozen=True)
class TrainConfig:
    """One training run: environment, learner, loop. Defaults are the shipped QSM-A CPU configuration.

    The learner's hyperparameters come in two parts: `learner`, what every learner shares (networks, learning
    rates, target rate, batch), and `params`, the learner's own config class (`colson.algos.REGISTRY[algo]`).
    The discount is the task's, `sim.gamma`.
    """

    algo: str = "qsm-a"
    """A name of `colson.algos.REGISTRY`: qsm (fixed alpha) or qsm-a (alpha annealed linearly; for these two a
    label, the alpha fields decide), or the baselines dipo, awac, awr, bc, qvpo, qvwr and cawr."""
    seed: int = 0
    """Seeds networks, sampling, minibatches and the training case range."""
    sim: SimParams = field(default_factory=SimParams)
    """Training episode distribution (paper: visible circle crossing, 5 ORCA pedestrians)."""
    crowds: tuple[TrainingCrowd, ...] = ()
    """Varied crowds: the batch's rows split into parts, each `sim` with its own crowd size, pedestrian model,
    visibility and scenario (their `envs` add up to num_envs); validation plays val_episodes cases of each part.
    Empty: every row plays `sim`."""
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    """Network shapes, learning rates, target rate and batch size, shared by every learner."""
    params: typing.Any = None
    """The learner's own hyperparameters, an instance of REGISTRY[algo]'s config class (None: its defaults)."""
    num_episodes: int = 100_000
    """Online training episodes (paper: 100,000), counted after the pre-fill."""
    prefill_episodes: int = 2000
    """ORCA-robot episodes stored in the replay buffer before training (paper: 2000)."""
    random_episodes: int = 0
    """Episodes of uniformly random actions (over the action box) stored after the warm starts, before the
    online loop: action contrast the ORCA demonstrations lack (the QVPO and DIPO codes start with 10,000 random
    steps). Not counted in num_episodes; 0 = none."""
    critic_warm_start_updates: int = 0
    """Critic regression steps onto the pre-fill's Monte Carlo returns before RL (CrowdNav's imitation phase),
    followed by as many score-network steps on the warm critics; 0 = none, the paper's Algorithm 1 as printed."""
    num_envs: int = 32
    """Environments stepped together while collecting (one batched denoising chain for all)."""
    bootstrap_timeouts: bool = True
    """Bootstrap the critics' targets at a time-limit end (m = 1, the QSM and baseline codes' handling); False
    stores it as terminal (m = 0), as CrowdNav's own value learning ends every episode."""
    updates_per_episode: float = 1.0
    """Gradient updates per finished episode (paper: 1); fractions accumulate."""
    replay_capacity: int = 1_000_000
    """Transitions kept in the replay buffer (oldest dropped first)."""
    torch_threads: int = 1
    """torch.set_num_threads for the run (1 was fastest on the 2-core machine, see the benchmark)."""
    checkpoint_every_episodes: int = 2000
    """Write last.safetensors (and the replay buffer) after this many episodes."""
    val_every_episodes: int = 5000
    """Validate on the val split after this many episodes (and at the end); 0 disables."""
    val_episodes: int = 100
    """Val cases per validation (the first ones of the val split; disjoint from test)."""
    log_every_episodes: int = 200
    """CSV / TensorBoard row interval."""
    success_window: int = 200
    """Episodes in the running success rate shown on the progress bar."""

    def __post_init__(self) -> None:
        config_class = learner_spec(self.algo).config_class
        if self.params is None:
            object.__setattr__(self, "params", config_class())
        elif not isinstance(self.params, config_class):
            raise ValueError(f"params must be a {config_class.__name__} for algo {self.algo}; "
                             f"got {type(self.params).__name__}")
        found = _non_finite_field(self)  # every learner's numbers, whatever its own checks let through
        if found:
            raise ValueError(f"{found[0]} must be a finite number; got {found[1]!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be an integer in 0..{MAX_SEED}; got {self.seed!r}")
        for name, cls in (("sim", SimParams), ("learner", LearnerConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name} must be a {cls.__name__}; got {type(getattr(self, name)).__name__}")
        for name in ("num_episodes", "prefill_episodes", "random_episodes", "val_every_episodes",
                     "critic_warm_start_updates"):
            _check_int(self, name, 0)
        for name in ("num_envs", "replay_capacity", "torch_threads", "checkpoint_every_episodes", "val_episodes",
                     "log_every_episodes", "success_window"):
            _check_int(self, name, 1)
        if not isinstance(self.bootstrap_timeouts, bool):
            raise ValueError(f"bootstrap_timeouts must be true or false; got {self.bootstrap_timeouts!r}")
        upe = self.updates_per_episode
        if isinstance(upe, bool) or not isinstance(upe, (int, float)) or not math.isfinite(upe) or upe < 0:
            raise ValueError(f"updates_per_episode must be a finite number >= 0; got {upe!r}")
        if not learner_spec(self.algo).critic and self.critic_warm_start_updates:
            raise ValueError(f"critic_warm_start_updates must be 0 for algo {self.algo} (it has no critic); "
                             f"got {self.critic_warm_start_updates}")
        if self.replay_capacity < self.learner.batch_size:  # every learner draws minibatches of this size
            raise ValueError(f"replay_capacity must be >= learner.batch_size ({self.learner.batch_size}, the "
                             f"learners' minibatch size); got {self.replay_capacity}")
        for k, crowd in enumerate(self.crowds):
            if not isinstance(crowd, TrainingCrowd):
                raise ValueError(f"crowds[{k}] must be a TrainingCrowd; got {type(crowd).__name__}")
            _check_int(crowd, "envs", 1, where=f"crowds[{k}].")
            try:
                crowd.params(self.sim)
            except ValueError as exc:
                raise ValueError(f"crowds[{k}]: {exc}") from None
        if self.crowds and sum(c.envs for c in self.crowds) != self.num_envs:
            raise ValueError(f"crowds: their envs must add up to num_envs ({self.num_envs}); got "
                             f"{' + '.join(str(c.envs) for c in self.crowds)}")
        if self.val_episodes > SPLIT_SIZE["val"]:
            raise ValueError(f"val_episodes must be <= {SPLIT_SIZE['val']} (the val split's size); "
                             f"got {self.val_episodes}")

    @property
    def crowd_params(self) -> list[SimParams]:
        """Each part's episode distribution; [sim] without crowds."""
        return [c.params(self.sim) for c in self.crowds] or [self.sim]

    @property
    def num_slots(self) -> int:
        """Pedestrian slots of a transition: the largest crowd trained among."""
        return max(p.num_humans for p in self.crowd_params)

    @staticmethod
    def named_base(name: str, where: str = "base") -> dict:
        """`base: qsm-a` in a config file: the shipped preset of that learner."""
        try:
            return to_dict(preset(name))
        except ValueError:
            raise ConfigError(f"{where}: a file next to it (.yaml) or a preset, one of {', '.join(ALGOS)}; "
                              f"got {name!r}") from None

    @staticmethod
    def field_types(data: dict) -> dict:
        """`params` takes the config class of the learner that `algo` names."""
        try:
            return {"params": learner_spec(data.get("algo", "qsm-a")).config_class}
        except ValueError as e:
            raise ConfigError(str(e)) from None

    @staticmethod
    def migrate(data: dict) -> dict:
        """A format-1 config (one `qsm` section holding the shared fields, QSM's alpha and the learner's
        discount, and a section per baseline) -> today's `learner` / `params` split; today's passes through."""
        if "qsm" not in data or "learner" in data:
            return data
        data = dict(data)
        algo = data.get("algo", "qsm-a")
        shared = dict(data.pop("qsm") or {})
        own = {k: shared.pop(k) for k in FORMAT1_QSM_ONLY if k in shared}
        gamma = shared.pop("gamma", None)
        sim_gamma = (data.get("sim") or {}).get("gamma", SimParams().gamma)
        if gamma is not None and gamma != sim_gamma:
            raise ConfigError(f"qsm.gamma ({gamma}) differs from sim.gamma ({sim_gamma}) in a format-1 config; "
                              f"the learner's discount is now the task's, sim.gamma: set both alike")
        sections = {name: data.pop(name) for name in FORMAT1_SECTIONS if name in data}
        data["learner"] = shared
        if algo in ("qsm", "qsm-a"):
            data["params"] = own
        elif algo in sections:
            data["params"] = sections[algo]
        return data


FORMAT1_QSM_ONLY = ("alpha_start", "alpha_end", "alpha_anneal_episodes")
"""The fields of a format-1 `qsm` section that were QSM's own."""

FORMAT1_SECTIONS = ("dipo", "awac", "awr", "bc", "qvpo", "qvwr", "cawr")
"""The per-baseline sections of a format-1 config."""


CPU_BUDGET = {
    "num_envs": 128,
    "learner.batch_size": 128,
    "learner.target_sampling_steps": 10,
}
"""Where the shipped configs leave the paper / QSM-code defaults so that 100k episodes fit in under 3 hours on
the 2-core CPU: a 128-batch instead of 256 (about 40 vs 70 ms per update) and a 10-step respaced chain for the
critic target's bootstrap action only (acting, validation and evaluation keep T = 100). 128 envs share one
batched chain while collecting. Numbers in benchmarks/train_throughput.py."""


def preset(algo: str) -> TrainConfig:
    """The shipped configuration of `algo`: the defaults, the CPU budget and the registry entry's own changes;
    configs/<algo>.yaml is its dump."""
    return replace(replace(TrainConfig(algo=algo), **CPU_BUDGET), **learner_spec(algo).preset)


def load_train_config(algo: str | None, config_path: str | Path | None = None, overrides=()) -> TrainConfig:
    """A YAML file if given (with its `base:` chain), else the shipped preset of `algo`; `algo` must match the
    file's. `overrides`: KEY=VALUE strings (`parse_overrides`) on top, validated as the file is."""
    extra = parse_overrides(overrides)
    if config_path is None:
        return from_dict(merge(to_dict(preset(algo)), extra), TrainConfig) if extra else preset(algo)
    cfg = from_yaml(Path(config_path), TrainConfig, overrides=extra)
    if algo is not None and cfg.algo != algo:
        raise ConfigError(f"config {config_path} is for algo {cfg.algo!r}, not {algo!r}")
    return cfg


def with_overrides(cfg: TrainConfig, seed: int | None = None, episodes: int | None = None) -> TrainConfig:
    """Command-line overrides; `episodes` also rescales QSM-A's annealing horizon to the run length."""
    changes: dict = {}
    if seed is not None:
        changes["seed"] = seed
    if episodes is not None:
        changes["num_episodes"] = episodes
        if hasattr(cfg.params, "alpha_anneal_episodes"):
            changes["params.alpha_anneal_episodes"] = max(1, episodes)
    return replace(cfg, **changes) if changes else cfg
