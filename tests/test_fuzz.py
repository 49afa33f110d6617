"""Fuzz layer: bad input anywhere gets one clear line, never a traceback, and never a silent non-finite action.

Over the CLI (every command, a bad value of one option at a time), the configs (random YAML values of every
SimParams / TrainConfig field), EvalSpec and the Python API (BatchedCrowdEnv.step, policy.act_one), asserting:
- CLI: a non-zero exit, `result.exception` None or a SystemExit, no "Traceback", one "Error:" line that names
  the option (or its field);
- configs and EvalSpec: either a config whose every number is finite, or a ConfigError / ValueError on one line
  that names the field;
- API: either a finite action (the simulator's state stays finite) or a ValueError / TypeError on one line that
  names the argument.

Hypothesis draws the inputs (derandomised, so a run is reproducible; COLSON_FUZZ_RANDOM=1 draws new ones); the
number tried is printed at the end of the module; COLSON_FUZZ_SCALE=N tries N times as many. Every CLI case fails
validation before any episode is played.
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from collections import Counter

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

pytest.importorskip("hypothesis")  # the `test` extra installs it

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

from colson.algos import ALGOS  # noqa: E402
from colson.api import EvalSpec  # noqa: E402
from colson.cli import main  # noqa: E402
from colson.config import TrainConfig, from_yaml  # noqa: E402
from colson.guidance import GUIDED_SAMPLERS  # noqa: E402
from colson.sim.env import BatchedCrowdEnv  # noqa: E402
from colson.sim.state import HUMAN_MODELS, KINEMATICS, MAX_COORD, SCENARIOS, SPLITS, SimParams  # noqa: E402

TRIED: Counter = Counter()


def fuzz(examples: int):
    """Hypothesis settings of one fuzz test: `examples` inputs (times COLSON_FUZZ_SCALE, default 1)."""
    return settings(max_examples=examples * int(os.environ.get("COLSON_FUZZ_SCALE", "1")), deadline=None,
                    database=None,
                    derandomize=not os.environ.get("COLSON_FUZZ_RANDOM"),
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.filter_too_much])


class _CountReport:
    """Prints how many inputs the fuzz layer tried in pytest's terminal summary."""

    def pytest_terminal_summary(self, terminalreporter):
        if TRIED:
            parts = ", ".join(f"{k} {v}" for k, v in sorted(TRIED.items()))
            terminalreporter.write_line(f"fuzz layer: {sum(TRIED.values())} inputs tried ({parts})")


@pytest.fixture(scope="module", autouse=True)
def report_count(request):
    plugins = request.config.pluginmanager
    if not any(isinstance(p, _CountReport) for p in plugins.get_plugins()):
        plugins.register(_CountReport())
    yield


def _one_line(message: str, *names: str) -> None:
    lines = [ln for ln in message.splitlines() if ln.strip()]
    assert len(lines) == 1, f"not one line: {message!r}"
    assert any(n in message for n in names), f"{message!r} names none of {names}"


# ---------------------------------------------------------------------------------------------------------------
# CLI

NAN_INF = st.sampled_from(["nan", "inf", "-inf", "NaN", "1e400"])
NOT_INT = st.sampled_from(["abc", "1.5", "", "1e3", "0x10", "--", "  ", "🙂"])
UNWRITABLE = ["", " ", "/proc/x", "/proc/sub/x", "/dev/null/x", "x" * 300, "/sys/x", "{afile}/sub",
              "{tmp}/" + "y" * 256 + "/z"]
BAD_FOLDER = st.sampled_from(UNWRITABLE + ["{afile}"])
BAD_PATH = st.sampled_from(UNWRITABLE + ["x.png/", "{tmp}/", "{tmp}/.", "{tmp}/..", "{tmp}",
                                         "{tmp}/" + "n" * 242 + ".json"])
"""Output files that cannot be written; BAD_FOLDER: output folders."""


def _ints(low=None, high=None):
    """Integers outside [low, high] (as text), or text that is no integer."""
    parts = [NOT_INT]
    if low is not None:
        parts.append(st.integers(max_value=low - 1, min_value=low - 10**12).map(str))
    if high is not None:
        parts.append(st.integers(min_value=high + 1, max_value=high + 10**40).map(str))
    return st.one_of(*parts)


def _not_in(allowed, size: int = 8):
    """Text that is none of `allowed` (hypothesis also draws the literals of the code under test, such as the
    names of the algorithms, so a bare st.text() would sometimes pick a valid choice and start real work)."""
    return st.text(max_size=size).filter(lambda t: t.strip() not in allowed)


EVAL = ["eval", "--policy", "orca", "--episodes", "1", "--no-progress"]
CORRIDOR = ["--scenario", "corridor"]
CLI_CASES = {
    # name: (base args, option, strategy of bad values, names the message may use)
    "eval --episodes": (["eval", "--policy", "orca", "--no-progress"], "--episodes", _ints(1, 500), ()),
    "eval --first-case": (EVAL, "--first-case", _ints(0, 499), ()),
    "eval --humans": (EVAL, "--humans", _ints(0, 200), ()),
    "eval --batch-size": (EVAL, "--batch-size", _ints(1), ()),
    "eval --workers": (EVAL, "--workers", _ints(1), ()),
    "eval --torch-threads": (EVAL, "--torch-threads", _ints(1), ()),
    "eval --seed": (EVAL, "--seed", _ints(0, 2**32 - 1), ()),
    "eval --train-seed": (EVAL, "--train-seed", _ints(0, 2**32 - 1), ()),
    "eval --guidance-samples": (EVAL + ["--guidance", "wall"], "--guidance-samples", _ints(1), ("guidance",)),
    "eval --guidance": (["eval", "--policy", "qsm-a", "--episodes", "1", "--no-progress"], "--guidance",
                        st.one_of(st.text(max_size=12).filter(lambda t: t.split(":")[0] not in ("wall", "companion")),
                                  st.sampled_from(["wall:", "wall:nan", "wall:-1", "companion:inf", "wall:x",
                                                   "wall:1e400"])), ("guidance",)),
    "eval --split": (EVAL, "--split", _not_in(SPLITS), ()),
    "eval --scenario": (EVAL, "--scenario", _not_in(SCENARIOS), ()),
    "eval --human-model": (EVAL, "--human-model", _not_in(HUMAN_MODELS), ()),
    "eval --kinematics": (EVAL, "--kinematics", _not_in(KINEMATICS), ()),
    "eval --guided-sampler": (EVAL, "--guided-sampler", _not_in(GUIDED_SAMPLERS), ()),
    "eval --policy": (["eval", "--episodes", "1", "--no-progress"], "--policy",
                      _not_in(("orca", "constant_velocity", "qsm-a", "qsm"), 20)
                      .filter(lambda t: not t.endswith(".safetensors")), ("policy",)),
    "eval --corridor-width": (EVAL + CORRIDOR, "--corridor-width",
                              st.one_of(NAN_INF, st.floats(max_value=0.6).map(repr),
                                        st.floats(min_value=1000.5, max_value=1e300).map(repr)), ()),
    "eval --corridor-offset": (EVAL + CORRIDOR, "--corridor-offset",
                               st.one_of(NAN_INF, st.floats(min_value=2.7, max_value=1e300).map(repr),
                                         st.floats(max_value=-2.7, min_value=-1e300).map(repr)), ()),
    "eval corridor option elsewhere": (EVAL + ["--scenario", "circle_crossing"], "--corridor-width",
                                       st.floats(min_value=0.1, max_value=50).map(repr), ()),
    "eval --json": (EVAL, "--json", BAD_PATH, ()),
    "eval --csv": (EVAL, "--csv", BAD_PATH, ()),
    "eval --render": (EVAL, "--render", st.one_of(BAD_PATH, st.sampled_from(["x.txt", "x", "x.gif", "x.png/"])), ()),
    "run --episodes": (["run", "--out", "{tmp}/run"], "--episodes", _ints(1, 500), ()),
    "run --out": (["run", "--episodes", "1"], "--out", BAD_FOLDER, ()),
    "render --case": (["render", "--policy", "orca", "--out", "{tmp}/x.png"], "--case", _ints(0, 499), ()),
    "render --seed": (["render", "--policy", "orca", "--out", "{tmp}/x.png"], "--seed", _ints(0, 2**32 - 1), ()),
    "render --out": (["render", "--policy", "orca"], "--out",
                     st.one_of(BAD_PATH, st.sampled_from(["x.txt", "{tmp}/x.json", "{afile}/x.png"])), ()),
    "render --guidance-samples": (["render", "--policy", "qsm-a", "--guidance", "wall", "--out", "{tmp}/x.png"],
                                  "--guidance-samples", _ints(1), ()),
    "report results_dir": (["report"], None, st.sampled_from(["{tmp}/missing", "{tmp}", "{afile}", ""]),
                           ("missing", "results", "afile", "RESULTS_DIR", "folder")),
    "report --out": (["report", "{tmp}"], "--out", BAD_FOLDER, ("results", "--out")),
    "report --cases": (["report", "{tmp}", "--verify"], "--cases", _ints(1), ()),
    "train --seed": (["train", "--out", "{tmp}/run"], "--seed", _ints(0, 2**32 - 1), ()),
    "train --episodes": (["train", "--out", "{tmp}/run"], "--episodes", _ints(0), ()),
    "train --algo": (["train", "--out", "{tmp}/run"], "--algo", _not_in(ALGOS), ()),
    "train --out": (["train", "--episodes", "1"], "--out", BAD_FOLDER, ()),
    "train --config": (["train", "--out", "{tmp}/run"], "--config",
                       st.sampled_from(["{tmp}/missing.yaml", "{empty}", "{badyaml}", "{tmp}"]),
                       ("config", "yaml", "YAML")),
    "grid spec": (["grid", "--dry-run"], None, st.sampled_from(["{tmp}/missing.yaml", "{empty}", "{badyaml}"]),
                  ("spec", "yaml", "YAML", "SPEC_PATH", "methods")),
    "grid --num-cpus": (["grid", "{empty}"], "--num-cpus", _ints(1), ()),
}


@pytest.fixture(scope="module")
def places(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    afile = tmp / "afile"
    afile.write_text("")
    empty = tmp / "empty.yaml"
    empty.write_text("")
    bad = tmp / "bad.yaml"
    bad.write_text("sim: [unclosed\n  gamma: 5\n")
    return {"tmp": str(tmp), "afile": str(afile), "empty": str(empty), "badyaml": str(bad)}


def _fill(text: str, places: dict) -> str:
    for key, path in places.items():
        text = text.replace("{" + key + "}", path)
    return text


@fuzz(240)
@given(case=st.sampled_from(sorted(CLI_CASES)), data=st.data())
def test_cli_bad_values_get_one_clear_line(places, case, data):
    base, option, values, names = CLI_CASES[case]
    args = [_fill(a, places) for a in base] + ([option] if option else []) + [_fill(data.draw(values), places)]
    TRIED["cli"] += 1
    r = CliRunner().invoke(main, args)
    assert r.exit_code != 0, (args, r.output)
    assert r.exception is None or isinstance(r.exception, SystemExit), (args, repr(r.exception))
    assert "Traceback" not in r.output, (args, r.output)
    errors = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1, (args, r.output)
    assert "success_rate" not in r.output, (args, "the evaluation ran", r.output)
    field = option.lstrip("-").replace("-", "_") if option else None
    _one_line(errors[0], *[n for n in (option, field, *names) if n])


# ---------------------------------------------------------------------------------------------------------------
# Configs: random YAML values of every field


def _leaves(cls, prefix=""):
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _leaves(tp, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", tp


TRAIN_LEAVES = sorted(_leaves(TrainConfig), key=lambda x: x[0])
SIM_LEAVES = sorted(_leaves(SimParams), key=lambda x: x[0])

NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
ANY_NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.integers(min_value=-10**40, max_value=10**40),
                       st.sampled_from([0, 0.0, -1, 1e-300, 1e30, -1e30, 2**63]))
WRONG_TYPE = st.one_of(st.text(max_size=6).filter(lambda t: not _is_number_text(t)),
                       st.lists(st.integers(), max_size=2), st.dictionaries(st.text(max_size=3), st.integers(),
                                                                            max_size=1))


def _is_number_text(t: str) -> bool:
    try:
        float(t)
        return True
    except ValueError:
        return False


def _value(tp):
    """A bad or random value for a field of type `tp`, and whether it must be refused."""
    if tp is float:
        return st.one_of(NON_FINITE.map(lambda v: (v, True)), WRONG_TYPE.map(lambda v: (v, True)),
                         st.booleans().map(lambda v: (v, True)), ANY_NUMBER.map(lambda v: (v, False)))
    if tp is int:
        return st.one_of(WRONG_TYPE.map(lambda v: (v, True)), st.booleans().map(lambda v: (v, True)),
                         st.sampled_from([1.5, math.nan, math.inf]).map(lambda v: (v, True)),
                         st.integers(min_value=-10**12, max_value=10**12).map(lambda v: (v, False)))
    if tp is bool:
        return st.one_of(st.integers(), st.text(max_size=4), st.floats()).map(lambda v: (v, True))
    if tp is str:
        return st.one_of(st.text(max_size=10).map(lambda v: (v, False)),
                         st.one_of(st.integers(), st.floats(), st.lists(st.integers(), max_size=1))
                         .map(lambda v: (v, True)))
    return st.one_of(st.integers(), st.text(max_size=4), st.floats()).map(lambda v: (v, False))  # tuples


def _set(data: dict, dotted: str, value) -> dict:
    keys = dotted.split(".")
    node = data
    for k in keys[:-1]:
        node = node.setdefault(k, {})
    node[keys[-1]] = value
    return data


def _finite_numbers(obj) -> bool:
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            if not _finite_numbers(v):
                return False
        elif isinstance(v, float) and not math.isfinite(v):
            return False
    return True


def _check_config(cls, leaves, data):
    name, tp = data.draw(st.sampled_from(leaves))
    value, must_fail = data.draw(_value(tp))
    text = yaml.safe_dump(_set({}, name, value))
    TRIED["config"] += 1
    try:
        cfg = from_yaml(text, cls)
    except ValueError as exc:  # ConfigError is a ValueError
        _one_line(str(exc), name.rsplit(".", 1)[-1])
        return
    assert not must_fail, f"{name}: {value!r} was accepted"
    assert _finite_numbers(cfg), f"{name}: {value!r} left a non-finite number in the config"


@fuzz(150)
@given(data=st.data())
def test_train_config_fields_refuse_bad_yaml_values(data):
    _check_config(TrainConfig, TRAIN_LEAVES, data)


@fuzz(100)
@given(data=st.data())
def test_sim_params_fields_refuse_bad_yaml_values(data):
    _check_config(SimParams, SIM_LEAVES, data)


EVAL_FIELDS = {
    "policy": st.one_of(st.just(""), st.integers(), st.none()),
    "sim": st.one_of(st.none(), st.dictionaries(st.text(max_size=3), st.integers(), max_size=1)),
    "episodes": st.one_of(st.integers(max_value=0), st.integers(min_value=501), st.booleans(), st.floats()),
    "first_case": st.one_of(st.integers(max_value=-1), st.integers(min_value=500), st.just(True), st.floats()),
    "split": _not_in(SPLITS),
    "seed": st.one_of(st.integers(max_value=-1), st.integers(min_value=2**32), st.booleans(), st.floats()),
    "train_seed": st.one_of(st.integers(max_value=-1), st.integers(min_value=2**32), st.floats()),
    "guidance": st.one_of(st.text(min_size=1, max_size=5), st.lists(st.sampled_from(["wall:nan", "walls", "x:1",
                                                                                      "wall:-2"]), min_size=1)),
    "workers": st.one_of(st.integers(max_value=0), st.booleans(), st.floats()),
    "batch_size": st.one_of(st.integers(max_value=0), st.floats(), st.text(max_size=3)),
    "torch_threads": st.one_of(st.integers(max_value=0), st.floats()),
    "method": st.one_of(st.integers(), st.floats()),
    "guided_sampler": _not_in(GUIDED_SAMPLERS),
    "guidance_samples": st.one_of(st.integers(max_value=0), st.floats(), st.booleans()),
}


@fuzz(100)
@given(name=st.sampled_from(sorted(EVAL_FIELDS)), data=st.data())
def test_eval_spec_refuses_bad_values_naming_the_field(name, data):
    value = data.draw(EVAL_FIELDS[name])
    TRIED["EvalSpec"] += 1
    with pytest.raises((ValueError, TypeError)) as info:
        EvalSpec(**{name: value})
    _one_line(str(info.value), name.split("_")[0], "guidance", "episodes")


# ---------------------------------------------------------------------------------------------------------------
# Python API: BatchedCrowdEnv.step and policy.act_one with random non-finite and absurd inputs

B = 3
ELEMENTS = st.one_of(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=False),
                     st.sampled_from([np.nan, np.inf, -np.inf, 1e30, -1e30, MAX_COORD, 0.0, 0.5]))
ARRAY_DTYPES = st.sampled_from([np.float64, np.float32, np.int64, np.complex128, np.bool_])


def _arrays(shape):
    def build(dtype):
        if dtype is np.bool_:
            elements = st.booleans()
        elif dtype is np.int64:
            elements = st.integers(-10**6, 10**6)
        elif dtype is np.complex128:
            elements = st.complex_numbers(max_magnitude=10)
        elif dtype is np.float32:
            elements = st.one_of(st.floats(width=32, allow_subnormal=False),
                                 st.sampled_from([np.nan, np.inf, -np.inf, float(np.float32(1e30)), MAX_COORD, 0.0]))
        else:
            elements = ELEMENTS
        return hnp.arrays(dtype, shape, elements=elements)
    return ARRAY_DTYPES.flatmap(build)


@pytest.fixture(scope="module")
def env():
    e = BatchedCrowdEnv(SimParams(), B, split="test")
    e.reset()
    return e


@fuzz(120)
@given(actions=st.one_of(_arrays((B, 2)), _arrays(st.sampled_from([(B,), (B, 3), (B + 1, 2), (2, B)]))))
def test_env_step_refuses_bad_actions(env, actions):
    TRIED["env.step"] += 1
    before = env.state.copy()
    try:
        env.step(actions)
    except ValueError as exc:
        _one_line(str(exc), "actions")
        np.testing.assert_array_equal(env.state.robot_pos, before.robot_pos)  # refused before it moved
        return
    a = np.asarray(actions)
    assert a.dtype.kind in "iuf" and a.shape == (B, 2) and (np.abs(a) <= MAX_COORD).all()
    assert np.isfinite(env.state.robot_pos).all() and np.isfinite(env.state.human_pos).all()


@pytest.fixture(scope="module")
def policy():
    from colson.policy import load_policy

    return load_policy("qsm-a")


ROBOT_OK = (0.0, -4.0, 0.0, 0.0, 0.0, 4.0, 0.0)


@fuzz(80)
@given(robot=st.one_of(st.lists(ELEMENTS, min_size=7, max_size=7), _arrays((7,)), _arrays((6,))),
       humans=st.one_of(_arrays(st.tuples(st.integers(0, 4), st.just(4))), st.just([]), _arrays((2, 3))),
       which=st.sampled_from(["robot", "humans", "both"]))
def test_act_one_never_returns_a_silent_non_finite_action(policy, robot, humans, which):
    robot_state = ROBOT_OK if which == "humans" else robot
    human_states = [[1.0, 0.0, 0.0, 0.0]] if which == "robot" else humans
    TRIED["act_one"] += 1
    try:
        vx, vy = policy.act_one(robot_state, human_states)
    except (ValueError, TypeError) as exc:
        _one_line(str(exc), "robot_state", "human_states")
        return
    assert math.isfinite(vx) and math.isfinite(vy), (robot_state, human_states, vx, vy)
    assert math.hypot(vx, vy) <= policy.v_pref + 1e-6


def _points(b):
    """(b, 2) guidance inputs: finite, all-NaN rows (none), half-NaN, inf, absurd, or not real numbers."""
    row = st.one_of(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), st.just((np.nan, np.nan)),
                    st.tuples(ELEMENTS, ELEMENTS))
    return st.one_of(st.lists(row, min_size=b, max_size=b).map(np.array), _arrays((b, 2)), _arrays((b + 1, 2)))


@fuzz(80)
@given(robot_pos=_points(B), wall=_points(B), target=_points(B),
       terms=st.lists(st.tuples(st.sampled_from(["wall", "companion"]), st.sampled_from([0.0, 1.0, 300.0])),
                      min_size=1, max_size=3))
def test_build_guidance_refuses_non_finite_inputs(robot_pos, wall, target, terms):
    import torch

    from colson.guidance.costs import build_guidance
    from colson.sim.state import Observation

    obs = Observation(robot=np.zeros((B, 5), np.float32), humans=np.zeros((B, 0, 4), np.float32),
                      mask=np.zeros((B, 0), bool), robot_pos=robot_pos, wall_point=wall, target_prev_pos=target)
    TRIED["build_guidance"] += 1
    try:
        guidance = build_guidance(terms, obs, SimParams.for_scenario("corridor_companion"))
    except ValueError as exc:
        _one_line(str(exc), "obs.robot_pos", "obs.wall_point", "obs.target_prev_pos")
        return
    x0 = torch.zeros((B, 2), dtype=torch.float64, requires_grad=True)
    total = sum(w * fn(x0, 0) for fn, w in guidance) if guidance else torch.zeros(B, dtype=torch.float64)
    assert torch.isfinite(total).all()  # an accepted input never gives a NaN cost
    if guidance:
        (grad,) = torch.autograd.grad(total.sum(), x0)
        assert torch.isfinite(grad).all()


@fuzz(40)
@given(pad=_arrays((B, 2, 4)), real=_arrays((B, 1, 4)), wall=_points(B))
def test_policy_act_checks_real_pedestrians_only(policy, pad, real, wall):
    from colson.sim.state import Observation

    humans = np.concatenate([np.zeros((B, 1, 4)), np.asarray(pad, dtype=np.complex128).real], axis=1)
    mask = np.array([[True, False, False]] * B)
    obs = Observation(robot=np.tile(np.float32([0, 8, 0, 0, 0]), (B, 1)), humans=humans, mask=mask,
                      robot_pos=np.tile([0.0, -4.0], (B, 1)), wall_point=wall, target_prev_pos=np.full((B, 2), np.nan))
    TRIED["policy.act"] += 1
    try:
        v = policy.act(obs)
    except ValueError as exc:
        _one_line(str(exc), "obs.wall_point")  # the padding never is the reason
        return
    assert np.isfinite(v).all()
    obs.humans[:, :1] = np.asarray(real, dtype=np.complex128).real
    try:
        v = policy.act(obs)
    except ValueError as exc:
        _one_line(str(exc), "obs.humans")
        return
    assert np.isfinite(v).all()
