"""What the driving world's player and NPCs observe (docs/driving.md, "Observations"): a mixin of
DrivingWorld, whose state it reads."""

from __future__ import annotations

import numpy as np

from failmaker.envs.driving.road import _wrap


class DrivingObservations:
    """DrivingWorld's observations (a mixin: it reads the world's state)."""

    def player_obs(self) -> np.ndarray:
        """(B, 13 + 8N), raw units: [t s, x, y, heading, speed, s, d, heading - road heading,
        curvature of the reference path half a decision ahead, s_ref(t), v_ref(t), d_ref(s), yaw offset of the
        reference here, then per NPC: x, y, heading, speed, s - s0, d - d0, present, crashed]."""
        B = self.B
        ref = self.reference
        t = self.t * self.cfg.dt
        s0, d0 = self.s[:, 0], self.d[:, 0]
        d_ref, _, yaw_off = ref.along(s0)
        s_ref, v_ref = ref.at_time(np.full(B, t))
        # curvature of the reference path half a decision ahead: the action is held for dt
        s_pre = s0 + self.speed[:, 0] * self.cfg.dt / 2
        k = self.road.curvature(s_pre)
        d_pre = ref.along(s_pre)[0]
        out = np.empty((B, self.player_obs_dim))
        out[:, 0] = t
        out[:, 1] = self.x[:, 0]
        out[:, 2] = self.y[:, 0]
        out[:, 3] = self.heading[:, 0]
        out[:, 4] = self.speed[:, 0]
        out[:, 5] = s0
        out[:, 6] = d0
        out[:, 7] = _wrap(self.heading[:, 0] - self.road_h[:, 0])
        out[:, 8] = k / (1.0 - k * d_pre)
        out[:, 9] = s_ref
        out[:, 10] = v_ref
        out[:, 11] = d_ref
        out[:, 12] = yaw_off
        pres = self.present[:, 1:]
        for col, val in enumerate(
            (
                self.x[:, 1:],
                self.y[:, 1:],
                self.heading[:, 1:],
                self.speed[:, 1:],
                self.s[:, 1:] - s0[:, None],
                self.d[:, 1:] - d0[:, None],
            )
        ):
            out[:, 13 + col :: 8] = np.where(pres, val, 0.0)
        out[:, 19::8] = pres
        out[:, 20::8] = self.crashed[:, 1:] & pres
        return out

    def npc_obs(self) -> np.ndarray:
        """(B, N, 14 + 5(N-1)), scaled to O(1): own [d - d_ref, d, heading error, speed,
        curvature here / 15 m / 30 m ahead, t / T, crashed], the player's [s offset, d offset,
        heading difference, speed, d - d_ref], other NPCs' [s offset, d offset, heading
        difference, speed, present]."""
        B, n, c = self.B, self.n, self.cfg
        s, d = self.s[:, 1:], self.d[:, 1:]
        d_ref = self.npc_d_ref(s)
        R = c.curve_radius
        out = np.empty((B, n, self.npc_obs_dim))
        out[:, :, 0] = (d - d_ref) / 2
        out[:, :, 1] = d / 4
        out[:, :, 2] = self._npc_heading_error()
        out[:, :, 3] = self.speed[:, 1:] / 15
        out[:, :, 4] = self.kappa[:, 1:] * R
        out[:, :, 5] = self.road.curvature(s + 15.0) * R
        out[:, :, 6] = self.road.curvature(s + 30.0) * R
        out[:, :, 7] = self.t / c.horizon
        out[:, :, 8] = self.crashed[:, 1:]
        d0_ref, _, _ = self.reference.along(self.s[:, :1])
        out[:, :, 9] = (self.s[:, :1] - s) / 20
        out[:, :, 10] = (self.d[:, :1] - d) / 4
        out[:, :, 11] = _wrap(self.heading[:, :1] - self.heading[:, 1:])
        out[:, :, 12] = self.speed[:, :1] / 15 * np.ones((1, n))
        out[:, :, 13] = (self.d[:, :1] - d0_ref) / 2 * np.ones((1, n))
        if n > 1:
            others = ~np.eye(n, dtype=bool)
            pres = self.present[:, None, 1:] & np.ones((1, n, 1), dtype=bool)
            feats = (
                (s[:, None, :] - s[:, :, None]) / 20,
                (d[:, None, :] - d[:, :, None]) / 4,
                _wrap(self.heading[:, None, 1:] - self.heading[:, 1:, None]),
                self.speed[:, None, 1:] / 15 * np.ones((1, n, 1)),
                pres.astype(float),
            )
            for col, f in enumerate(feats):
                f = np.where(pres, f, 0.0)
                out[:, :, 14 + col :: 5] = f[:, others].reshape(B, n, n - 1)
        return out
