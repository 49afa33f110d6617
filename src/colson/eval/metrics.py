"""The paper's metrics and CrowdNav's, per episode and aggregated over a test set.

Definitions (units, conventions and why) are in docs/METRICS.md. Rates are fractions of episodes.
"""

from __future__ import annotations

import numpy as np

from colson.eval.records import EpisodeRecord
from colson.sim.state import CollisionKind, Outcome

CORE_KEYS = ("episodes", "success_rate", "collision_rate", "human_collision_rate", "wall_collision_rate",
             "timeout_rate", "nav_time", "avg_return", "total_reward", "danger_frequency", "min_separation",
             "episodes_per_s")


def average_return(rewards: np.ndarray, discount: float) -> float:
    """RGL's average return: the mean over start steps s of sum_{t>=s} discount^(t-s) r_t (the paper's 'return')."""
    g = 0.0
    total = 0.0
    for r in rewards[::-1]:
        g = r + discount * g
        total += g
    return total / len(rewards) if len(rewards) else 0.0


def total_reward(rewards: np.ndarray, discount: float) -> float:
    """CrowdNav's 'total reward': sum_t discount^t r_t from the first step."""
    return float(np.sum(rewards * discount ** np.arange(len(rewards))))


def aggregate(records: list[EpisodeRecord], time_limit: float, wall_seconds: float | None = None) -> dict:
    """The metrics `colson eval --json` writes, over a list of episodes.

    nav_time is the mean duration of successful episodes (time_limit when there are none, as CrowdNav);
    danger_frequency is danger steps per step, with timeouts counted at time_limit (CrowdNav's denominator);
    min_separation is the mean closest distance over danger steps (None when there are none).
    """
    n = len(records)
    if n == 0:
        raise ValueError("no episodes to aggregate")
    success = [r for r in records if r.outcome == Outcome.SUCCESS]
    collision = [r for r in records if r.outcome == Outcome.COLLISION]
    human = sum(r.collision_kind == CollisionKind.HUMAN for r in collision)
    wall = sum(r.collision_kind == CollisionKind.WALL for r in collision)
    timeouts = sum(r.outcome == Outcome.TIMEOUT for r in records)
    danger_steps = 0
    danger_d = []
    duration = 0.0
    for r in records:
        mask = r.danger if r.danger is not None else np.zeros(r.steps, bool)
        danger_steps += int(mask.sum())
        danger_d.extend(r.dmin[mask].tolist())
        duration += time_limit if r.outcome == Outcome.TIMEOUT else r.time
    dt = records[0].dt
    out = {
        "episodes": n,
        "success_rate": len(success) / n,
        "collision_rate": len(collision) / n,
        "human_collision_rate": human / n,
        "wall_collision_rate": wall / n,
        "timeout_rate": timeouts / n,
        "nav_time": float(np.mean([r.time for r in success])) if success else float(time_limit),
        "avg_return": float(np.mean([average_return(r.rewards, r.discount) for r in records])),
        "total_reward": float(np.mean([total_reward(r.rewards, r.discount) for r in records])),
        "danger_frequency": danger_steps / (duration / dt),
        "min_separation": float(np.mean(danger_d)) if danger_d else None,
        "episodes_per_s": (n / wall_seconds) if wall_seconds else None,
    }
    return out
