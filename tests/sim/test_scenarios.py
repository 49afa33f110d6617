import numpy as np
import pytest

from colson.sim.scenarios import case_seed, generate, scenario_walls
from colson.sim.state import SimParams

# the reference's test case 0 (seed 1000) pedestrian starts
CASE0 = [(-2.6626, -2.8380), (-3.6025, 0.1590), (3.7671, 0.7452), (1.8872, -3.1112), (-3.4340, 2.7513)]


def test_test_case_0_is_the_papers():
    e = generate(SimParams(), "test", 0)
    np.testing.assert_allclose(e.human_pos, CASE0, atol=1e-4)
    np.testing.assert_allclose(e.human_goal, -e.human_pos)
    np.testing.assert_array_equal(e.robot_pos, [0, -4])
    np.testing.assert_array_equal(e.robot_goal, [0, 4])


def test_matches_legacy_global_rng_draw_order():
    """Independent re-derivation with np.random's global legacy stream, as CrowdNav draws it."""
    for case in (0, 17, 333):
        np.random.seed(1000 + case)
        humans = []
        agents = [((0.0, -4.0), (0.0, 4.0))]
        for _ in range(5):
            while True:
                angle = np.random.random() * np.pi * 2
                nx = (np.random.random() - 0.5)
                ny = (np.random.random() - 0.5)
                px, py = 4 * np.cos(angle) + nx, 4 * np.sin(angle) + ny
                if not any(np.linalg.norm((px - a[0][0], py - a[0][1])) < 0.8
                           or np.linalg.norm((px - a[1][0], py - a[1][1])) < 0.8 for a in agents):
                    break
            humans.append((px, py))
            agents.append(((px, py), (-px, -py)))
        np.testing.assert_array_equal(generate(SimParams(), "test", case).human_pos, humans)


def test_split_seed_ranges_are_disjoint():
    test = {case_seed("test", i) for i in range(500)}
    val = {case_seed("val", i) for i in range(100)}
    train = {case_seed("train", i) for i in range(0, 10**7, 9973)}
    assert not (test & val) and not (test & train) and not (val & train)
    with pytest.raises(ValueError, match="case must be in 0..499"):
        case_seed("test", 500)
    with pytest.raises(ValueError, match="split must be one of"):
        case_seed("dev", 0)


@pytest.mark.parametrize("n", [20, 40, 80])
def test_dense_crowds_terminate_with_spacing(n):
    e = generate(SimParams(num_humans=n), "test", 1)
    assert e.human_pos.shape == (n, 2) and np.isfinite(e.human_pos).all()
    if n == 20:  # the original rule is still satisfiable: full 0.8 m spacing
        d = np.linalg.norm(e.human_pos[:, None] - e.human_pos[None], axis=-1) + np.eye(n) * 9
        assert d.min() >= 0.8


def test_square_crossing_goals_on_other_side():
    e = generate(SimParams(scenario="square_crossing"), "test", 3)
    assert (np.sign(e.human_pos[:, 0]) != np.sign(e.human_goal[:, 0])).all()


def test_corridor_and_companion_layout():
    p = SimParams(scenario="corridor", num_humans=3)
    walls = scenario_walls(p)
    assert len(walls.polygons) == 2 and walls.segments.shape == (8, 2, 2)
    e = generate(p, "test", 0)
    assert (np.abs(e.human_pos[:, 0]) < p.corridor_width / 2).all() and (e.human_pos[:, 1] > 0).all()
    assert (e.human_goal[:, 1] < -p.corridor_length / 2).all()  # they walk out of the far end, not park inside
    # The route keeps right: start and goal corridor_offset right of the centre line, 1.2 m clear of the wall.
    assert e.robot_pos[0] == e.robot_goal[0] == p.corridor_offset > 0
    assert p.corridor_width / 2 - p.corridor_offset - p.robot_radius == pytest.approx(1.2)
    centred = generate(p.replace(corridor_offset=0.0), "test", 0)
    assert centred.robot_pos[0] == 0.0 and np.array_equal(centred.human_pos, e.human_pos)  # same pedestrians
    sides = []
    for case in range(20):
        c = generate(SimParams(scenario="companion"), "test", case)
        lateral = c.human_pos[0, 0] - c.robot_pos[0]  # the target walks beside the robot, level with it
        assert c.target == 0 and 0.8 <= abs(lateral) <= 1.2 and abs(c.human_pos[0, 1] - c.robot_pos[1]) <= 0.2
        assert c.human_goal[0, 1] > c.robot_goal[1] + 0.7 and np.sign(c.human_goal[0, 0]) == np.sign(lateral)
        sides.append(np.sign(lateral))
    assert len(set(sides)) == 2  # either side


def test_bad_parameters_name_the_field():
    with pytest.raises(ValueError, match="scenario must be one of circle_crossing"):
        SimParams(scenario="maze")
    with pytest.raises(ValueError, match="human_radius must be a finite number > 0"):
        SimParams(human_radius=-0.3)
    with pytest.raises(ValueError, match="corridor_offset must lie strictly between -1.325 and 1.325 m"):
        SimParams(scenario="corridor", corridor_width=3.25, corridor_offset=1.6)
    SimParams(scenario="circle_crossing", corridor_width=3.25, corridor_offset=1.6)  # no corridor, no check
    with pytest.raises(ValueError, match="human_model must be one of orca, sf"):
        SimParams(human_model="rvo")


def test_for_scenario_gives_each_scenario_its_own_crowd():
    assert SimParams.for_scenario("corridor").num_humans == 3  # Table III's three pedestrians
    assert SimParams.for_scenario("companion").num_humans == 5
    assert SimParams.for_scenario("corridor", 7, robot_visible=False) == SimParams(scenario="corridor", num_humans=7,
                                                                                   robot_visible=False)
    with pytest.raises(ValueError, match="scenario must be one of circle_crossing"):
        SimParams.for_scenario("maze")


def test_corridor_companion_is_the_corridor_with_a_target_on_the_open_side():
    p = SimParams.for_scenario("corridor_companion")
    assert p.num_humans == 4 and len(scenario_walls(p).polygons) == 2
    for case in range(20):
        e = generate(p, "test", case)
        hallway = generate(SimParams.for_scenario("corridor"), "test", case)
        np.testing.assert_array_equal(e.human_pos[1:], hallway.human_pos)  # the corridor case of the same seed
        np.testing.assert_array_equal(e.human_goal[1:], hallway.human_goal)
        np.testing.assert_array_equal(e.robot_pos, hallway.robot_pos)
        lateral = e.human_pos[0, 0] - e.robot_pos[0]  # left of the robot, the side away from the near wall
        assert e.target == 0 and -1.2 <= lateral <= -0.8 and abs(e.human_pos[0, 1] - e.robot_pos[1]) <= 0.2
        assert e.human_speed[0] == p.companion_target_speed and e.human_goal[0, 1] > e.robot_goal[1] + 0.7
    narrow = SimParams.for_scenario("corridor_companion", corridor_width=2.0, corridor_offset=0.0)
    e = generate(narrow, "test", 0)
    assert e.human_pos[0, 0] - narrow.human_radius >= -1.0 + 0.1 - 1e-12  # kept off the left wall
    with pytest.raises(ValueError, match="corridor_offset must lie strictly between"):
        SimParams.for_scenario("corridor_companion", corridor_width=3.0, corridor_offset=1.5)
    with pytest.raises(ValueError, match="num_humans must be >= 1 in the corridor_companion scenario"):
        SimParams.for_scenario("corridor_companion", 0)
