"""An example "next version" of the particle player for `failmaker regress`.

GoalSeeker backs away from the closest NPC without looking at the walls (its blind spot).
WallAware is the obvious patch an engineer would try first: while backing away, it drops
the part of the push that would take it into a wall less than `margin` away, and slides
along the wall instead. Run the saved failures against it:

    failmaker regress runs/particle-failmaker-n1-s0 --player examples/wall_aware.py:WallAware
"""

import numpy as np

from failmaker.players.particle import GoalSeeker


class WallAware(GoalSeeker):
    def __init__(self, margin: float = 0.25, arena: float | None = None, **kw):
        super().__init__(**kw)
        self.margin = margin
        self._arena_given = arena is not None
        self.arena = arena if self._arena_given else 1.0  # else the world's own, once bound

    def bind(self, world) -> None:
        # the N >= 2 particle world is larger (arena 1.5): read the walls from the world
        arena = getattr(getattr(world, "cfg", None), "arena", None)
        if not self._arena_given and arena is not None:
            self.arena = float(arena)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        a = super().act_batch(obs)
        x, y = obs[:, 0], obs[:, 1]
        lim = self.arena - self.margin
        a[:, 0] = np.where(((x < -lim) & (a[:, 0] < 0)) | ((x > lim) & (a[:, 0] > 0)), 0.0, a[:, 0])
        a[:, 1] = np.where(((y < -lim) & (a[:, 1] < 0)) | ((y > lim) & (a[:, 1] > 0)), 0.0, a[:, 1])
        return a
