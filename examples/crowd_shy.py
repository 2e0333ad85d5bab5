"""A particle player that only several NPCs together can foil naturally, for `failmaker train --player`.

CrowdShy heads for its goal like GoalSeeker, but it ignores a lone NPC: only when `crowd` NPCs are
closer than `threshold` at once does it back away, straight from their centroid, and like GoalSeeker
it looks at no wall while it does. One NPC can stop it only by being run into (an NPC contact, not a
natural failure); two can herd it into a wall. Its failures are rare for NPCs that have not learned to
work together (experiments/near-miss/).

    failmaker train --world particle --npcs 2 --player examples/crowd_shy.py:CrowdShy
"""

import numpy as np

from failmaker.players.particle import GoalSeeker


class CrowdShy(GoalSeeker):
    def __init__(self, crowd: int = 2, **kw):
        super().__init__(**kw)
        self.crowd = crowd

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        vx, vy = obs[:, 2], obs[:, 3]
        ax = self.gain * obs[:, 4] - self.damping * vx
        ay = self.gain * obs[:, 5] - self.damping * vy
        dx, dy, present = obs[:, 6::3], obs[:, 7::3], obs[:, 8::3] > 0.5
        near = present & (np.hypot(dx, dy) < self.threshold)
        crowded = near.sum(axis=1) >= self.crowd
        k = np.maximum(near.sum(axis=1), 1)
        cx, cy = (dx * near).sum(axis=1) / k, (dy * near).sum(axis=1) / k  # the near NPCs' centroid
        d = np.maximum(np.hypot(cx, cy), 1e-9)
        ax = np.where(crowded, -cx / d, ax)
        ay = np.where(crowded, -cy / d, ay)
        a = np.stack([ax, ay], axis=1)
        n = np.linalg.norm(a, axis=1, keepdims=True)
        return np.where(n > 1.0, a / np.maximum(n, 1e-12), a)
