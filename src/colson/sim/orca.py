"""ORCA collision avoidance that reproduces the RVO2 library in float32, static obstacles included.

References: J. van den Berg, S. J. Guy, M. Lin, D. Manocha, "Reciprocal n-body collision avoidance",
Robotics Research (ISRR 2009), Springer 2011 (ORCA half-planes, linear programs 1-3). The RVO2 Library
2.0.3 (Agent.cc, KdTree.cc, RVOSimulator.cc, Vector2.cc) was read to pin down the details that decide
the exact numbers: operation order, epsilon tests, tie breaking, obstacle-tree splitting.

CrowdNav's pedestrians are RVO2 agents, so matching its episodes needs RVO2's float32 results, not just
ORCA. Hence:
- Every intermediate is float32. Numba turns float32 op python-float into float64, so all constants are
  np.float32 globals. A vector divided by a scalar is a multiplication by the reciprocal, as in RVO2.
- Agent neighbours use RVO2's insertion rule (the nearest max_neighbors with squared distance below
  neighbor_dist^2, a full list shrinking the range, ties keep the earlier candidate). Candidates are
  visited in index order, which is RVO2's order for up to 10 agents (one kd-tree leaf); with more agents
  the two can differ only when two squared distances are exactly equal.
- Obstacle neighbours come from the same obstacle kd-tree RVO2 builds, walked in the same order, because
  ties are common there (two edges of a corner share the nearest point) and the order of the resulting
  half-planes changes the solution.

`build_obstacles` runs once per wall layout (plain Python); `orca_velocity` is the njit kernel that the
simulator calls per agent; `orca_step_all` applies it to every agent of one scene. Its inputs travel as three
named groups, each defined once here: `ObstacleArrays` (the walls), `OrcaConstants` (the settings, from
`orca_constants`) and `OrcaWork` (scratch buffers, from `orca_work`).
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numba
import numpy as np

from colson.sim.state import ORCAParams

_F32 = np.float32
_ZERO = np.float32(0.0)
_HALF = np.float32(0.5)
_ONE = np.float32(1.0)
_EPS = np.float32(1e-5)  # RVO_EPSILON
_INF = np.float32(np.inf)


class ObstacleArrays(NamedTuple):
    """RVO2's obstacle vertices after `processObstacles`, as plain arrays (M vertices, M tree nodes).

    Vertex k starts the edge k -> next[k]. The kd-tree may cut edges, which adds vertices at the end, so M
    can exceed the number of polygon vertices. Tree row t is (vertex, left child, right child, parent),
    -1 for none, root at row 0.
    """

    point: np.ndarray
    """(M, 2) float32 vertex positions."""
    direction: np.ndarray
    """(M, 2) float32 unit direction of the edge leaving the vertex."""
    next: np.ndarray
    """(M,) int64 index of the next vertex (counter-clockwise)."""
    prev: np.ndarray
    """(M,) int64 index of the previous vertex."""
    convex: np.ndarray
    """(M,) bool whether the vertex is convex (always true for a two-vertex wall and for cut points)."""
    tree: np.ndarray
    """(M, 4) int64 obstacle kd-tree nodes: vertex, left, right, parent."""


class OrcaConstants(NamedTuple):
    """RVO2's simulator settings as `orca_velocity` reads them (CrowdNav passes the same to every agent)."""

    neighbor_dist: float
    """Agents at this distance (m) or more are ignored."""
    max_neighbors: int
    """At most this many nearest agents are considered."""
    time_horizon: float
    """Horizon (s) against agents."""
    time_horizon_obst: float
    """Horizon (s) against obstacles."""
    dt: float
    """Simulation time step (s), used when agents already overlap."""


def orca_constants(params: ORCAParams, dt: float) -> OrcaConstants:
    """The settings of `params` with the time step, cast to float and int so that every caller (YAML may give
    integers) reaches the one compiled specialisation."""
    return OrcaConstants(neighbor_dist=float(params.neighbor_dist), max_neighbors=int(params.max_neighbors),
                         time_horizon=float(params.time_horizon), time_horizon_obst=float(params.time_horizon_obst),
                         dt=float(dt))


class OrcaWork(NamedTuple):
    """Scratch buffers of `orca_velocity`, reusable across calls (not across threads); see `orca_work`."""

    lines: np.ndarray
    """(2 (M + K), 4) float32 half-planes, the second half for linear program 3 (K = max_neighbors)."""
    idx: np.ndarray
    """(M + K,) int64 neighbour indices: obstacle vertices first, then agents."""
    dist: np.ndarray
    """(M + K,) float32 their squared distances."""


def _normalize32(x, y):
    inv = _ONE / np.sqrt(x * x + y * y)
    return x * inv, y * inv


def _left_of32(a, b, c):
    # det(a - c, b - a): positive when c lies left of the directed line a -> b.
    return (a[0] - c[0]) * (b[1] - a[1]) - (a[1] - c[1]) * (b[0] - a[0])


def build_obstacles(polygons: Sequence[np.ndarray]) -> ObstacleArrays:
    """Build RVO2's obstacle vertex list and kd-tree from counter-clockwise polygons.

    Reproduces `addObstacle` for each polygon in order, then `processObstacles`, whose tree construction
    cuts every edge that straddles a chosen split line. The cut points are new vertices, and the agents'
    half-planes depend on them, so they are part of the result.

    Args:
        polygons: (K, 2) vertex arrays, counter-clockwise, K >= 2 (K = 2 is a thin segment wall), e.g.
            `Walls.polygons`.

    Returns:
        ObstacleArrays with M vertices (M = 0 without polygons).
    """
    point: list[tuple] = []
    direction: list[tuple] = []
    nxt: list[int] = []
    prev: list[int] = []
    convex: list[bool] = []
    for poly in polygons:
        v = np.asarray(poly, dtype=np.float64).astype(np.float32)
        k = len(v)
        if v.ndim != 2 or v.shape[1] != 2 or k < 2:
            raise ValueError(f"each obstacle polygon must be a (K>=2, 2) array; got shape {v.shape}")
        base = len(point)
        for a in range(k):
            b, z = (a + 1) % k, (a - 1) % k
            point.append((v[a, 0], v[a, 1]))
            direction.append(_normalize32(v[b, 0] - v[a, 0], v[b, 1] - v[a, 1]))
            nxt.append(base + b)
            prev.append(base + z)
            convex.append(True if k == 2 else bool(_left_of32(v[z], v[a], v[b]) >= _ZERO))

    tree: list[list[int]] = []

    def side(i_obs: int, j_obs: int):
        # Which side of edge i's line edge j lies on: 1 left, -1 right, 0 straddling (RVO_EPSILON slack),
        # plus the signed test of j's first vertex, which decides where the cut halves go.
        p1, p2 = point[i_obs], point[nxt[i_obs]]
        s1, s2 = _left_of32(p1, p2, point[j_obs]), _left_of32(p1, p2, point[nxt[j_obs]])
        if s1 >= -_EPS and s2 >= -_EPS:
            return 1, s1
        if s1 <= _EPS and s2 <= _EPS:
            return -1, s1
        return 0, s1

    def build(items: list[int], parent: int) -> int:
        # One node per edge; the split edge minimises (larger side, smaller side), first one on ties.
        if not items:
            return -1
        node = len(tree)
        tree.append([-1, -1, -1, parent])
        best, best_key = 0, (len(items), len(items))
        for i, oi in enumerate(items):
            n_left = n_right = 0
            for j, oj in enumerate(items):
                if i == j:
                    continue
                where, _ = side(oi, oj)
                n_left += where >= 0
                n_right += where <= 0
                if (max(n_left, n_right), min(n_left, n_right)) >= best_key:
                    break  # cannot win any more
            key = (max(n_left, n_right), min(n_left, n_right))
            if key < best_key:
                best, best_key = i, key

        oi = items[best]
        p1, p2 = point[oi], point[nxt[oi]]
        left: list[int] = []
        right: list[int] = []
        for j, oj in enumerate(items):
            if j == best:
                continue
            where, s1 = side(oi, oj)
            if where == 1:
                left.append(oj)
            elif where == -1:
                right.append(oj)
            else:
                # Cut edge oj -> oj2 where it crosses the line p1 -> p2; the new vertex takes the second
                # half and keeps the edge's direction.
                oj2 = nxt[oj]
                q1, q2 = point[oj], point[oj2]
                ex, ey = p2[0] - p1[0], p2[1] - p1[1]
                t = ((ex * (q1[1] - p1[1]) - ey * (q1[0] - p1[0]))
                     / (ex * (q1[1] - q2[1]) - ey * (q1[0] - q2[0])))
                new = len(point)
                point.append((q1[0] + t * (q2[0] - q1[0]), q1[1] + t * (q2[1] - q1[1])))
                direction.append(direction[oj])
                nxt.append(oj2)
                prev.append(oj)
                convex.append(True)
                nxt[oj] = new
                prev[oj2] = new
                if s1 > _ZERO:
                    left.append(oj)
                    right.append(new)
                else:
                    right.append(oj)
                    left.append(new)
        tree[node][0] = oi
        tree[node][1] = build(left, node)
        tree[node][2] = build(right, node)
        return node

    build(list(range(len(point))), -1)
    m = len(point)
    return ObstacleArrays(
        point=np.asarray(point, dtype=np.float32).reshape(m, 2),
        direction=np.asarray(direction, dtype=np.float32).reshape(m, 2),
        next=np.asarray(nxt, dtype=np.int64).reshape(m),
        prev=np.asarray(prev, dtype=np.int64).reshape(m),
        convex=np.asarray(convex, dtype=np.bool_).reshape(m),
        tree=np.asarray(tree, dtype=np.int64).reshape(m, 4),
    )


def orca_work(num_obstacles: int, max_neighbors: int) -> OrcaWork:
    """Scratch buffers for `orca_velocity`, reusable across calls (not across threads).

    Args:
        num_obstacles: M, the number of obstacle vertices (`len(ObstacleArrays.point)`).
        max_neighbors: K, the ORCA max_neighbors setting.

    Returns:
        OrcaWork with lines (2 (M + K), 4) float32, idx (M + K,) int64, dist (M + K,) float32.
    """
    size = int(num_obstacles) + max(int(max_neighbors), 0)
    return OrcaWork(lines=np.empty((2 * size, 4), np.float32), idx=np.empty(size, np.int64),
                    dist=np.empty(size, np.float32))


# The helpers below are inlined into orca_velocity (inline="always"): passing arrays to a compiled call
# makes numba emit atomic reference-count updates that cost about half of a 6-agent call.
#
# Linear programs. Half-plane k has point lines[k, 0:2] and direction lines[k, 2:4]; its feasible side
# is on the left of the direction.


@numba.njit(cache=True, error_model="numpy", inline="always")
def _lp1(lines, base, line_no, radius, opt_x, opt_y, direction_opt, res_x, res_y):
    # Best point on line `line_no` inside the speed circle and left of the lines before it.
    k = base + line_no
    px, py, dx, dy = lines[k, 0], lines[k, 1], lines[k, 2], lines[k, 3]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < _ZERO:
        return False, res_x, res_y
    sq = np.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for j in range(base, k):
        qx, qy, ex, ey = lines[j, 0], lines[j, 1], lines[j, 2], lines[j, 3]
        den = dx * ey - dy * ex
        num = ex * (py - qy) - ey * (px - qx)
        if abs(den) <= _EPS:
            # (Almost) parallel: either line j removes all of line k or none of it.
            if num < _ZERO:
                return False, res_x, res_y
            continue
        t = num / den
        if den >= _ZERO:
            if t < t_right:
                t_right = t
        else:
            if t_left < t:
                t_left = t
        if t_left > t_right:
            return False, res_x, res_y
    if direction_opt:
        if opt_x * dx + opt_y * dy > _ZERO:
            return True, px + t_right * dx, py + t_right * dy
        return True, px + t_left * dx, py + t_left * dy
    t = dx * (opt_x - px) + dy * (opt_y - py)
    if t < t_left:
        t = t_left
    elif t > t_right:
        t = t_right
    return True, px + t * dx, py + t * dy


@numba.njit(cache=True, error_model="numpy", inline="always")
def _lp2(lines, base, count, radius, opt_x, opt_y, direction_opt):
    # Incremental 2-D LP; returns (index of the first infeasible line or count, result).
    if direction_opt:
        res_x, res_y = opt_x * radius, opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        inv = _ONE / np.sqrt(opt_x * opt_x + opt_y * opt_y)
        res_x, res_y = opt_x * inv * radius, opt_y * inv * radius
    else:
        res_x, res_y = opt_x, opt_y
    for i in range(count):
        k = base + i
        if lines[k, 2] * (lines[k, 1] - res_y) - lines[k, 3] * (lines[k, 0] - res_x) > _ZERO:
            ok, new_x, new_y = _lp1(lines, base, i, radius, opt_x, opt_y, direction_opt, res_x, res_y)
            if not ok:
                return i, res_x, res_y
            res_x, res_y = new_x, new_y
    return count, res_x, res_y


@numba.njit(cache=True, error_model="numpy", inline="always")
def _lp3(lines, count, num_obst, begin, radius, res_x, res_y):
    # Infeasible program: minimise the largest violation of the agent lines, obstacle lines kept hard.
    # The projected lines live in the second half of the buffer, which holds 2 * capacity rows.
    proj = lines.shape[0] // 2
    distance = _ZERO
    for i in range(begin, count):
        px, py, dx, dy = lines[i, 0], lines[i, 1], lines[i, 2], lines[i, 3]
        if dx * (py - res_y) - dy * (px - res_x) > distance:
            for j in range(num_obst):
                for c in range(4):
                    lines[proj + j, c] = lines[j, c]
            m = num_obst
            for j in range(num_obst, i):
                qx, qy, ex, ey = lines[j, 0], lines[j, 1], lines[j, 2], lines[j, 3]
                det_ij = dx * ey - dy * ex
                if abs(det_ij) <= _EPS:
                    if dx * ex + dy * ey > _ZERO:
                        continue  # same direction: line j adds nothing
                    lx, ly = _HALF * (px + qx), _HALF * (py + qy)
                else:
                    s = (ex * (py - qy) - ey * (px - qx)) / det_ij
                    lx, ly = px + s * dx, py + s * dy
                ux, uy = ex - dx, ey - dy
                inv = _ONE / np.sqrt(ux * ux + uy * uy)
                lines[proj + m, 0] = lx
                lines[proj + m, 1] = ly
                lines[proj + m, 2] = ux * inv
                lines[proj + m, 3] = uy * inv
                m += 1
            fail, new_x, new_y = _lp2(lines, proj, m, radius, -dy, dx, True)
            if fail >= m:
                # On failure (float round-off only) the previous result is kept.
                res_x, res_y = new_x, new_y
            distance = dx * (py - res_y) - dy * (px - res_x)
    return res_x, res_y


@numba.njit(cache=True, error_model="numpy", inline="always")
def _insert_sorted(idx, dist, base, count, cap, cand, d):
    # Sorted insert into idx/dist[base : base + count], keeping at most cap entries; returns the count.
    if count < cap:
        count += 1
    k = count - 1
    while k != 0 and d < dist[base + k - 1]:
        idx[base + k] = idx[base + k - 1]
        dist[base + k] = dist[base + k - 1]
        k -= 1
    idx[base + k] = cand
    dist[base + k] = d
    return count


@numba.njit(cache=True, error_model="numpy", inline="always")
def _obstacle_neighbors(px, py, range_sq, obst_point, obst_next, obst_tree, idx, dist):
    # RVO2's recursive obstacle-tree query, walked without a stack through parent links: a node first
    # visits the child on the agent's side, then (when the agent is within range of its line) tests its
    # own edge and visits the other child.
    count = 0
    node = 0 if obst_tree.shape[0] > 0 else -1
    came_from = -2  # -2: entered from the parent
    while node != -1:
        o1 = obst_tree[node, 0]
        o2 = obst_next[o1]
        ax, ay = obst_point[o1, 0], obst_point[o1, 1]
        ex, ey = obst_point[o2, 0] - ax, obst_point[o2, 1] - ay
        side = (ax - px) * ey - (ay - py) * ex
        if side >= _ZERO:
            near, far = obst_tree[node, 1], obst_tree[node, 2]
        else:
            near, far = obst_tree[node, 2], obst_tree[node, 1]
        if came_from == -2 and near != -1:
            node = near
            continue
        if came_from == -2 or came_from == near:
            if side * side / (ex * ex + ey * ey) < range_sq:
                if side < _ZERO:
                    # Agent on the edge's right (outer) side: candidate, by distance to the segment.
                    r = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
                    if r < _ZERO:
                        wx, wy = px - ax, py - ay
                    elif r > _ONE:
                        wx, wy = px - obst_point[o2, 0], py - obst_point[o2, 1]
                    else:
                        wx, wy = px - (ax + r * ex), py - (ay + r * ey)
                    d = wx * wx + wy * wy
                    if d < range_sq:
                        count = _insert_sorted(idx, dist, 0, count, obst_tree.shape[0], o1, d)
                if far != -1:
                    node = far
                    came_from = -2
                    continue
        came_from = node
        node = obst_tree[node, 3]
    return count


@numba.njit(cache=True, error_model="numpy", inline="always")
def _agent_neighbors(i, pos, n, px, py, range_sq, max_neighbors, idx, dist, base):
    count = 0
    if max_neighbors <= 0:
        return count
    for j in range(n):
        if j == i:
            continue
        rx, ry = px - _F32(pos[j, 0]), py - _F32(pos[j, 1])
        d = rx * rx + ry * ry
        if d < range_sq:
            count = _insert_sorted(idx, dist, base, count, max_neighbors, j, d)
            if count == max_neighbors:
                range_sq = dist[base + count - 1]
    return count


@numba.njit(cache=True, error_model="numpy", inline="always")
def _obstacle_lines(px, py, vx, vy, r, inv_th, obst_point, obst_dir, obst_next, obst_prev, obst_convex,
                    idx, count, lines):
    # One half-plane per obstacle edge in view (nearest first) unless earlier ones already cover it.
    num = 0
    r_sq = r * r
    r_inv = r * inv_th
    for q in range(count):
        o1 = idx[q]
        o2 = obst_next[o1]
        r1x, r1y = obst_point[o1, 0] - px, obst_point[o1, 1] - py
        r2x, r2y = obst_point[o2, 0] - px, obst_point[o2, 1] - py

        covered = False
        for j in range(num):
            lpx, lpy, ldx, ldy = lines[j, 0], lines[j, 1], lines[j, 2], lines[j, 3]
            c1 = (inv_th * r1x - lpx) * ldy - (inv_th * r1y - lpy) * ldx - inv_th * r
            c2 = (inv_th * r2x - lpx) * ldy - (inv_th * r2y - lpy) * ldx - inv_th * r
            if c1 >= -_EPS and c2 >= -_EPS:
                covered = True
                break
        if covered:
            continue

        dist1 = r1x * r1x + r1y * r1y
        dist2 = r2x * r2x + r2y * r2y
        ox, oy = obst_point[o2, 0] - obst_point[o1, 0], obst_point[o2, 1] - obst_point[o1, 1]
        s = (-r1x * ox + -r1y * oy) / (ox * ox + oy * oy)
        wx, wy = -r1x - s * ox, -r1y - s * oy
        dist_line = wx * wx + wy * wy

        # Already overlapping a vertex or the edge: push straight out (point at the origin).
        if s < _ZERO and dist1 <= r_sq:
            if obst_convex[o1]:
                inv = _ONE / np.sqrt(r1y * r1y + r1x * r1x)
                lines[num, 0], lines[num, 1] = _ZERO, _ZERO
                lines[num, 2], lines[num, 3] = -r1y * inv, r1x * inv
                num += 1
            continue
        if s > _ONE and dist2 <= r_sq:
            # The next edge handles a vertex it shares unless the agent is on this edge's side of it.
            if obst_convex[o2] and r2x * obst_dir[o2, 1] - r2y * obst_dir[o2, 0] >= _ZERO:
                inv = _ONE / np.sqrt(r2y * r2y + r2x * r2x)
                lines[num, 0], lines[num, 1] = _ZERO, _ZERO
                lines[num, 2], lines[num, 3] = -r2y * inv, r2x * inv
                num += 1
            continue
        if s >= _ZERO and s <= _ONE and dist_line <= r_sq:
            lines[num, 0], lines[num, 1] = _ZERO, _ZERO
            lines[num, 2], lines[num, 3] = -obst_dir[o1, 0], -obst_dir[o1, 1]
            num += 1
            continue

        # No overlap: legs of the truncated velocity obstacle. Seen obliquely, one vertex gives both.
        if s < _ZERO and dist_line <= r_sq:
            if not obst_convex[o1]:
                continue
            o2 = o1
            leg = np.sqrt(dist1 - r_sq)
            inv = _ONE / dist1
            llx, lly = (r1x * leg - r1y * r) * inv, (r1x * r + r1y * leg) * inv
            rlx, rly = (r1x * leg + r1y * r) * inv, (-r1x * r + r1y * leg) * inv
        elif s > _ONE and dist_line <= r_sq:
            if not obst_convex[o2]:
                continue
            o1 = o2
            leg = np.sqrt(dist2 - r_sq)
            inv = _ONE / dist2
            llx, lly = (r2x * leg - r2y * r) * inv, (r2x * r + r2y * leg) * inv
            rlx, rly = (r2x * leg + r2y * r) * inv, (-r2x * r + r2y * leg) * inv
        else:
            if obst_convex[o1]:
                leg = np.sqrt(dist1 - r_sq)
                inv = _ONE / dist1
                llx, lly = (r1x * leg - r1y * r) * inv, (r1x * r + r1y * leg) * inv
            else:
                # Non-convex left vertex: the left leg continues the cut-off line.
                llx, lly = -obst_dir[o1, 0], -obst_dir[o1, 1]
            if obst_convex[o2]:
                leg = np.sqrt(dist2 - r_sq)
                inv = _ONE / dist2
                rlx, rly = (r2x * leg + r2y * r) * inv, (-r2x * r + r2y * leg) * inv
            else:
                rlx, rly = obst_dir[o1, 0], obst_dir[o1, 1]

        # A leg pointing into the neighbouring edge is replaced by that edge ("foreign" leg): the
        # neighbouring edge's own half-plane is responsible there.
        left_foreign = False
        right_foreign = False
        o0 = obst_prev[o1]
        if obst_convex[o1] and llx * -obst_dir[o0, 1] - lly * -obst_dir[o0, 0] >= _ZERO:
            llx, lly = -obst_dir[o0, 0], -obst_dir[o0, 1]
            left_foreign = True
        if obst_convex[o2] and rlx * obst_dir[o2, 1] - rly * obst_dir[o2, 0] <= _ZERO:
            rlx, rly = obst_dir[o2, 0], obst_dir[o2, 1]
            right_foreign = True

        lcx, lcy = inv_th * (obst_point[o1, 0] - px), inv_th * (obst_point[o1, 1] - py)
        rcx, rcy = inv_th * (obst_point[o2, 0] - px), inv_th * (obst_point[o2, 1] - py)
        cx, cy = rcx - lcx, rcy - lcy
        same = o1 == o2
        t = _HALF if same else ((vx - lcx) * cx + (vy - lcy) * cy) / (cx * cx + cy * cy)
        t_left = (vx - lcx) * llx + (vy - lcy) * lly
        t_right = (vx - rcx) * rlx + (vy - rcy) * rly

        if (t < _ZERO and t_left < _ZERO) or (same and t_left < _ZERO and t_right < _ZERO):
            wx, wy = vx - lcx, vy - lcy
            inv = _ONE / np.sqrt(wx * wx + wy * wy)
            ux, uy = wx * inv, wy * inv
            lines[num, 0], lines[num, 1] = lcx + r_inv * ux, lcy + r_inv * uy
            lines[num, 2], lines[num, 3] = uy, -ux
            num += 1
            continue
        if t > _ONE and t_right < _ZERO:
            wx, wy = vx - rcx, vy - rcy
            inv = _ONE / np.sqrt(wx * wx + wy * wy)
            ux, uy = wx * inv, wy * inv
            lines[num, 0], lines[num, 1] = rcx + r_inv * ux, rcy + r_inv * uy
            lines[num, 2], lines[num, 3] = uy, -ux
            num += 1
            continue

        # Project on whichever of cut-off line, left leg and right leg is closest to the velocity.
        if t < _ZERO or t > _ONE or same:
            d_cut = _INF
        else:
            wx, wy = vx - (lcx + t * cx), vy - (lcy + t * cy)
            d_cut = wx * wx + wy * wy
        if t_left < _ZERO:
            d_left = _INF
        else:
            wx, wy = vx - (lcx + t_left * llx), vy - (lcy + t_left * lly)
            d_left = wx * wx + wy * wy
        if t_right < _ZERO:
            d_right = _INF
        else:
            wx, wy = vx - (rcx + t_right * rlx), vy - (rcy + t_right * rly)
            d_right = wx * wx + wy * wy

        if d_cut <= d_left and d_cut <= d_right:
            dx, dy = -obst_dir[o1, 0], -obst_dir[o1, 1]
            bx, by = lcx, lcy
        elif d_left <= d_right:
            if left_foreign:
                continue
            dx, dy = llx, lly
            bx, by = lcx, lcy
        else:
            if right_foreign:
                continue
            dx, dy = -rlx, -rly
            bx, by = rcx, rcy
        lines[num, 0], lines[num, 1] = bx + r_inv * -dy, by + r_inv * dx
        lines[num, 2], lines[num, 3] = dx, dy
        num += 1
    return num


@numba.njit(cache=True, error_model="numpy", inline="always")
def _agent_lines(px, py, vx, vy, r, inv_th, inv_dt, pos, vel, radius, idx, base, count, lines, start):
    # Reciprocal half-planes: each agent takes half of the velocity change u that avoids the other.
    for q in range(count):
        j = idx[base + q]
        rpx, rpy = _F32(pos[j, 0]) - px, _F32(pos[j, 1]) - py
        rvx, rvy = vx - _F32(vel[j, 0]), vy - _F32(vel[j, 1])
        dist_sq = rpx * rpx + rpy * rpy
        comb = r + _F32(radius[j])
        comb_sq = comb * comb
        if dist_sq > comb_sq:
            wx, wy = rvx - inv_th * rpx, rvy - inv_th * rpy
            w_sq = wx * wx + wy * wy
            dot = wx * rpx + wy * rpy
            if dot < _ZERO and dot * dot > comb_sq * w_sq:
                # Closest boundary point is on the cut-off circle.
                w_len = np.sqrt(w_sq)
                inv = _ONE / w_len
                ux, uy = wx * inv, wy * inv
                dx, dy = uy, -ux
                c = comb * inv_th - w_len
                ux, uy = c * ux, c * uy
            else:
                leg = np.sqrt(dist_sq - comb_sq)
                inv = _ONE / dist_sq
                if rpx * wy - rpy * wx > _ZERO:
                    dx, dy = (rpx * leg - rpy * comb) * inv, (rpx * comb + rpy * leg) * inv
                else:
                    dx, dy = -(rpx * leg + rpy * comb) * inv, -(-rpx * comb + rpy * leg) * inv
                dot = rvx * dx + rvy * dy
                ux, uy = dot * dx - rvx, dot * dy - rvy
        else:
            # Already overlapping: resolve within one time step.
            wx, wy = rvx - inv_dt * rpx, rvy - inv_dt * rpy
            w_len = np.sqrt(wx * wx + wy * wy)
            inv = _ONE / w_len
            ux, uy = wx * inv, wy * inv
            dx, dy = uy, -ux
            c = comb * inv_dt - w_len
            ux, uy = c * ux, c * uy
        k = start + q
        lines[k, 0], lines[k, 1] = vx + _HALF * ux, vy + _HALF * uy
        lines[k, 2], lines[k, 3] = dx, dy
    return start + count


@numba.njit(cache=True, error_model="numpy")
def orca_velocity(i, pos, vel, radius, n, pref_vel_x, pref_vel_y, max_speed, obstacles, orca, work):
    """New velocity of agent i, as one RVO2 `computeNeighbors` + `computeNewVelocity`.

    Only the other agents' positions, velocities and radii matter (not their goals or speeds), which is
    why CrowdNav's one-simulator-per-pedestrian ORCA equals one shared simulator. Values are rounded to
    float32 on entry, as RVO2 stores them.

    Args:
        i: index of the agent (0 <= i < n).
        pos: (M, 2) float64 positions; rows 0..n-1 take part.
        vel: (M, 2) float64 current velocities.
        radius: (M,) float64 radii, already including any margin (CrowdNav: +0.01).
        n: number of participating agents.
        pref_vel_x: preferred velocity of agent i, x (m/s).
        pref_vel_y: preferred velocity of agent i, y.
        max_speed: agent i's maximum speed (m/s).
        obstacles: `ObstacleArrays` (M_o vertices), from `build_obstacles`.
        orca: `OrcaConstants`, from `orca_constants`.
        work: `OrcaWork` for M_o vertices and orca.max_neighbors, from `orca_work`.

    Returns:
        (vx, vy) as floats, exactly the float32 velocity RVO2 computes.
    """
    obst_point, obst_dir, obst_next = obstacles.point, obstacles.direction, obstacles.next
    work_lines, work_idx, work_dist = work.lines, work.idx, work.dist
    px, py = _F32(pos[i, 0]), _F32(pos[i, 1])
    vx, vy = _F32(vel[i, 0]), _F32(vel[i, 1])
    r = _F32(radius[i])
    speed = _F32(max_speed)
    th_obst = _F32(orca.time_horizon_obst)
    n_obst = obst_point.shape[0]

    # Obstacle candidates in work_idx[:n_obst], agent neighbours in work_idx[n_obst:].
    reach = th_obst * speed + r
    nd = _F32(orca.neighbor_dist)
    num_on = _obstacle_neighbors(px, py, reach * reach, obst_point, obst_next, obstacles.tree, work_idx, work_dist)
    num_an = _agent_neighbors(i, pos, n, px, py, nd * nd, orca.max_neighbors, work_idx, work_dist, n_obst)
    num_obst = _obstacle_lines(px, py, vx, vy, r, _ONE / th_obst, obst_point, obst_dir, obst_next, obstacles.prev,
                               obstacles.convex, work_idx, num_on, work_lines)
    count = _agent_lines(px, py, vx, vy, r, _ONE / _F32(orca.time_horizon), _ONE / _F32(orca.dt), pos, vel, radius,
                         work_idx, n_obst, num_an, work_lines, num_obst)
    fail, res_x, res_y = _lp2(work_lines, 0, count, speed, _F32(pref_vel_x), _F32(pref_vel_y), False)
    # Infeasible (fail < count): minimise the largest violation instead; a no-op when fail == count.
    res_x, res_y = _lp3(work_lines, count, num_obst, fail, speed, res_x, res_y)
    return np.float64(res_x), np.float64(res_y)


@numba.njit(cache=True, error_model="numpy")
def _step_all(pos, vel, radius, pref_vel, max_speed, obstacles, orca, out):
    size = obstacles.point.shape[0] + orca.max_neighbors
    work = OrcaWork(np.empty((2 * size, 4), np.float32), np.empty(size, np.int64), np.empty(size, np.float32))
    n = pos.shape[0]
    for i in range(n):
        out[i, 0], out[i, 1] = orca_velocity(i, pos, vel, radius, n, pref_vel[i, 0], pref_vel[i, 1], max_speed[i],
                                             obstacles, orca, work)
    return out


def orca_step_all(pos: np.ndarray, vel: np.ndarray, radius: np.ndarray, pref_vel: np.ndarray,
                  max_speed: np.ndarray, obstacles: ObstacleArrays, neighbor_dist: float, max_neighbors: int,
                  time_horizon: float, time_horizon_obst: float, dt: float) -> np.ndarray:
    """Every agent's new velocity from the same state, the first half of RVO2's `doStep`.

    The caller advances positions afterwards (RVO2: pos += new_vel * dt, in float32).

    Args:
        pos: (M, 2) positions.
        vel: (M, 2) current velocities.
        radius: (M,) radii, margins included.
        pref_vel: (M, 2) preferred velocities.
        max_speed: (M,) maximum speeds.
        obstacles: output of `build_obstacles`.
        neighbor_dist: see `OrcaConstants`.
        max_neighbors: see `OrcaConstants`.
        time_horizon: see `OrcaConstants`.
        time_horizon_obst: see `OrcaConstants`.
        dt: time step (s).

    Returns:
        (M, 2) float64 new velocities (float32 values).
    """
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    out = np.empty_like(pos)
    orca = OrcaConstants(neighbor_dist=float(neighbor_dist), max_neighbors=int(max_neighbors),
                         time_horizon=float(time_horizon), time_horizon_obst=float(time_horizon_obst), dt=float(dt))
    return _step_all(pos, np.ascontiguousarray(vel, dtype=np.float64),
                     np.ascontiguousarray(radius, dtype=np.float64),
                     np.ascontiguousarray(pref_vel, dtype=np.float64),
                     np.ascontiguousarray(max_speed, dtype=np.float64), obstacles, orca, out)
