"""Tests of `colson.sim.social_force`: reference oracles, the numpy twin, invariants and a single compilation."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from colson.sim.social_force import sf_constants, sf_velocities, social_force_velocities
from colson.sim.state import SocialForceParams

from tests.sim.sf_reference import reference_velocities

PARAMS = SocialForceParams()
DT = 0.25
NO_WALLS = np.zeros((0, 2, 2))

# Spec section 9C: toy scene rows (x, y, vx, vy, gx, gy) and the package's values after 1 and 10 steps.
TOY = np.array([[0.0, 0.0, 0.5, 0.0, 4.0, 0.0],
                [2.0, 0.3, -0.8, 0.1, -3.0, 0.0],
                [1.0, -1.5, 0.0, 0.0, 1.0, 3.0]])
TOY_POS_1 = np.array([[0.1812222858699018, 0.0037203718927935],
                      [1.779275357088145, 0.3073793836048481],
                      [1.0018733433155005, -1.3821992076049]])
TOY_VEL_1 = np.array([[0.7248891434796072, 0.01488148757117398],
                      [-0.8828985716474198, 0.02951753441939245],
                      [0.00749337326200151, 0.47120316958040037]])
TOY_POS_10 = np.array([[0.4966961999071995, -0.05533037646254352],
                       [0.6874554497966426, 1.0959225250247988],
                       [1.5018904494961884, -0.27240145267855664]])

# A box around the origin plus a thin wall, as `Walls.segments` would list them.
BOX = np.array([[[-6.0, -6.0], [6.0, -6.0]], [[6.0, -6.0], [6.0, 6.0]], [[6.0, 6.0], [-6.0, 6.0]],
                [[-6.0, 6.0], [-6.0, -6.0]], [[-1.0, 0.5], [2.0, 0.5]]])


def _rollout(pos, vel, goal, steps, segments=None, step=social_force_velocities):
    """Persistent simulator as the package runs it: v = v_new, then p += v_new * dt."""
    pos, vel = pos.copy(), vel.copy()
    for _ in range(steps):
        vel = step(pos, vel, goal, PARAMS, DT, segments)
        pos = pos + vel * DT
    return pos, vel


def _reference_step(pos, vel, goal, params, dt, segments):
    return reference_velocities(pos, vel, goal, dt=dt, segments=segments)


@numba.njit(cache=True)
def _njit_rollout(pos, vel, goal, segments, consts, steps):
    # The crowd simulator's pattern: the kernel called from another kernel with preallocated buffers.
    new = np.empty_like(vel)
    for _ in range(steps):
        sf_velocities(pos, vel, goal, pos.shape[0], segments, consts, new)
        vel[:] = new
        pos += new * consts.dt
    return pos, vel


def _random_scene(rng, n):
    """Spec 9A's scenes: positions and goals in [-5, 5]^2, velocities in [-1, 1]^2, 30% at rest."""
    pos = rng.uniform(-5, 5, (n, 2))
    goal = rng.uniform(-5, 5, (n, 2))
    vel = rng.uniform(-1, 1, (n, 2))
    vel[rng.random(n) < 0.3] = 0.0
    return pos, vel, goal


def test_toy_scene_one_step_matches_package():
    vel = social_force_velocities(TOY[:, :2], TOY[:, 2:4], TOY[:, 4:6], PARAMS, DT)
    np.testing.assert_allclose(vel, TOY_VEL_1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(TOY[:, :2] + vel * DT, TOY_POS_1, rtol=0, atol=1e-9)


def test_toy_scene_ten_steps_matches_package():
    pos, _ = _rollout(TOY[:, :2], TOY[:, 2:4], TOY[:, 4:6], 10)
    np.testing.assert_allclose(pos, TOY_POS_10, rtol=0, atol=1e-9)


def test_toy_scene_from_an_njit_caller():
    pos, _ = _njit_rollout(TOY[:, :2].copy(), TOY[:, 2:4].copy(), TOY[:, 4:6].copy(), NO_WALLS,
                           sf_constants(PARAMS, DT), 10)
    np.testing.assert_allclose(pos, TOY_POS_10, rtol=0, atol=1e-9)


def test_reference_reproduces_toy_oracle():
    """The twin itself must be the package's model before it can judge the kernel."""
    pos, _ = _rollout(TOY[:, :2], TOY[:, 2:4], TOY[:, 4:6], 10, step=_reference_step)
    np.testing.assert_allclose(pos, TOY_POS_10, rtol=0, atol=1e-12)


@pytest.mark.parametrize("segments", [None, BOX], ids=["open", "walls"])
def test_kernel_matches_reference_on_random_scenes(segments):
    rng = np.random.default_rng(7)
    worst = 0.0
    for n in rng.integers(2, 41, 20):
        pos, vel, goal = _random_scene(rng, n)
        p_k, v_k = _rollout(pos, vel, goal, 40, segments)
        p_r, v_r = _rollout(pos, vel, goal, 40, segments, step=_reference_step)
        assert np.isfinite(p_k).all()
        worst = max(worst, np.abs(p_k - p_r).max())
    assert worst < 1e-6


def test_lone_walker_relaxes_to_desired_speed():
    pos, vel, goal = np.zeros((1, 2)), np.zeros((1, 2)), np.array([[10.0, 0.0]])
    speeds = []
    for _ in range(3):
        vel = social_force_velocities(pos, vel, goal, PARAMS, DT)
        pos = pos + vel * DT
        speeds.append(vel[0, 0])
        assert vel[0, 1] == 0.0
    # v' = v + dt (1/tau)(u0 e - v) with dt / tau = 1/2, exact in binary.
    assert speeds == [0.5, 0.75, 0.875]


def test_speed_never_exceeds_cap():
    rng = np.random.default_rng(3)
    cap = PARAMS.speed_cap_factor * PARAMS.desired_speed
    capped = 0
    for _ in range(6):
        # Dense crowds with fast agents so the cap actually binds.
        pos = rng.uniform(-1.5, 1.5, (12, 2))
        vel = rng.uniform(-1.3, 1.3, (12, 2)) / math.sqrt(2)
        goal = -pos
        for _ in range(20):
            vel = social_force_velocities(pos, vel, goal, PARAMS, DT, BOX)
            pos = pos + vel * DT
            speed = np.sqrt(np.sum(vel * vel, axis=1))
            capped += int(np.sum(speed > cap - 1e-9))
            assert speed.max() <= cap * (1 + 1e-15)
    assert capped > 0


def test_wall_pushes_walker_back():
    wall = np.array([[[-5.0, 2.0], [5.0, 2.0]]])
    pos, vel, goal = np.zeros((1, 2)), np.array([[0.0, 1.3]]), np.array([[0.0, 10.0]])
    gaps = []
    for _ in range(60):
        vel = social_force_velocities(pos, vel, goal, PARAMS, DT, wall)
        pos = pos + vel * DT
        gaps.append(2.0 - pos[0, 1])
    assert min(gaps) > 0.5
    # At rest the drive u0 / tau balances the push (wall_u0 / wall_range) exp(-d / wall_range).
    d_eq = PARAMS.wall_range * math.log(PARAMS.wall_u0 / PARAMS.wall_range * PARAMS.tau / PARAMS.desired_speed)
    assert gaps[-1] == pytest.approx(d_eq, abs=1e-6)


def test_wall_force_uses_closest_point_on_segment():
    """Past a segment's end the push comes from the endpoint; alongside it, along the normal."""
    wall = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    zero = np.zeros((1, 2))
    # All three agents sit 1 m from the segment, far enough that dt * force stays under the speed cap.
    for pos, direction in [((0.5, 1.0), (0.0, 1.0)), ((1.6, 0.8), (0.6, 0.8)), ((-0.6, -0.8), (-0.6, -0.8))]:
        p = np.array([pos])
        # Goal = position and v = 0 switch the driving term off, so the step is dt * wall force alone.
        v = social_force_velocities(p, zero, p, PARAMS, DT, wall)
        magnitude = PARAMS.wall_u0 / PARAMS.wall_range * math.exp(-1.0 / PARAMS.wall_range) * DT
        np.testing.assert_allclose(v[0], magnitude * np.array(direction), rtol=1e-12, atol=1e-15)


def test_no_walls_is_bit_identical_to_negligible_walls():
    rng = np.random.default_rng(11)
    pos, vel, goal = _random_scene(rng, 9)
    far = np.array([[[1e4, 1e4], [1e4 + 1.0, 1e4]]])
    base = social_force_velocities(pos, vel, goal, PARAMS, DT)
    assert np.array_equal(base, social_force_velocities(pos, vel, goal, PARAMS, DT, NO_WALLS))
    assert np.array_equal(base, social_force_velocities(pos, vel, goal, PARAMS, DT, far))


def test_agent_at_goal_gives_no_nan():
    pos = np.array([[1.0, 1.0], [0.0, 0.0], [2.0, 1.5]])
    vel = np.array([[0.0, 0.0], [0.4, -0.2], [0.0, 0.0]])
    goal = np.array([[1.0, 1.0], [0.0, 0.0], [-2.0, 1.0]])
    new = social_force_velocities(pos, vel, goal, PARAMS, DT)
    assert np.isfinite(new).all()
    np.testing.assert_allclose(new, reference_velocities(pos, vel, goal), rtol=0, atol=1e-12)
    alone = social_force_velocities(pos[:1], vel[:1], goal[:1], PARAMS, DT)
    assert np.array_equal(alone, np.zeros((1, 2)))
    p, v = _rollout(pos, vel, goal, 40, BOX)
    assert np.isfinite(p).all() and np.isfinite(v).all()


def test_rows_beyond_n_are_ignored_and_untouched():
    """The simulator passes padded buffers: only the first n rows are agents, the rest must not matter."""
    n, m = 3, 6
    rng = np.random.default_rng(5)
    pos, vel, goal = (np.ascontiguousarray(x) for x in _random_scene(rng, m))
    junk = pos.copy()
    junk[n:] = np.nan
    out = np.full((m, 2), 7.0)
    sf_velocities(junk, vel, goal, n, NO_WALLS, sf_constants(PARAMS, DT), out)
    assert np.array_equal(out[:n], social_force_velocities(pos[:n], vel[:n], goal[:n], PARAMS, DT))
    assert (out[n:] == 7.0).all()


def test_inputs_are_not_mutated():
    pos, vel, goal = (TOY[:, 2 * i:2 * i + 2].copy() for i in range(3))
    before = [pos.copy(), vel.copy(), goal.copy()]
    social_force_velocities(pos, vel, goal, PARAMS, DT, BOX)
    for x, y in zip((pos, vel, goal), before):
        assert np.array_equal(x, y)


def test_wrapper_rejects_aliased_out():
    vel = TOY[:, 2:4].copy()
    with pytest.raises(ValueError, match="share memory"):
        social_force_velocities(TOY[:, :2], vel, TOY[:, 4:6], PARAMS, DT, out=vel)


def test_constants_match_package():
    c = sf_constants(PARAMS, DT)
    assert (c.tau, c.u0, c.v0, c.sigma, c.speed_cap, c.out_of_view_weight, c.h) == (0.5, 1.0, 10.0, 0.3, 1.3, 0.5, 1e-3)
    cos_fov = c.cos_half_fov
    # The package's np.cos(200.0 / 2.0 / 180.0 * np.pi). The reference documentation prints -0.17364817766693033,
    # the double nearest cos(100 deg) itself, one ulp away from what that expression gives.
    assert cos_fov == -0.1736481776669303
    assert abs(cos_fov - -0.17364817766693033) <= math.ulp(cos_fov)
    assert (c.wall_u0, c.wall_range, c.dt) == (10.0, 0.2, DT)
    assert all(type(v) is float for v in sf_constants(SocialForceParams(tau=1, v0=10), 1))


def test_compiles_once():
    # Lists, integer arrays, Fortran order, integer dt, missing walls and an njit caller: one signature.
    social_force_velocities([[0, 0], [1, 1]], np.zeros((2, 2), dtype=np.int64), [[3, 0], [0, 3]], PARAMS, 1)
    social_force_velocities(np.asfortranarray(TOY[:, :2]), TOY[:, 2:4], TOY[:, 4:6], PARAMS, DT, BOX.tolist())
    social_force_velocities(TOY[:, :2], TOY[:, 2:4], TOY[:, 4:6], PARAMS, DT, out=np.empty((3, 2)))
    _njit_rollout(TOY[:, :2].copy(), TOY[:, 2:4].copy(), TOY[:, 4:6].copy(), BOX, sf_constants(PARAMS, DT), 2)
    assert len(sf_velocities.signatures) == 1
