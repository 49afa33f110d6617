"""`colson.guidance.parse_guidance`, the one parser of guidance terms, and the places that use it: the API, the
grid and the command line, each naming its field in errors."""

import math

import pytest
from click.testing import CliRunner

from colson.guidance import COSTS, GUIDANCE_NAMES, Term, parse_guidance


def test_text_and_pairs_parse_to_terms():
    got = parse_guidance(["wall:300", "companion:0.5", ("wall", 2), ("companion", 0.0)])
    assert got == (Term("wall", 300.0), Term("companion", 0.5), Term("wall", 2.0), Term("companion", 0.0))
    assert got == (("wall", 300.0), ("companion", 0.5), ("wall", 2.0), ("companion", 0.0))  # plain pairs too
    assert all(type(t.weight) is float for t in got)
    assert parse_guidance([]) == () and parse_guidance(got) == got
    assert GUIDANCE_NAMES == tuple(COSTS) and {"wall", "companion"} <= set(COSTS)


def test_a_term_without_weight_takes_the_policys_tuned_weight():
    assert parse_guidance(["wall", "companion:5"]) == (("wall", None), ("companion", 5.0))  # form only
    tuned = {"wall": 300.0, "companion": 60.0}  # the shipped QSM-A's sidecar
    assert parse_guidance(["wall", "companion:5", ("companion", None)], tuned) == (
        ("wall", 300.0), ("companion", 5.0), ("companion", 60.0))
    with pytest.raises(ValueError, match="guidance 'wall' has no weight and policy 'qsm' carries no tuned wall "
                                         "weight .* give the weight as wall:WEIGHT"):
        parse_guidance(["wall"], {}, policy="qsm")


@pytest.mark.parametrize("terms,message", [
    (["foo"], "--guidance: unknown term 'foo'; allowed: wall, companion"),
    (["walls:1"], "--guidance: unknown term 'walls'; allowed: wall, companion"),
    (["wall:"], "--guidance weight must be a number; got '' for 'wall'"),
    (["wall:heavy"], "--guidance weight must be a number; got 'heavy' for 'wall'"),
    (["wall:-1"], "--guidance weight must be a finite number >= 0; got '-1' for 'wall'"),
    (["companion:nan"], "--guidance weight must be a finite number >= 0; got 'nan' for 'companion'"),
    (["wall:1e400"], "--guidance weight must be a finite number >= 0; got '1e400'"),
    ([("wall", True)], "--guidance weight must be a number; got True"),
    ([("wall", math.inf)], "finite number >= 0; got inf"),
    ([3], "--guidance: each term must be NAME\\[:WEIGHT\\] text or a \\(name, weight\\) pair; got 3"),
    ("wall:3", "--guidance must be a sequence of NAME\\[:WEIGHT\\] terms, not one string"),
])
def test_bad_terms_name_the_field_and_what_is_allowed(terms, message):
    with pytest.raises(ValueError, match=message):
        parse_guidance(terms, field="--guidance")


def test_the_api_and_the_grid_parse_with_it():
    from colson import api, grid

    assert api.parse_guidance(["wall", "companion:2"], {"wall": 3.0}) == (("wall", 3.0), ("companion", 2.0))
    with pytest.raises(ValueError, match="^guidance: unknown term 'x'; allowed: wall, companion"):
        api.EvalSpec(guidance=("x:1",))
    with pytest.raises(grid.GridError, match="^grid key 'guidance': unknown term 'walls'; allowed: wall, companion"):
        grid.parse_grid({"methods": ["qsm-a"], "guidance": [["walls"]]})


@pytest.mark.parametrize("command", [["eval", "--episodes", "1"], ["render", "--out", "x.png"]])
def test_the_command_line_names_its_option(command):
    from colson.cli import main

    res = CliRunner().invoke(main, [*command, "--guidance", "wall:1", "--guidance", "foo"])
    assert res.exit_code != 0
    assert "Error: --guidance: unknown term 'foo'; allowed: wall, companion" in res.output, res.output
