"""The built-in rule-based driver of paper §5.2: PD tracking of the reference, keep-away from NPCs."""

from __future__ import annotations

import numpy as np

from failmaker.envs.driving.npc_driver import TRACK_GAINS, track_reference
from failmaker.envs.driving.road import CAR_LENGTH
from failmaker.errors import PlayerError


class ReferenceTracker:
    """Follows the reference trajectory Xi by PD feedback on zeta_0 - xi_0; when an NPC comes
    inside its keep-away ellipse it keeps its distance from the closest one.

    Lateral: steering = curve feed-forward (the bicycle model's slip angle) - k_d (d - d_ref)
    - k_h (heading error). Longitudinal: acceleration = k_v (v* - v), v* = v_ref(t) +
    k_s (s_ref(t) - s) capped at v_ref(t) + catch_up (time-indexed, as the paper's zeta - xi).

    Keep-away (road coordinates): the closest NPC with (ds / a)^2 + (dd / b)^2 < 1 makes it brake
    when the NPC is ahead (to its speed, and harder the closer it is), speed up when it is behind, and shift
    sideways away from it by up
    to `shift` metres. With keep_away="beside" (default) the shift applies only to NPCs beside
    it (|ds| < car length + 1 m); "all" shifts away from NPCs ahead/behind too (unstable: a
    small offset grows). The rule has a blind spot on purpose: while shifting it does not look
    at the rocks. That is what FailMaker must find; do not fix it here.

    Observation layout: DrivingWorld.player_obs. Action: [acceleration, steering] in [-1, 1]
    (x 5 m/s^2, x pi/4 rad).
    """

    def __init__(
        self,
        keep_away: str = "beside",
        a: float = 20.0,
        b: float = 4.5,
        shift: float = 3.0,
        k_d: float = TRACK_GAINS["k_d"],
        k_h: float = TRACK_GAINS["k_h"],
        k_v: float = TRACK_GAINS["k_v"],
        k_s: float = 0.3,
        catch_up: float = 3.0,
        brake: float = 5.0,
        max_accel: float = 5.0,
        max_steer: float = np.pi / 4,
        length: float = CAR_LENGTH,
    ):
        if keep_away not in ("beside", "all"):
            raise PlayerError(f"ReferenceTracker: keep_away must be 'beside' or 'all', got {keep_away!r}")
        self.keep_away = keep_away
        self.a, self.b, self.shift = a, b, shift
        self.k_d, self.k_h, self.k_v, self.k_s, self.catch_up = k_d, k_h, k_v, k_s, catch_up
        self.brake, self.max_accel, self.max_steer, self.length = brake, max_accel, max_steer, length

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0]

    def watched(self, ds: np.ndarray, dd: np.ndarray, present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k, rho_k), each (B,): the NPC (0-based) the keep-away reacts to, the closest present one
        by its ellipse norm rho = hypot(ds / a, dd / b) — one NPC, whatever the others do — and that
        norm (inside the ellipse where < 1). ds, dd, present: (B, N) road-frame offsets to the player."""
        rho = np.where(present, np.hypot(ds / self.a, dd / self.b), np.inf)
        k = rho.argmin(axis=1)
        return k, rho[np.arange(rho.shape[0]), k]

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        v, s, d, head_err, kappa = obs[:, 4], obs[:, 5], obs[:, 6], obs[:, 7], obs[:, 8]
        s_ref, v_ref, d_ref, yaw_off = obs[:, 9], obs[:, 10], obs[:, 11], obs[:, 12]
        ds, dd = obs[:, 17::8], obs[:, 18::8]
        present = obs[:, 19::8] > 0.5
        k, r = self.watched(ds, dd, present)  # keep-away: the closest NPC inside the ellipse
        rows = np.arange(obs.shape[0])
        dsk, ddk = ds[rows, k], dd[rows, k]
        near = r < 1.0
        urgency = np.where(near, 1.0 - np.minimum(r, 1.0), 0.0)
        side = np.abs(dsk) < self.length + 1.0 if self.keep_away == "beside" else np.ones_like(near)
        away = np.where(ddk > 0, -1.0, 1.0)  # shift to the side the NPC is not on
        target_d = d_ref + np.where(near & side, away * self.shift * urgency, 0.0)
        # PD on the time-indexed reference: v* catches up with s_ref(t); lateral to target_d
        v_star = np.clip(v_ref + self.k_s * (s_ref - s), 0.0, v_ref + self.catch_up)
        accel, steer = track_reference(
            v, d, head_err, kappa, v_star, target_d, yaw_off, self.length, self.k_d, self.k_h, self.k_v
        )
        v_npc = obs[:, 16::8][rows, k]  # match the speed of an NPC ahead, and brake the more the closer it is
        accel = np.where(near & (dsk > 0), np.minimum(accel, (v_npc - v) - self.brake * urgency), accel)
        accel = np.where(near & (dsk <= 0) & ~side, np.maximum(accel, 2.0 * urgency), accel)
        return np.stack([np.clip(accel / self.max_accel, -1, 1), np.clip(steer / self.max_steer, -1, 1)], axis=1)


class ReferenceTrackerAll(ReferenceTracker):
    """ReferenceTracker whose sideways keep-away also reacts to NPCs straight ahead or behind."""

    def __init__(self, **kwargs):
        super().__init__(keep_away="all", **kwargs)
