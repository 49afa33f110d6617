"""Social-navigation metrics beyond the paper's four columns, computed from one EpisodeRecord.

The per-episode functions take an :class:`~colson.eval.records.EpisodeRecord` and return a float;
:func:`episode_social_metrics` collects them into one dict, :func:`aggregate_social` averages them over a
test set and :func:`aggregate_seeds` turns per-seed results into the paper's mean ± std. The conventions
(which states are sampled, thresholds, what enters each mean) are the ones of ``docs/METRICS.md``, which also
says where the field's projects disagree.

State indexing follows the record: ``robot_pos[t]`` and ``human_pos[t]`` for t = 0..T are the states before
the first and after each of the T steps, ``robot_vel[t]`` (t = 0..T-1) is the velocity executed during step
t, and ``human_vel[t]`` is the pedestrians' velocity in state t.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from colson.eval.records import EpisodeRecord
from colson.sim.state import CollisionKind, Outcome

PERSONAL_SPACE = 0.5
"""Intrusion threshold (m) on the surface-to-surface distance, Francis et al. 2023."""


def _surface_distances(record: EpisodeRecord) -> np.ndarray:
    """(T+1, N) robot-pedestrian surface-to-surface distances (m) in every sampled state."""
    centre = np.linalg.norm(record.human_pos - record.robot_pos[:, None, :], axis=-1)  # (T+1, N)
    return centre - (record.robot_radius + record.human_radius)


def path_length(record: EpisodeRecord) -> float:
    """Distance the robot travelled (m): the sum of its T step displacements."""
    steps = np.diff(record.robot_pos, axis=0)  # (T, 2)
    return float(np.linalg.norm(steps, axis=1).sum())


def shortest_path_length(record: EpisodeRecord) -> float:
    """Length (m) of the shortest successful path, ignoring obstacles.

    The simulator declares success once the robot's centre is within ``robot_radius`` of the goal, so the
    straight line only has to reach that disc: ``max(|goal - start| - robot_radius, 0)``. Using the full
    start-goal distance instead would let a perfect run score SPL < 1.
    """
    gap = float(np.linalg.norm(record.goal - record.robot_pos[0]))
    return max(gap - record.robot_radius, 0.0)


def spl(record: EpisodeRecord) -> float:
    """Success weighted by path length, success * shortest / max(actual, shortest) (Anderson et al. 2018).

    Returns:
        A value in [0, 1]; 0 for any episode that did not succeed.
    """
    if record.outcome != Outcome.SUCCESS:
        return 0.0
    shortest = shortest_path_length(record)
    longest = max(path_length(record), shortest)
    # A start already inside the success disc has nothing to be inefficient about.
    return 1.0 if longest == 0.0 else shortest / longest


def jerk(record: EpisodeRecord) -> float:
    """Mean magnitude of the robot's jerk (m/s^3) over the episode.

    Jerk is the second finite difference of the executed velocities divided by dt^2, which equals the third
    difference of positions divided by dt^3 (positions are integrated from these velocities) but uses the
    velocities the controller actually commanded. The rest state before the first step is not prepended, so a
    start from standstill is not counted as a jolt.

    Returns:
        The mean over the T-2 interior steps; NaN when the episode has fewer than 3 steps.
    """
    vel = record.robot_vel
    if len(vel) < 3:
        return math.nan
    j = (vel[2:] - 2.0 * vel[1:-1] + vel[:-2]) / record.dt**2  # (T-2, 2)
    return float(np.linalg.norm(j, axis=1).mean())


def min_distance(record: EpisodeRecord) -> float:
    """Smallest robot-pedestrian surface-to-surface distance (m) over the sampled states t = 0..T.

    Unlike ``record.dmin`` (CrowdNav's swept test along each step, used for danger frequency and minimum
    separation) this samples the states only, as Francis et al. and SocNavBench do. It is negative when a
    state shows an overlap and +inf when there are no pedestrians.
    """
    return float(_surface_distances(record).min(initial=np.inf))


def personal_space_intrusion(record: EpisodeRecord, threshold: float = PERSONAL_SPACE) -> float:
    """Fraction of steps whose closest pedestrian is nearer than ``threshold`` (m), surface to surface.

    The states after each step (t = 1..T) are tested, so the denominator is the number of steps T; the
    start state is left out because the robot does not choose it. 0.5 m is Francis et al.'s threshold
    (SocNavGym uses 0.45 m, CrowdNav's discomfort distance is 0.2 m).

    Returns:
        A fraction in [0, 1]; NaN for an episode without steps.
    """
    if record.steps == 0:
        return math.nan
    closest = _surface_distances(record)[1:].min(axis=1, initial=np.inf)  # (T,)
    return float(np.mean(closest < threshold))


def time_to_collision(record: EpisodeRecord) -> float:
    """Minimum linear-extrapolation time to collision (s) over the episode.

    In each state t = 1..T, every agent is assumed to keep the velocity it last moved with (the robot's
    ``robot_vel[t-1]``, the pedestrian's ``human_vel[t]``), which is what a tracker on the robot would report.
    The time to collision with pedestrian i is the smallest tau >= 0 with
    ``|p + v tau| = r_robot + r_human`` for relative position p and relative velocity v; it is 0 when the
    two already overlap and +inf when they are not on a collision course.

    Returns:
        The minimum over states and pedestrians; +inf when nobody was ever on a collision course.
    """
    if record.steps == 0 or record.human_pos.shape[1] == 0:
        return math.inf
    p = record.human_pos[1:] - record.robot_pos[1:, None, :]  # (T, N, 2)
    v = record.human_vel[1:] - record.robot_vel[:, None, :]  # (T, N, 2)
    r = record.robot_radius + record.human_radius
    a = np.einsum("tnd,tnd->tn", v, v)  # (T, N)
    b = 2.0 * np.einsum("tnd,tnd->tn", p, v)
    c = np.einsum("tnd,tnd->tn", p, p) - r * r
    disc = b * b - 4.0 * a * c
    hit = (c > 0) & (b < 0) & (a > 0) & (disc >= 0)
    tau = np.full(a.shape, np.inf)
    # Earlier root of the quadratic; positive because c > 0 and b < 0.
    tau[hit] = (-b[hit] - np.sqrt(disc[hit])) / (2.0 * a[hit])
    tau[c <= 0] = 0.0
    return float(tau.min())


def wall_clearance(record: EpisodeRecord) -> float:
    """Smallest distance (m) from the robot's surface to any wall edge over the sampled states t = 0..T.

    Measured to polygon edges without an inside test, so it reads positive for a centre inside a thick
    wall; the episode has ended in a wall collision long before that. +inf without walls.
    """
    segs = []
    for poly in record.wall_polygons:
        poly = np.asarray(poly, dtype=np.float64)
        ends = poly[1:] if len(poly) == 2 else np.roll(poly, -1, axis=0)
        segs.extend(zip(poly[: len(ends)], ends))
    if not segs:
        return math.inf
    seg = np.asarray(segs)  # (S, 2, 2)
    a, ab = seg[:, 0], seg[:, 1] - seg[:, 0]  # (S, 2)
    ap = record.robot_pos[:, None, :] - a[None]  # (T+1, S, 2)
    length2 = np.maximum(np.einsum("sd,sd->s", ab, ab), 1e-12)
    u = np.clip(np.einsum("tsd,sd->ts", ap, ab) / length2, 0.0, 1.0)  # (T+1, S)
    gap = np.linalg.norm(ap - u[..., None] * ab[None], axis=-1)  # (T+1, S)
    return float(gap.min() - record.robot_radius)


def frechet_distance(P: np.ndarray, Q: np.ndarray) -> float:
    """Discrete Fréchet distance between two polygonal curves (Eiter and Mannila 1994).

    The coupling table c[i, j] = max(d(P_i, Q_j), min(c[i-1, j], c[i-1, j-1], c[i, j-1])) is filled one
    anti-diagonal at a time: every cell on diagonal i + j = k depends only on diagonals k-1 and k-2, so each
    diagonal is one vectorised numpy update and the Python loop runs n + m - 1 times instead of n * m.

    Args:
        P: (n, D) vertices of the first curve, n >= 1.
        Q: (m, D) vertices of the second curve, m >= 1, same D.

    Returns:
        The distance, in the units of the coordinates.
    """
    P = np.asarray(P, dtype=np.float64)
    Q = np.asarray(Q, dtype=np.float64)
    if P.ndim != 2 or Q.ndim != 2 or P.shape[1] != Q.shape[1] or len(P) == 0 or len(Q) == 0:
        raise ValueError(f"frechet_distance needs two non-empty (n, D) and (m, D) arrays; got {P.shape}, {Q.shape}")
    if not (np.isfinite(P).all() and np.isfinite(Q).all()):
        raise ValueError("frechet_distance needs finite coordinates")
    n, m = len(P), len(Q)
    d = np.linalg.norm(P[:, None, :] - Q[None, :, :], axis=-1)  # (n, m)
    # c[i + 1, j + 1] holds the coupling value of (P_i, Q_j); the inf border stands for "no predecessor" and
    # the 0 corner lets (0, 0) start the recursion with its own distance.
    c = np.full((n + 1, m + 1), np.inf)
    c[0, 0] = 0.0
    for k in range(n + m - 1):
        i = np.arange(max(0, k - m + 1), min(k, n - 1) + 1)
        j = k - i
        prev = np.minimum(np.minimum(c[i, j + 1], c[i, j]), c[i + 1, j])
        c[i + 1, j + 1] = np.maximum(d[i, j], prev)
    return float(c[n, m])


def companion_frechet(record: EpisodeRecord) -> float:
    """Discrete Fréchet distance (m) between the robot's path and the target pedestrian's path.

    Both curves are the T+1 sampled states of the same episode, so the distance measures how closely the
    robot's path follows the target's over the time it was being accompanied (the paper's Table IV "FD").

    Raises:
        ValueError: if the record has no companion target (``record.target < 0``).
    """
    if record.target < 0:
        raise ValueError(f"case {record.case} has no companion target (target = {record.target})")
    return frechet_distance(record.robot_pos, record.human_pos[:, record.target])


def collided_pedestrian(record: EpisodeRecord) -> int:
    """Index of the pedestrian a pedestrian collision was with; -1 if the episode did not end in one.

    Recomputes CrowdNav's swept test of the final step from the record (each pedestrian's velocity in the
    state before the step against the robot's executed velocity, closest approach over dt) and returns the
    first pedestrian inside the two radii, as the simulator's loop stops there; the nearest one if rounding
    leaves none inside.
    """
    if record.outcome != Outcome.COLLISION or record.collision_kind != CollisionKind.HUMAN:
        return -1
    t = record.steps - 1
    start = record.human_pos[t] - record.robot_pos[t]  # (N, 2) relative positions
    move = (record.human_vel[t] - record.robot_vel[t]) * record.dt  # (N, 2) relative displacement
    length2 = (move * move).sum(axis=1)
    along = np.divide(-(start * move).sum(axis=1), length2, out=np.zeros_like(length2), where=length2 > 0)
    closest = start + np.clip(along, 0.0, 1.0)[:, None] * move
    gap = np.linalg.norm(closest, axis=1) - record.robot_radius - record.human_radius  # (N,)
    inside = np.flatnonzero(gap < 0)
    return int(inside[0]) if len(inside) else int(np.argmin(gap))


def episode_social_metrics(record: EpisodeRecord) -> dict[str, float]:
    """Every per-episode social metric of one record.

    Returns:
        Keys path_length, spl, jerk, min_distance, personal_space_intrusion, time_to_collision and
        wall_clearance, plus frechet_distance and target_collision (1.0 if the episode ended in a collision
        with the target, else 0.0) when the record has a companion target.
    """
    out = {
        "path_length": path_length(record),
        "spl": spl(record),
        "jerk": jerk(record),
        "min_distance": min_distance(record),
        "personal_space_intrusion": personal_space_intrusion(record),
        "time_to_collision": time_to_collision(record),
        "wall_clearance": wall_clearance(record),
    }
    if record.target >= 0:
        out["frechet_distance"] = companion_frechet(record)
        out["target_collision"] = float(collided_pedestrian(record) == record.target)
    return out


def _mean(values: Iterable[float]) -> float:
    values = list(values)
    return float(np.mean(values)) if values else math.nan


def aggregate_social(records: Sequence[EpisodeRecord]) -> dict[str, float]:
    """Means of the per-episode social metrics over a test set.

    Which episodes enter each mean:

    - path_length: successful episodes only, like exec. time, since a path cut short by a collision is not
      comparable (NaN without successes);
    - spl: all episodes (failures count as 0, which is SPL's point);
    - jerk: all episodes with at least 3 steps;
    - min_distance, personal_space_intrusion, wall_clearance: all episodes (inf where a quantity has nothing
      to measure, e.g. no pedestrians or no walls);
    - time_to_collision: episodes in which some pedestrian was on a collision course (finite value), with
      ``ttc_defined_fraction`` saying how many those were;
    - frechet_distance, target_collision_rate (the share that ended in a collision with the target itself):
      episodes with a companion target, all outcomes; the keys are absent when there are none.

    Args:
        records: the test episodes, at least one.

    Returns:
        Dict of float means.
    """
    if not records:
        raise ValueError("aggregate_social needs at least one episode")
    per = [episode_social_metrics(r) for r in records]
    success = [r.outcome == Outcome.SUCCESS for r in records]
    ttc = [m["time_to_collision"] for m in per]
    finite_ttc = [t for t in ttc if math.isfinite(t)]
    out = {
        "path_length": _mean(m["path_length"] for m, s in zip(per, success) if s),
        "spl": _mean(m["spl"] for m in per),
        "jerk": _mean(m["jerk"] for m in per if not math.isnan(m["jerk"])),
        "min_distance": _mean(m["min_distance"] for m in per),
        "personal_space_intrusion": _mean(m["personal_space_intrusion"] for m in per),
        "time_to_collision": _mean(finite_ttc),
        "ttc_defined_fraction": len(finite_ttc) / len(per),
        "wall_clearance": _mean(m["wall_clearance"] for m in per),
    }
    fd = [m["frechet_distance"] for m in per if "frechet_distance" in m]
    if fd:
        out["frechet_distance"] = _mean(fd)
        out["target_collision_rate"] = _mean(m["target_collision"] for m in per if "target_collision" in m)
    return out


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def aggregate_seeds(results: Sequence[Mapping]) -> dict[str, tuple[float, float]]:
    """Mean and standard deviation over seeds of every numeric metric, as in the paper's "mean ± std".

    The std is the population std (ddof = 0, numpy's default): a single seed then shows ± 0.00 as the
    paper's ORCA rows do, where the sample std would be undefined. Multiply by sqrt(n / (n - 1)) for the
    sample std (x 1.118 for five seeds).

    Args:
        results: one metric dict per seed (e.g. the JSON objects of ``colson eval --json``). Only keys whose
            value is a number (not a bool) or ``None`` in every dict are aggregated. ``None`` (how the JSON
            files store NaN and inf) counts as NaN, and a NaN makes that key's mean and std NaN; a key that
            is ``None`` in every dict is left out.

    Returns:
        {key: (mean, std)}.
    """
    if not results:
        raise ValueError("aggregate_seeds needs at least one result")
    keys = [k for k in results[0] if all(k in r and (_is_number(r[k]) or r[k] is None) for r in results)]
    out = {}
    for key in keys:
        if all(r[key] is None for r in results):
            continue
        values = np.array([math.nan if r[key] is None else float(r[key]) for r in results])
        out[key] = (float(values.mean()), float(values.std()))
    return out
