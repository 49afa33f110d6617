"""The per-episode record that rollouts produce and metrics, reports and renders consume."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class EpisodeRecord:
    """One finished episode. T is the number of steps taken; index 0 of the *_pos arrays is the start."""

    case: int
    """Case index within its split (test case i was generated from RandomState(1000 + i))."""
    outcome: int
    """colson.sim.state.Outcome value: SUCCESS, COLLISION or TIMEOUT."""
    collision_kind: int
    """colson.sim.state.CollisionKind value: NONE, HUMAN or WALL."""
    time: float
    """Episode duration (s), T * dt."""
    rewards: np.ndarray
    """(T,) float64 rewards."""
    robot_pos: np.ndarray
    """(T+1, 2) robot positions (m)."""
    robot_vel: np.ndarray
    """(T, 2) executed robot velocities (m/s)."""
    human_pos: np.ndarray
    """(T+1, N, 2) pedestrian positions (m), real pedestrians only."""
    human_vel: np.ndarray
    """(T+1, N, 2) pedestrian velocities (m/s)."""
    dmin: np.ndarray
    """(T,) closest surface-to-surface robot-pedestrian distance during each step (m), CrowdNav's swept test."""
    goal: np.ndarray
    """(2,) robot goal (m)."""
    human_goal: np.ndarray
    """(N, 2) pedestrian goals (m)."""
    dt: float
    robot_radius: float
    human_radius: float
    v_pref: float
    discount: float
    """Per-step discount gamma ** (dt * v_pref)."""
    wall_polygons: tuple = ()
    """Static obstacles as (K, 2) counter-clockwise polygons."""
    target: int = -1
    """Index of the companion target pedestrian, -1 for none."""
    danger: np.ndarray | None = None
    """(T,) bool: steps on which the discomfort branch of the reward applied (CrowdNav's Danger)."""

    @property
    def steps(self) -> int:
        return len(self.rewards)
