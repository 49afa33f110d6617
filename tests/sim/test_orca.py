"""colson.sim.orca against the RVO2 C++ library (pyrvo), side by side on the same scenes."""

from __future__ import annotations

import numpy as np
import pytest

from colson.sim.orca import OrcaConstants, build_obstacles, orca_step_all, orca_velocity, orca_work

pyrvo = pytest.importorskip("pyrvo")

STEPS = 40
# Both sides compute in float32 with the same operation order, so they agree to the last bit; the
# tolerance only absorbs a stray ulp (a real discrepancy grows far beyond it within 40 steps).
ATOL = 1e-5


def rect(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)  # counter-clockwise


L_SHAPE = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=np.float64)  # reflex at (1, 1)


def random_walls(rng, count, extent):
    """Axis-aligned rectangles and thin segments scattered over [-extent, extent]^2."""
    polys = []
    for _ in range(count):
        cx, cy = rng.uniform(-extent, extent, 2)
        if rng.random() < 0.5:
            w, h = rng.uniform(0.3, 1.5, 2)
            polys.append(rect(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2))
        else:
            angle, length = rng.uniform(0, np.pi), rng.uniform(0.5, 3.0)
            d = 0.5 * length * np.array([np.cos(angle), np.sin(angle)])
            polys.append(np.array([[cx, cy] - d, [cx, cy] + d]))
    return polys


def clearance(p, polys):
    """Distance from p to the nearest wall edge, negative inside a closed polygon."""
    best = np.inf
    for poly in polys:
        k = len(poly)
        edges = [(poly[0], poly[1])] if k == 2 else [(poly[j], poly[(j + 1) % k]) for j in range(k)]
        for a, b in edges:
            t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
            best = min(best, np.linalg.norm(p - (a + t * (b - a))))
        if k > 2:
            inside = all((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) > 0 for a, b in edges)
            if inside:
                best = -best
    return best


def free_points(rng, count, extent, polys, margin):
    pts = []
    for _ in range(100_000):
        if len(pts) == count:
            return np.array(pts)
        p = rng.uniform(-extent, extent, 2)
        if clearance(p, polys) > margin and all(np.linalg.norm(p - q) > 2 * margin for q in pts):
            pts.append(p)
    raise RuntimeError(f"could not place {count} points")


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def reference_sim(dt, nd, maxn, th, tho, polys):
    sim = pyrvo.RVOSimulator(dt, nd, maxn, th, tho, 0.3, 1.0)
    for poly in polys:
        sim.add_obstacle([tuple(map(float, v)) for v in poly])
    sim.process_obstacles()
    return sim


def unit_capped(v):
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    return np.where(norm > 1.0, v / np.maximum(norm, 1e-12), v)


def run_side_by_side(pos, goal, radius, max_speed, polys=(), dt=0.25, nd=10.0, maxn=10, th=5.0, tho=5.0):
    """RVO2's own loop (all velocities, then pos += vel * dt in float32) on both implementations.

    Returns the largest position and velocity differences and what RVO2 went through on the way: whether
    some agent had a truncated neighbour list, needed linearProgram3 (its final velocity violates one
    of its own ORCA lines), or had obstacle half-planes.
    """
    n = len(pos)
    pos, radius, max_speed = f32(pos), f32(radius), f32(max_speed)
    sim = reference_sim(dt, nd, maxn, th, tho, polys)
    for k in range(n):
        sim.add_agent(tuple(pos[k]), nd, maxn, th, tho, float(radius[k]), float(max_speed[k]))
    obstacles = build_obstacles(polys)
    vel = np.zeros((n, 2))
    err_pos = err_vel = 0.0
    seen = {"truncated": False, "lp3": False, "obstacle_lines": False}
    for _ in range(STEPS):
        pref = f32(unit_capped(goal - pos))
        for k in range(n):
            sim.set_agent_pref_velocity(k, tuple(pref[k]))
        sim.do_step()
        vel = orca_step_all(pos, vel, radius, pref, max_speed, obstacles, nd, maxn, th, tho, dt)
        pos = (pos.astype(np.float32) + vel.astype(np.float32) * np.float32(dt)).astype(np.float64)
        ref_pos = np.array([sim.get_agent_position(k).to_tuple() for k in range(n)])
        ref_vel = np.array([sim.get_agent_velocity(k).to_tuple() for k in range(n)])
        err_pos = max(err_pos, float(np.abs(ref_pos - pos).max()))
        err_vel = max(err_vel, float(np.abs(ref_vel - vel).max()))
        for k in range(n):
            num_agents = sim.get_agent_num_agent_neighbors(k)
            seen["truncated"] |= num_agents == maxn and n - 1 > maxn
            num_lines = sim.get_agent_num_orca_lines(k)
            seen["obstacle_lines"] |= num_lines > num_agents
            vx, vy = ref_vel[k]
            for j in range(num_lines):
                (dx, dy), (px, py) = sim.get_agent_orca_line(k, j)
                seen["lp3"] |= dx * (py - vy) - dy * (px - vx) > 1e-4
    return err_pos, err_vel, seen


def reference_vertices(polys):
    sim = reference_sim(0.25, 10.0, 10, 5.0, 5.0, polys)
    m = sim.get_num_obstacle_vertices()
    point = np.array([sim.get_obstacle_vertex(k).to_tuple() for k in range(m)], dtype=np.float32).reshape(m, 2)
    nxt = np.array([sim.get_next_obstacle_vertex(k) for k in range(m)], dtype=np.int64)
    prev = np.array([sim.get_prev_obstacle_vertex(k) for k in range(m)], dtype=np.int64)
    return sim, point, nxt, prev


CROSSING = [np.array([[-3.0, 0.0], [3.0, 0.0]]), np.array([[0.0, -1.0], [0.0, 1.0]])]
POLYGON_SETS = {
    "empty": [],
    "rectangle": [rect(-1, -1, 1, 0.5)],
    "crossing_segments": CROSSING,
    "mixed": [rect(-1, -1, 0, 0.5), np.array([[1.0, -2.0], [1.5, 2.0]]), rect(2, 1, 3, 1.5), L_SHAPE + 3.0],
    "random": random_walls(np.random.default_rng(7), 12, 5.0),
}


@pytest.mark.parametrize("name", list(POLYGON_SETS))
def test_obstacle_vertices_match_rvo2(name):
    polys = POLYGON_SETS[name]
    _, point, nxt, prev = reference_vertices(polys)
    ours = build_obstacles(polys)
    np.testing.assert_array_equal(ours.point, point)
    np.testing.assert_array_equal(ours.next, nxt)
    np.testing.assert_array_equal(ours.prev, prev)
    np.testing.assert_array_equal(ours.next[ours.prev], np.arange(len(point)))
    np.testing.assert_allclose(np.linalg.norm(ours.direction, axis=1), 1.0, atol=1e-6)
    assert sorted(ours.tree[:, 0]) == list(range(len(point)))  # every vertex sits in one tree node
    if name == "crossing_segments":
        assert len(point) > sum(len(p) for p in polys)  # the tree cut an edge


def test_kdtree_split_creates_vertices_like_rvo2():
    counts = []
    for seed in range(4):
        polys = random_walls(np.random.default_rng(seed), 15, 4.0)
        _, point, nxt, _ = reference_vertices(polys)
        ours = build_obstacles(polys)
        np.testing.assert_array_equal(ours.point, point)
        np.testing.assert_array_equal(ours.next, nxt)
        counts.append(len(point) - sum(len(p) for p in polys))
    assert max(counts) > 0


def test_convexity_flags():
    ours = build_obstacles([L_SHAPE, np.array([[0.0, 5.0], [1.0, 5.0]])])
    assert ours.convex[:8].tolist() == [True, True, True, False, True, True, True, True]
    assert ours.convex[8:].all()  # cut points of the tree lie inside straight edges


def test_obstacle_neighbour_order_matches_rvo2():
    # The ORCA lines depend on the order of obstacle neighbours, and ties (two edges sharing the nearest
    # vertex) are frequent, so the tree walk itself is checked against RVO2's neighbour lists.
    from colson.sim.orca import _obstacle_neighbors

    rng = np.random.default_rng(3)
    polys = POLYGON_SETS["mixed"] + random_walls(rng, 6, 4.0)
    ours = build_obstacles(polys)
    m = len(ours.point)
    idx, dist = np.empty(m, np.int64), np.empty(m, np.float32)
    sim = reference_sim(0.25, 10.0, 10, 5.0, 0.6, polys)
    points = free_points(rng, 60, 5.0, polys, 0.35)
    points = np.concatenate([points, f32([[0.0, 0.6], [-1.2, 0.7], [0.2, -1.1], [2.6, 3.05]])])  # near corners
    for k, p in enumerate(f32(points)):
        sim.add_agent(tuple(p), 10.0, 10, 5.0, 0.6, 0.3, 1.0)
    sim.do_step()  # neighbours are computed from the positions before the move
    for k, p in enumerate(f32(points)):
        reach = np.float32(0.6) * np.float32(1.0) + np.float32(0.3)
        count = _obstacle_neighbors(np.float32(p[0]), np.float32(p[1]), reach * reach, ours.point, ours.next,
                                    ours.tree, idx, dist)
        ref = [sim.get_agent_obstacle_neighbor(k, j) for j in range(sim.get_agent_num_obstacle_neighbors(k))]
        assert idx[:count].tolist() == ref


def random_agents(rng, n, extent, polys=()):
    pos = free_points(rng, n, extent, polys, 0.55)
    goal = free_points(rng, n, extent, polys, 0.55)
    radius = rng.uniform(0.2, 0.5, n)
    max_speed = rng.uniform(0.5, 1.5, n)
    return pos, goal, radius, max_speed


@pytest.mark.parametrize("seed", range(6))
def test_sparse_scenes_match_rvo2(seed):
    rng = np.random.default_rng(seed)
    pos, goal, radius, max_speed = random_agents(rng, int(rng.integers(2, 9)), 4.0)
    err_pos, err_vel, _ = run_side_by_side(pos, goal, radius, max_speed)
    assert err_pos <= ATOL and err_vel <= ATOL


def test_dense_scenes_match_rvo2():
    # 20-30 agents in a 3 m square: more than max_neighbors in range, and infeasible programs (LP3).
    seen_all = {"truncated": False, "lp3": False}
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        n = int(rng.integers(20, 31))
        pos = rng.uniform(-1.5, 1.5, (n, 2))
        goal = -pos + rng.uniform(-0.3, 0.3, (n, 2))
        radius = rng.uniform(0.15, 0.3, n)
        max_speed = rng.uniform(0.5, 1.5, n)
        err_pos, err_vel, seen = run_side_by_side(pos, goal, radius, max_speed, maxn=int(rng.integers(5, 11)))
        assert err_pos <= ATOL and err_vel <= ATOL
        for key in seen_all:
            seen_all[key] |= seen[key]
    assert seen_all == {"truncated": True, "lp3": True}


@pytest.mark.parametrize("seed", range(4))
def test_scenes_with_obstacles_match_rvo2(seed):
    rng = np.random.default_rng(200 + seed)
    polys = random_walls(rng, 8, 4.0) + [L_SHAPE - 1.0]
    pos, goal, radius, max_speed = random_agents(rng, 10, 5.0, polys)
    err_pos, err_vel, seen = run_side_by_side(pos, goal, radius, max_speed, polys, tho=float(rng.uniform(1, 5)))
    assert err_pos <= ATOL and err_vel <= ATOL
    assert seen["obstacle_lines"]


def test_dense_crowd_in_corridor_matches_rvo2():
    # Obstacle half-planes stay hard inside LP3.
    polys = [rect(-4, 1, 4, 1.5), rect(-4, -1.5, 4, -1), np.array([[0.0, 0.3], [0.0, -0.3]])]
    left = np.stack(np.meshgrid(np.linspace(-3.5, -1.5, 5), [-0.5, 0.5]), -1).reshape(-1, 2)
    pos = np.concatenate([left, left * [-1, 1] + [0.0, 0.05]])
    goal = pos * [-1, 1]
    n = len(pos)
    err_pos, err_vel, seen = run_side_by_side(pos, goal, np.full(n, 0.2), np.ones(n), polys)
    assert err_pos <= ATOL and err_vel <= ATOL
    assert seen["obstacle_lines"] and seen["lp3"]


@pytest.mark.parametrize("shape", [(3, 3), (5, 2), (10, 1)])
def test_overlapping_lattice_matches_rvo2(shape):
    # Agents on a lattice, closer than their radii: exactly parallel half-planes (the epsilon branches
    # of linearProgram1/3) and the overlap (1/dt) branch. At most 10 agents: RVO2's agent kd-tree is
    # then a single leaf, so equal distances are ranked by index on both sides.
    grid = np.stack(np.meshgrid(np.arange(shape[0]) * 0.5, np.arange(shape[1]) * 0.5), -1).reshape(-1, 2)
    n = len(grid)
    goal = np.tile([[3.0, 1.0]], (n, 1))
    err_pos, err_vel, seen = run_side_by_side(grid, goal, np.full(n, 0.3), np.ones(n), maxn=6)
    assert err_pos <= ATOL and err_vel <= ATOL
    assert seen["lp3"]


def test_agents_touching_walls_match_rvo2():
    # Agents start overlapping edges and vertices (clearance below their radius, centres outside).
    rng = np.random.default_rng(11)
    polys = random_walls(rng, 6, 3.0) + [L_SHAPE, rect(-3, -3, -2, -2.5)]
    pts = []
    while len(pts) < 14:
        p = rng.uniform(-3.5, 3.5, 2)
        if 0.03 < clearance(p, polys) < 0.27 and all(np.linalg.norm(p - q) > 0.6 for q in pts):
            pts.append(p)
    pos = np.array(pts)
    goal = pos + rng.normal(0.0, 2.0, pos.shape)
    err_pos, err_vel, seen = run_side_by_side(pos, goal, np.full(len(pos), 0.3), np.ones(len(pos)), polys)
    assert err_pos <= ATOL and err_vel <= ATOL
    assert seen["obstacle_lines"]


def test_crowdnav_configuration_matches_rvo2():
    # CrowdNav: dt 0.25, neighbor_dist 10, max_neighbors 10, horizons 5 / 5, radius 0.3 + 0.01, max
    # speed 1; every step positions and velocities (float64) are written into RVO2, one doStep, and
    # the new velocities are read back; positions advance in float64.
    dt, nd, maxn, th, tho, radius = 0.25, 10.0, 10, 5.0, 5.0, 0.3 + 0.01
    worst = 0.0
    for seed in range(3):
        rng = np.random.default_rng(1000 + seed)
        angle = rng.uniform(0, 2 * np.pi, 5)
        humans = 4.0 * np.stack([np.cos(angle), np.sin(angle)], 1) + rng.uniform(-0.5, 0.5, (5, 2))
        pos = np.concatenate([humans, [[0.0, -4.0]]])
        goal = np.concatenate([-humans, [[0.0, 4.0]]])
        n = len(pos)
        sim = reference_sim(dt, nd, maxn, th, tho, ())
        for k in range(n):
            sim.add_agent(tuple(pos[k]), nd, maxn, th, tho, radius, 1.0)
        obstacles = build_obstacles(())
        orca = OrcaConstants(neighbor_dist=nd, max_neighbors=maxn, time_horizon=th, time_horizon_obst=tho, dt=dt)
        work = orca_work(0, maxn)
        ref_pos, ref_vel, vel = pos.copy(), np.zeros((n, 2)), np.zeros((n, 2))
        for _ in range(STEPS):
            for k in range(n):
                sim.set_agent_position(k, tuple(ref_pos[k]))
                sim.set_agent_velocity(k, tuple(ref_vel[k]))
                sim.set_agent_pref_velocity(k, tuple(unit_capped(goal[k:k + 1] - ref_pos[k:k + 1])[0]))
            sim.do_step()
            ref_vel = np.array([sim.get_agent_velocity(k).to_tuple() for k in range(n)])
            pref = unit_capped(goal - pos)
            new = np.empty((n, 2))
            for k in range(n):
                new[k] = orca_velocity(k, pos, vel, np.full(n, radius), n, pref[k, 0], pref[k, 1], 1.0,
                                       obstacles, orca, work)
            vel = new
            pos = pos + vel * dt
            ref_pos = ref_pos + ref_vel * dt
            worst = max(worst, float(np.abs(ref_pos - pos).max()), float(np.abs(ref_vel - vel).max()))
    assert worst <= ATOL


def test_no_obstacles_and_no_neighbours():
    empty = build_obstacles(())
    assert empty.point.shape == (0, 2) and empty.tree.shape == (0, 4)
    # A lone agent goes at its preferred velocity, clipped to its maximum speed.
    vel = orca_step_all(np.zeros((1, 2)), np.zeros((1, 2)), np.full(1, 0.3), np.array([[3.0, 4.0]]),
                        np.ones(1), empty, 10.0, 10, 5.0, 5.0, 0.25)
    np.testing.assert_allclose(vel, [[0.6, 0.8]], atol=1e-7)
    vel = orca_step_all(np.zeros((2, 2)), np.zeros((2, 2)), np.full(2, 0.3), np.array([[0.5, 0.0], [0.0, 0.0]]),
                        np.ones(2), empty, 10.0, 0, 5.0, 5.0, 0.25)
    np.testing.assert_array_equal(vel, [[0.5, 0.0], [0.0, 0.0]])  # max_neighbors 0: nobody is avoided


def test_compiled_once():
    # Kept last: every call above, direct or through orca_step_all, must reuse one specialisation (an integer
    # setting is cast by orca_step_all, and njit callers must not pass a literal index: see
    # kernels.orca_robot_actions).
    empty = build_obstacles(())
    orca_step_all(np.zeros((2, 2)), np.zeros((2, 2)), np.full(2, 0.3), np.ones((2, 2)), np.ones(2), empty,
                  10, 10, 5, 5, 1)
    orca = OrcaConstants(neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, time_horizon_obst=5.0, dt=0.25)
    orca_velocity(0, np.zeros((2, 2)), np.zeros((2, 2)), np.full(2, 0.3), 2, 1.0, 0.0, 1.0, empty, orca,
                  orca_work(0, 10))
    assert len(orca_velocity.signatures) == 1, orca_velocity.signatures


def test_orca_constants_cast_integer_settings():
    from colson.sim.orca import orca_constants
    from colson.sim.state import ORCAParams

    c = orca_constants(ORCAParams(neighbor_dist=10, time_horizon=5, time_horizon_obst=5), 1)
    assert c == (10.0, 10, 5.0, 5.0, 1.0)
    assert [type(v) for v in c] == [float, int, float, float, float]
