"""Guidance costs: J_w's cases against hand-computed values, gradients, NaN rows, build_guidance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from colson.guidance.costs import build_guidance, companion_cost, wall_cost
from colson.sim.state import Observation, SimParams

DT = 0.5
RADIUS = 0.3

# Each row: robot p^r, wall point p^w, x0_hat, v_pref, J_w by hand (dt = 0.5, d_r = 0.3, eps negligible).
WALL_CASES = {
    # v = (-0.5, 0); v_before = (1, 0), v . v_before = -0.5 < 0; v_after = (1, 0) - 0.5 v = (1.25, 0), c = 1 > 0
    # -> first case: 0.
    "moving_away": ((0.0, 0.0), (1.0, 0.0), (-0.5, 0.0), 1.0, 0.0),
    # v = (0.6, 0), v . v_before = 0.6 >= 0; v_after = (0.7, 0), c = 1; xi = 0.7 - 0.3 = 0.4
    # -> c exp(-xi^2) = exp(-0.16) = 0.8521437890.
    "approaching_head_on": ((0.0, 0.0), (1.0, 0.0), (0.6, 0.0), 1.0, 0.8521437889662113),
    # v = (0.8, 0.4) (|x0_hat| = 0.894 < 1, no disc clip); v_after = (1 - 0.4, -0.2) = (0.6, -0.2),
    # |v_after| = sqrt(0.4) = 0.6324555; c = 0.6 / 0.6324555 = 0.9486833; xi = 0.3324555, xi^2 = 0.1105267,
    # exp(-xi^2) = 0.8953624 -> J = 0.9486833 * 0.8953624 = 0.8494154.
    "approaching_oblique": ((0.0, 0.0), (1.0, 0.0), (0.8, 0.4), 1.0, 0.849415393386106),
    # v = (0, 0.5), v . v_before = 0: the >= branch; v_after = (1, -0.25), |v_after| = sqrt(1.0625) = 1.0307764,
    # c = 1 / 1.0307764 = 0.9701425; xi = 0.7307764, xi^2 = 0.5340342, exp = 0.5862352 -> J = 0.5687317.
    "tangential_counts_as_approaching": ((0.0, 0.0), (1.0, 0.0), (0.0, 0.5), 1.0, 0.5687317102333245),
    # The step crosses p^w: p^w = (0.4, 0), v = (0.9, 0), v_after = (0.4 - 0.45, 0) = (-0.05, 0); c = -1;
    # xi = 0.05 - 0.3 = -0.25 -> -c (|xi| + 1) = 1.25.
    "crossing": ((0.0, 0.0), (0.4, 0.0), (0.9, 0.0), 1.0, 1.25),
    # Translation and v_pref: p^r = (2, -1), p^w = (3, -1); v_pref = 2 maps x0_hat (0.3, 0) to v = (0.6, 0):
    # the head-on case again, exp(-0.16).
    "shifted_v_pref_2": ((2.0, -1.0), (3.0, -1.0), (0.3, 0.0), 2.0, 0.8521437889662113),
    # Outside the box: x0_hat = (3, 4) maps to the rim, v = (0.6, 0.8); v_after = (1 - 0.3, -0.4) = (0.7, -0.4),
    # |v_after| = sqrt(0.65) = 0.8062258, c = 0.7 / 0.8062258 = 0.8682431, xi = 0.5062258, xi^2 = 0.2562645,
    # exp = 0.7739372 -> J = 0.6719657.
    "outside_box_maps_to_disc": ((0.0, 0.0), (1.0, 0.0), (3.0, 4.0), 1.0, 0.6719656734128254),
}


@pytest.mark.parametrize("case", list(WALL_CASES), ids=list(WALL_CASES))
def test_wall_cost_cases(case):
    robot, wall, x0, v_pref, expected = WALL_CASES[case]
    fn = wall_cost(np.array([robot]), np.array([wall]), RADIUS, DT, v_pref)
    j = fn(torch.tensor([x0], dtype=torch.float64), 0)
    assert j.shape == (1,)
    assert float(j[0]) == pytest.approx(expected, rel=1e-6, abs=1e-9)


def test_wall_cost_batched_rows_match_single_rows():
    rows = list(WALL_CASES.values())
    fn = wall_cost(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]), RADIUS, DT, 1.0)
    x0 = torch.tensor([r[2] for r in rows], dtype=torch.float64)
    # v_pref differs in one row; only compare the v_pref = 1 rows here.
    keep = [i for i, r in enumerate(rows) if r[3] == 1.0]
    np.testing.assert_allclose(fn(x0, 0).numpy()[keep], [rows[i][4] for i in keep], rtol=1e-6, atol=1e-9)


def test_float32_input_gives_float32_cost():
    fn = wall_cost(np.zeros((1, 2)), np.array([[1.0, 0.0]]), RADIUS, DT, 1.0)
    j = fn(torch.tensor([[0.6, 0.0]]), 3)
    assert j.dtype == torch.float32
    assert float(j[0]) == pytest.approx(math.exp(-0.16), rel=1e-6)


@pytest.mark.parametrize("x0", [(0.8, 0.4), (0.5, -0.3), (0.9, 0.2), (-0.5, 0.1), (2.0, 1.5)],
                         ids=["approach", "approach_low", "cross", "away", "outside_disc"])
def test_wall_cost_gradient_matches_finite_differences(x0):
    # Inside a smooth branch the autograd gradient must equal central differences (float64). The crossing
    # point uses p^w = (0.4, 0.05) so that the step crosses it.
    wall = (0.4, 0.05) if x0 == (0.9, 0.2) else (1.0, 0.0)
    fn = wall_cost(np.zeros((1, 2)), np.array([wall]), RADIUS, DT, 1.0)
    x = torch.tensor([x0], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a: fn(a, 0), (x,), eps=1e-6, atol=1e-7)


def test_companion_cost_value_and_gradient():
    # p^r = (1, 2), p^i_{t-1} = (2, 2), v = (0.4, 0.6): p^r + dt v = (1.2, 2.3), difference (0.8, -0.3),
    # J_c = 0.64 + 0.09 = 0.73; grad_v J_c = -2 dt (0.8, -0.3) = (-0.8, 0.3).
    fn = companion_cost(np.array([[1.0, 2.0]]), np.array([[2.0, 2.0]]), DT, 1.0)
    x = torch.tensor([[0.4, 0.6]], dtype=torch.float64, requires_grad=True)
    j = fn(x, 0)
    assert float(j[0].detach()) == pytest.approx(0.73, rel=1e-12)
    (g,) = torch.autograd.grad(j.sum(), x)
    np.testing.assert_allclose(g.numpy(), [[-0.8, 0.3]], rtol=1e-12)
    assert torch.autograd.gradcheck(lambda a: fn(a, 0), (x.detach().requires_grad_(True),), eps=1e-6, atol=1e-7)


@pytest.mark.parametrize("kind", ["wall", "companion"])
def test_nan_rows_cost_zero_with_zero_gradient(kind):
    robot = np.array([[0.0, 0.0], [0.0, 0.0], [5.0, 5.0]])
    point = np.array([[0.8, 0.0], [np.nan, np.nan], [5.0, 6.0]])
    fn = (wall_cost(robot, point, RADIUS, DT, 1.0) if kind == "wall"
          else companion_cost(robot, point, DT, 1.0))
    x = torch.tensor([[0.6, 0.1], [0.6, 0.1], [0.1, 0.6]], dtype=torch.float64, requires_grad=True)
    j = fn(x, 0)
    (g,) = torch.autograd.grad(j.sum(), x)
    j = j.detach()
    assert torch.isfinite(j).all() and torch.isfinite(g).all()
    assert float(j[1]) == 0.0 and torch.equal(g[1], torch.zeros(2, dtype=torch.float64))
    assert float(j[0]) > 0 and float(j[2]) > 0 and g[0].abs().sum() > 0


def test_wall_cost_finite_when_robot_on_wall_point():
    # v_before = 0: c = 0 / (0 + eps) = 0, the c <= 0 branch gives -0 (|xi| + 1) = 0; nothing may be NaN,
    # including at x0_hat = 0 where |v_after| = 0 too.
    fn = wall_cost(np.zeros((2, 2)), np.zeros((2, 2)), RADIUS, DT, 1.0)
    x = torch.tensor([[0.5, 0.2], [0.0, 0.0]], dtype=torch.float64, requires_grad=True)
    j = fn(x, 0)
    (g,) = torch.autograd.grad(j.sum(), x)
    assert torch.isfinite(j).all() and torch.isfinite(g).all()
    np.testing.assert_array_equal(j.detach().numpy(), [0.0, 0.0])


def _obs(robot_pos, wall_point, target_prev_pos) -> Observation:
    b = len(robot_pos)
    return Observation(robot=np.zeros((b, 5), np.float32), humans=np.zeros((b, 1, 4), np.float32),
                       mask=np.ones((b, 1), bool), robot_pos=np.asarray(robot_pos, float),
                       wall_point=np.asarray(wall_point, float), target_prev_pos=np.asarray(target_prev_pos, float))


def test_build_guidance_terms_weights_and_composition():
    params = SimParams(dt=DT, robot_radius=RADIUS)
    obs = _obs([[0.0, 0.0]], [[1.0, 0.0]], [[0.0, 1.0]])
    assert build_guidance([], obs, params) == []
    assert build_guidance([("wall", 0.0), ("companion", 0.0)], obs, params) == []
    terms = build_guidance([("wall", 2.0), ("companion", 0.5), ("wall", 0.0)], obs, params)
    assert [w for _, w in terms] == [2.0, 0.5]
    x = torch.tensor([[0.6, 0.0]], dtype=torch.float64)
    total = sum(w * fn(x, 0) for fn, w in terms)
    # wall: head-on case, exp(-0.16); companion: (0, 1) - (0.3, 0) -> 0.09 + 1 = 1.09.
    assert float(total[0]) == pytest.approx(2.0 * math.exp(-0.16) + 0.5 * 1.09, rel=1e-7)  # eps = 1e-8 in c
    # The policy's own action scale overrides params.robot_v_pref: x0_hat (0.3, 0) at v_pref 2 is v = (0.6, 0).
    (fn, _), = build_guidance([("wall", 1.0)], obs, params, v_pref=2.0)
    assert float(fn(torch.tensor([[0.3, 0.0]], dtype=torch.float64), 0)[0]) == pytest.approx(math.exp(-0.16))


@pytest.mark.parametrize("terms", [[("walls", 1.0)], [("wall", -1.0)], [("companion", float("nan"))]])
def test_build_guidance_rejects_bad_terms(terms):
    obs = _obs([[0.0, 0.0]], [[1.0, 0.0]], [[0.0, 1.0]])
    with pytest.raises(ValueError, match="guidance"):
        build_guidance(terms, obs, SimParams())
