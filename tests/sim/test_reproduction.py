"""The paper's reference rows, on its own 500 test cases: ORCA robot against ORCA and social-force crowds."""

import json
from pathlib import Path

import numpy as np
import pytest

from colson.eval.metrics import aggregate
from colson.eval.rollouts import OrcaRobot, run_episodes
from colson.sim.state import Outcome, SimParams

# Table I and II 'ORCA (for reference)': success, collision, exec. time (s), return
PAPER = {
    ("orca", True): (1.0, 0.0, 10.02, 0.542),
    ("orca", False): (0.428, 0.568, 10.93, 0.081),
    ("sf", True): (0.908, 0.092, 9.79, 0.544),
    ("sf", False): (0.190, 0.810, 10.82, -0.088),
}

# per-case outcomes (s/c) of the original social-force environment with the ORCA robot, test cases 0-499,
# visible then invisible (RGL's crowd_sim with the socialforce 0.1.0 package)
_LINES = (Path(__file__).parent / "data" / "sf_reference_outcomes.txt").read_text().split()
SF_VISIBLE, SF_INVISIBLE = _LINES[0], _LINES[1]

# the original CrowdNav simulator (RVO2 ORCA pedestrians, its ORCA robot) at 10, 15 and 20 pedestrians: each test
# case's outcome (s/c/t) and step count, and each row's aggregates
_DENSITY = json.loads((Path(__file__).parent / "data" / "crowdnav_orca_density_outcomes.json").read_text())["rows"]
_LETTER = {Outcome.SUCCESS: "s", Outcome.COLLISION: "c", Outcome.TIMEOUT: "t"}


@pytest.mark.parametrize("key", list(PAPER), ids=lambda k: f"{k[0]}-{'visible' if k[1] else 'invisible'}")
def test_orca_reference_row(key):
    hm, visible = key
    p = SimParams(human_model=hm, robot_visible=visible)
    m = aggregate(run_episodes(OrcaRobot(), p, range(500)), p.time_limit)
    success, collision, time, ret = PAPER[key]
    assert m["success_rate"] == pytest.approx(success, abs=0.004)
    assert m["collision_rate"] == pytest.approx(collision, abs=0.004)
    assert m["nav_time"] == pytest.approx(time, abs=0.03)
    assert m["avg_return"] == pytest.approx(ret, abs=0.005)


@pytest.mark.parametrize("visible,expected", [(True, SF_VISIBLE), (False, SF_INVISIBLE)])
def test_social_force_outcomes_case_by_case(visible, expected):
    p = SimParams(human_model="sf", robot_visible=visible)
    recs = run_episodes(OrcaRobot(), p, range(500))
    got = "".join("s" if r.outcome == Outcome.SUCCESS else "c" for r in recs)
    assert got == expected


def test_social_force_test_case_0_first_step():
    """The original environment's values: human 0 after one env step of test case 0, visible; episode lengths."""
    import numpy as np

    from colson.sim.crowd import Crowd
    from colson.sim.scenarios import generate

    for visible, pos0, end in ((True, (-2.5771319831023098, -2.7468289110934174), (Outcome.SUCCESS, 11.25)),
                               (False, (-2.5770128539764512, -2.7468808087414232), (Outcome.COLLISION, 6.0))):
        p = SimParams(human_model="sf", robot_visible=visible)
        crowd = Crowd(p)
        state = crowd.initial_state([generate(p, "test", 0)], np.array([0]))
        crowd.step(state, crowd.orca_actions(state))
        np.testing.assert_allclose(state.human_pos[0, 0], pos0, atol=1e-9)
        rec = run_episodes(OrcaRobot(), p, [0])[0]
        assert (rec.outcome, rec.time) == end


@pytest.mark.parametrize("row", _DENSITY, ids=lambda r: f"n{r['humans']}-{r['robot']}")
def test_orca_density_cases_equal_crowdnav(row):
    """Every test case's outcome and step count, and the row's aggregates, as in the original simulator: the
    spawn rule draws CrowdNav's cases at every crowd size (no relaxed spacing at 20 pedestrians)."""
    p = SimParams(num_humans=row["humans"], robot_visible=row["robot"] == "visible")
    recs = run_episodes(OrcaRobot(), p, range(500))
    got = "".join(_LETTER[Outcome(r.outcome)] for r in recs)
    differ = [i for i, (a, b) in enumerate(zip(got, row["outcomes"])) if a != b]
    assert not differ, f"cases whose outcome differs from CrowdNav's: {differ[:20]}"
    steps = np.array([r.steps for r in recs])
    differ = np.nonzero(steps != np.array(row["episode_steps"]))[0].tolist()
    assert not differ, f"cases whose step count differs from CrowdNav's: {differ[:20]}"
    m = aggregate(recs, p.time_limit)
    assert m["success_rate"] == pytest.approx(row["success_rate"], abs=1e-9)
    assert m["nav_time"] == pytest.approx(row["nav_time"], abs=5e-4)
    assert m["avg_return"] == pytest.approx(row["avg_return"], abs=5e-5)
