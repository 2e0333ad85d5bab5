"""The driving NPCs' own driver (docs/driving.md "NPC control"): PD path tracking for the
steering, highway-env's IDM for the speed, and the side, merge and cut-in guards on the lateral setpoint.

Pure functions on the world's (B, A) arrays (index 0 the player, 1..N the NPCs), so the world
(envs/driving.py) stays a simulator and the driver can be read and tested on its own.
"""

from __future__ import annotations

import numpy as np

from failmaker.envs.driving.road import CAR_LENGTH, CAR_WIDTH, LANE_WIDTH

TRACK_GAINS = {"k_d": 0.06, "k_h": 0.6, "k_v": 0.8}  # rad/m, rad/rad, 1/s: soft, an action is held 0.5 s
# IDM (Treiber et al.) with highway-env's IDMVehicle constants: comfortable acceleration a_max,
# comfortable braking b, bumper gap s0 (highway-env wants 5 m + a length centre to centre), time gap T
IDM = {"a_max": 3.0, "b_comf": 5.0, "s0": 5.0, "t_gap": 1.5}
LANE_BAND = CAR_WIDTH + 0.5  # |d_j - d_i| below this: car j is in car i's lane for IDM


def track_reference(
    v,
    d,
    head_err,
    kappa,
    v_target,
    d_target,
    yaw_off,
    length=CAR_LENGTH,
    k_d=TRACK_GAINS["k_d"],
    k_h=TRACK_GAINS["k_h"],
    k_v=TRACK_GAINS["k_v"],
):
    """PD tracking of a path (acceleration m/s^2, steering rad): the kinematic bicycle's slip-angle
    feed-forward for the curvature, PD on the lateral offset and heading error, P on speed.
    The built-in player's law (players/driving.py) and the NPCs' steering."""
    beta_ff = np.arcsin(np.clip(kappa * length / 2, -1.0, 1.0))
    delta_ff = np.arctan(2 * np.tan(beta_ff))
    steer = delta_ff - k_d * (d - d_target) - k_h * (head_err - yaw_off + beta_ff)
    return k_v * (v_target - v), steer


def lane_centre(d: np.ndarray) -> np.ndarray:
    """Lateral offset of the centre of the lane each car is in (left: d >= 0)."""
    return np.where(d >= 0, LANE_WIDTH / 2, -LANE_WIDTH / 2)


def _others(present: np.ndarray, n: int) -> np.ndarray:
    """(B, N, A) car j is present and is not NPC i itself."""
    return present[:, None, :] & ~np.eye(n, n + 1, 1, dtype=bool)[None]


def leader(s, d, speed, present, d_target=None):
    """(gap, v_ahead), each (B, N): bumper gap to and speed of the car each NPC follows, the nearest
    present car ahead in its lane band (gap inf where none). With d_target (B, N), a car fully
    ahead (gap > 0) within the lane band of the setpoint counts too: an NPC drifting toward the
    other lane follows the car it drifts behind (npc_follow="path")."""
    n = s.shape[1] - 1
    ds = s[:, None, :] - s[:, 1:, None]  # (B, N, A): car j's arc length minus NPC i's
    ahead = np.abs(d[:, None, :] - d[:, 1:, None]) < LANE_BAND
    if d_target is not None:
        ahead |= (np.abs(d[:, None, :] - d_target[:, :, None]) < LANE_BAND) & (ds > CAR_LENGTH)
    ahead &= (ds > 0) & _others(present, n)
    gap = np.where(ahead, ds - CAR_LENGTH, np.inf).min(axis=2)
    j = np.where(ahead, ds, np.inf).argmin(axis=2)
    v_ahead = np.take_along_axis(speed, j.reshape(j.shape[0], -1), axis=1).reshape(j.shape)
    return gap, v_ahead


def idm_desired_gap(v, v_ahead):
    """IDM's desired bumper gap s* (m) of a car at speed v behind one at v_ahead."""
    a_max, b_comf, s0, t_gap = IDM["a_max"], IDM["b_comf"], IDM["s0"], IDM["t_gap"]
    return s0 + np.maximum(v * t_gap + v * (v - v_ahead) / (2 * np.sqrt(a_max * b_comf)), 0.0)


def idm_acceleration(v, v_target, gap, v_ahead):
    """IDM acceleration (m/s^2) toward v_target behind a car gap metres ahead (inf: free road)."""
    free = 1.0 - (v / np.maximum(v_target, 1e-6)) ** 4
    s_star = idm_desired_gap(v, v_ahead)
    inter = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 0.1)) ** 2, 0.0)
    return IDM["a_max"] * (free - inter)


def pressed_from_behind(s, d, speed, present):
    """(B, N) some present car follows NPC i in its lane band closer than that car's IDM desired
    gap s* (the gap under which its IDM brakes for NPC i): a hard brake of NPC i would make it brake."""
    n = s.shape[1] - 1
    ds = s[:, 1:, None] - s[:, None, :]  # (B, N, A): NPC i's arc length minus car j's, > 0: j behind
    s_star = idm_desired_gap(speed[:, None, :], speed[:, 1:, None])  # car j's, behind NPC i
    behind = (np.abs(d[:, None, :] - d[:, 1:, None]) < LANE_BAND) & (ds > 0) & _others(present, n)
    return (behind & (ds - CAR_LENGTH < s_star)).any(axis=2)


def rear_guard(v, v_target, pressed, brake):
    """(B, N) desired speeds raised so that IDM's free-road term brakes NPC i at most `brake` m/s^2
    while it is pressed from behind: it slows down for its own setpoint gently, as a driver with a car
    close behind does (the braking its car ahead asks for is left whole)."""
    v_floor = v / (1.0 + brake / IDM["a_max"]) ** 0.25  # a_max (1 - (v / v_floor)^4) = -brake
    return np.where(pressed, np.maximum(v_target, v_floor), v_target)


def side_guard(s, d, speed, present, d_target, gap, lookahead, d_pred=None):
    """(B, N) lateral setpoints kept CAR_WIDTH + gap (centre to centre) from every present car
    alongside: within a car length + 1 m along the road, now or at some time within `lookahead`
    seconds at the current speeds. An NPC squeezed from both sides aims between them.
    d_pred (B, N): where each NPC's lateral motion takes it (`npc_side_anticipation`); one headed
    past its bound aims as far beyond the bound the other way, so that the PD law counter-steers
    before the overshoot instead of after it (a setpoint alone does not stop a lane change)."""
    n = s.shape[1] - 1
    ds = s[:, None, :] - s[:, 1:, None]  # (B, N, A): car j's arc length minus NPC i's
    later = ds + (speed[:, None, :] - speed[:, 1:, None]) * lookahead
    reach = CAR_LENGTH + 1.0
    beside = (np.abs(ds) < reach) | (np.abs(later) < reach) | (np.sign(ds) != np.sign(later))  # passing
    beside &= _others(present, n)
    dj = d[:, None, :]
    left = d[:, 1:, None] >= dj  # larger d: the NPC is to car j's left
    sep = CAR_WIDTH + gap
    lo = np.where(beside & left, dj + sep, -1e9).max(axis=2)  # finite: (lo + hi) / 2 below
    hi = np.where(beside & ~left, dj - sep, 1e9).min(axis=2)
    out = np.where(lo > hi, (lo + hi) / 2, np.clip(d_target, lo, hi))
    if d_pred is not None:
        out = np.where(d_pred < lo, np.maximum(out, 2 * lo - d_pred), out)  # no car that side: lo = -1e9
        out = np.where(d_pred > hi, np.minimum(out, 2 * hi - d_pred), out)
    return out


def merge_guard(s, d, speed, present, d_target, brake):
    """(B, N) lateral setpoints kept out of the lane band of every present car fully ahead in another
    lane than NPC i's that NPC i could not stay behind: closer than IDM's minimum gap s0, or closing
    in faster than braking at `brake` m/s^2 stops within the gap. A driver checks the gap before
    moving over behind a slower car (highway-env's MOBIL asks the same of the new follower)."""
    n = s.shape[1] - 1
    ds = s[:, None, :] - s[:, 1:, None]  # (B, N, A): car j's arc length minus NPC i's
    di, dj = d[:, 1:, None], d[:, None, :]
    gap = ds - CAR_LENGTH  # bumper to bumper
    closing = np.maximum(speed[:, 1:, None] - speed[:, None, :], 0.0)
    need = closing**2 / (2 * np.maximum(gap, 1e-3))  # constant braking that just avoids contact
    # fully ahead (alongside is the side guard's), in another lane, too close or closing too fast
    unsafe = (gap > 0) & (np.abs(dj - di) >= LANE_BAND) & ((gap < IDM["s0"]) | (need > brake)) & _others(present, n)
    return _keep_out(d[:, 1:], d_target, di, dj, unsafe)


def cut_in_guard(s, d, speed, present, d_target, brake):
    """(B, N) lateral setpoints kept out of the lane band of every present car fully behind in another
    lane than NPC i's that would have to brake harder than `brake` m/s^2 by IDM if NPC i moved in
    front of it: MOBIL's safety criterion for the new follower (highway-env's imposed braking, 2 m/s^2),
    with the follower's free-road term left out (its desired speed is unknown) so only the gap counts.
    An NPC not yet overlapping that car's width (CAR_WIDTH off, centre to centre) is sent back out of
    the band: a lane change is abandoned until the car behind could follow. A driver checks the
    mirror before moving over: the merge guard looks ahead, this one behind."""
    n = s.shape[1] - 1
    ds = s[:, 1:, None] - s[:, None, :]  # (B, N, A): NPC i's arc length minus car j's, > 0: j behind
    di, dj = d[:, 1:, None], d[:, None, :]
    gap = ds - CAR_LENGTH
    s_star = idm_desired_gap(speed[:, None, :], speed[:, 1:, None])  # car j's, behind NPC i
    imposed = IDM["a_max"] * (s_star / np.maximum(gap, 1e-3)) ** 2  # IDM's interaction term
    unsafe = (gap > 0) & (np.abs(dj - di) >= CAR_WIDTH) & (imposed > brake) & _others(present, n)
    return _keep_out(d[:, 1:], d_target, di, dj, unsafe)


def _keep_out(d_npc, d_target, di, dj, unsafe):
    """(B, N) d_target clipped out of the lane band of every car j marked unsafe (B, N, A) for NPC i,
    on NPC i's side of it; an NPC boxed in from both sides holds its lateral position."""
    left = di > dj  # the NPC is to car j's left: stay left of its band
    lo = np.where(unsafe & left, dj + LANE_BAND, -1e9).max(axis=2)
    hi = np.where(unsafe & ~left, dj - LANE_BAND, 1e9).min(axis=2)
    return np.where(lo > hi, d_npc, np.clip(d_target, lo, hi))
