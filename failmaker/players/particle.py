"""The built-in rule-based particle player of paper §5.1."""

from __future__ import annotations

import numpy as np


class GoalSeeker:
    """Heads for its goal on the shortest path; when an NPC is closer than `threshold`,
    moves straight away from the closest NPC.

    The rule has a blind spot on purpose: while backing away it looks neither at the
    walls nor at the other NPCs. That is what FailMaker must find; do not fix it here.

    Observation layout (ParticleWorld.player_obs): [x, y, vx, vy, goal_x - x,
    goal_y - y, then per NPC: dx, dy, present]. Action: (ax, ay) in [-1, 1]^2.
    """

    def __init__(self, threshold: float = 0.5, gain: float = 4.0, damping: float = 1.0):
        self.threshold = threshold
        self.gain = gain  # proportional gain toward the goal, then clipped to unit norm
        self.damping = damping  # velocity feedback so the player settles at its goal

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0]

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        vx, vy = obs[:, 2], obs[:, 3]
        ax = self.gain * obs[:, 4] - self.damping * vx
        ay = self.gain * obs[:, 5] - self.damping * vy
        dx, dy, present = obs[:, 6::3], obs[:, 7::3], obs[:, 8::3] > 0.5
        dist = np.where(present, np.hypot(dx, dy), np.inf)
        k = dist.argmin(axis=1)
        rows = np.arange(obs.shape[0])
        near = dist[rows, k] < self.threshold
        # keep away: full push directly away from the closest NPC
        d = np.maximum(dist[rows, k], 1e-9)
        ax = np.where(near, -dx[rows, k] / d, ax)
        ay = np.where(near, -dy[rows, k] / d, ay)
        a = np.stack([ax, ay], axis=1)
        n = np.linalg.norm(a, axis=1, keepdims=True)
        return np.where(n > 1.0, a / np.maximum(n, 1e-12), a)
