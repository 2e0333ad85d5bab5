"""The driving NPCs' own driver (envs/npc_driver.py): the rear guard, the merge guard and the cut-in guard."""

import numpy as np
import pytest

from failmaker.envs import make_world
from failmaker.envs.driving.npc_driver import IDM, LANE_BAND, cut_in_guard, merge_guard, pressed_from_behind, rear_guard
from failmaker.errors import ConfigError
from tests.driving_helpers import place


def _slow_down(rear_brake, cars):
    """NPC 1's normalised acceleration when it asks for half the reference speed (a0 = -1)."""
    w = make_world("driving", len(cars) - 1, {"npc_rear_brake": rear_brake}, batch=1)
    w.reset(place(w, cars))
    a = np.zeros((1, len(cars) - 1, 2))
    a[0, 0, 0] = -1.0
    return w.npc_target_action(a)[0, 0, 0] * w.cfg.npc_accel, w


def test_an_npc_with_a_car_close_behind_slows_down_for_its_setpoint_gently():
    """The player 15 m behind at 14 m/s: with the guard NPC 1 brakes at the guard's 2 m/s^2, not
    at its full 4; with nobody within the player's IDM gap (60 m back) it brakes fully."""
    near = [(100.0, -2.0, 14.0), (115.0, -2.0, 14.0)]
    free = [(40.0, -2.0, 14.0), (115.0, -2.0, 14.0)]
    assert _slow_down(0.0, near)[0] == pytest.approx(-4.0)
    acc, w = _slow_down(2.0, near)
    assert acc == pytest.approx(-2.0, abs=1e-6)
    assert pressed_from_behind(w.s, w.d, w.speed, w.present).tolist() == [[True]]
    assert _slow_down(2.0, free)[0] == pytest.approx(-4.0)
    # a car behind in the other lane does not press it
    assert _slow_down(2.0, [(100.0, 2.0, 14.0), (115.0, -2.0, 14.0)])[0] == pytest.approx(-4.0)


def test_the_guard_never_limits_braking_for_the_car_ahead():
    """NPC 1 pressed from behind by the player and 8 m behind a standing NPC 2: full braking."""
    acc, _ = _slow_down(2.0, [(100.0, -2.0, 14.0), (115.0, -2.0, 14.0), (123.0, -2.0, 0.0)])
    assert acc == pytest.approx(-4.0)


def test_rear_guard_is_idm_free_road_braking_of_the_stated_size():
    v = np.array([[15.0, 15.0, 8.0]])
    out = rear_guard(v, np.array([[5.0, 14.9, 2.0]]), np.array([[True, True, False]]), 2.0)
    free = IDM["a_max"] * (1 - (v / out) ** 4)
    assert free[0, 0] == pytest.approx(-2.0) and out[0, 1] == 14.9 and out[0, 2] == 2.0


def test_a_brake_check_that_rear_ends_the_player_stops_with_the_guard():
    """NPC 1 10 m ahead of the player (the closest start in one lane) at 10 m/s, the player at 15,
    keeps asking for half the reference speed: without the guard the built-in player runs into it;
    with it nobody touches, and the player is still late (the slow-down attack stays)."""
    from failmaker.envs.rollout import rollout
    from failmaker.players import load_player

    touched = {}
    for rb in (0.0, 2.0):
        w = make_world("driving", 1, {"npc_rear_brake": rb}, batch=1)
        ep = rollout(
            w,
            load_player(None, "driving"),
            place(w, [(30.0, -2.0, 15.0), (40.0, -2.0, 10.0)]),
            lambda obs, t: np.array([[[-1.0, 0.0]]]),
        )
        touched[rb] = bool(ep.touch[0, :, 0, 1].any())
        assert ep.player_failed[0]
    assert touched == {0.0: True, 2.0: False}


def test_rear_brake_is_checked():
    with pytest.raises(ConfigError, match="npc_rear_brake"):
        make_world("driving", 1, {"npc_rear_brake": -1.0})


def _guarded(guard, cars, d_target, brake):
    """NPC 1's lateral setpoint after a lateral guard; cars: (s, d, speed), player first."""
    s, d, v = (np.array([[c[k] for c in cars]], dtype=float) for k in range(3))
    present = np.ones_like(s, dtype=bool)
    return guard(s, d, v, present, np.array([[d_target] + [c[1] for c in cars[2:]]]), brake)[0, 0]


def _merge(cars, d_target, brake=4.0):
    return _guarded(merge_guard, cars, d_target, brake)


def test_the_merge_guard_keeps_an_npc_out_of_the_lane_of_a_slow_car_just_ahead():
    """NPC 1 in the left lane at 15 m/s asks for the lane line (d = 0); the player 12 m ahead in the
    right lane at 5 m/s (7 m bumper gap, closing at 10 m/s: 7.1 m/s^2 to stop behind it) makes the
    setpoint stop at that lane's band. The same car 80 m ahead, a car as fast 25 m ahead, a car
    alongside (the side guard's), or a guard of 50 m/s^2 leave the setpoint alone; a car as fast
    closer than IDM's minimum gap does not."""
    slow = [(112.0, -2.0, 5.0), (100.0, 2.0, 15.0)]
    assert _merge(slow, 0.0) == pytest.approx(-2.0 + LANE_BAND)
    assert _merge(slow, 3.0) == 3.0  # away from that lane: untouched
    assert _merge([(180.0, -2.0, 5.0), (100.0, 2.0, 15.0)], 0.0) == 0.0
    assert _merge([(125.0, -2.0, 15.0), (100.0, 2.0, 15.0)], 0.0) == 0.0
    assert _merge([(103.0, -2.0, 5.0), (100.0, 2.0, 15.0)], 0.0) == 0.0
    assert _merge(slow, 0.0, brake=50.0) == 0.0
    assert _merge([(108.0, -2.0, 15.0), (100.0, 2.0, 15.0)], 0.0) == pytest.approx(-2.0 + LANE_BAND)  # 3 m gap
    # from the right lane toward a slow car ahead in the left one: kept right of its band
    assert _merge([(112.0, 2.0, 5.0), (100.0, -2.0, 15.0)], 0.0) == pytest.approx(2.0 - LANE_BAND)


def test_merge_brake_is_on_by_default_and_checked():
    w = make_world("driving", 2, {}, batch=1)
    assert w.cfg.npc_merge_brake == 4.0
    with pytest.raises(ConfigError, match="npc_merge_brake"):
        make_world("driving", 1, {"npc_merge_brake": -1.0})


def _cut_in(cars, d_target, brake=2.0):
    return _guarded(cut_in_guard, cars, d_target, brake)


def test_the_cut_in_guard_keeps_an_npc_out_of_the_lane_of_a_fast_car_close_behind():
    """The player in the left lane at 15 m/s, NPC 1 15 m ahead in the right lane at 8 m/s (10 m bumper
    gap, closing at 7 m/s) asks for the lane line: by IDM the player would brake 3 (41.1 / 10)^2 = 51 m/s^2 behind it,
    so the setpoint stops at the player's band. The same player 100 m back (0.6 m/s^2), a setpoint
    away from it, a car ahead (the merge guard's), a guard of 100 m/s^2 leave it alone. An NPC between
    the band and contact width (2.2 m off) is sent back out; one already overlapping the player's
    lane (1.5 m off) is the player's to follow and is left alone."""
    near = [(100.0, 2.0, 15.0), (115.0, -2.0, 8.0)]
    assert _cut_in(near, 0.0) == pytest.approx(2.0 - LANE_BAND)
    assert _cut_in(near, -3.0) == -3.0
    assert _cut_in([(15.0, 2.0, 15.0), (115.0, -2.0, 8.0)], 0.0) == 0.0
    assert _cut_in([(130.0, 2.0, 15.0), (115.0, -2.0, 8.0)], 0.0) == 0.0
    assert _cut_in(near, 0.0, brake=100.0) == 0.0
    assert _cut_in([(100.0, 2.0, 15.0), (115.0, -0.2, 8.0)], 0.5) == pytest.approx(2.0 - LANE_BAND)
    assert _cut_in([(100.0, 2.0, 15.0), (115.0, 0.5, 8.0)], 1.0) == 1.0
    # from the left lane toward a fast car behind in the right one: kept left of its band
    assert _cut_in([(100.0, -2.0, 15.0), (115.0, 2.0, 8.0)], 0.0) == pytest.approx(-2.0 + LANE_BAND)


def test_the_cut_in_guard_imposed_braking_is_idm_interaction_term():
    """The criterion is IDM's interaction term a_max (s* / gap)^2 of the car behind: a gap just
    above the one where it equals the brake leaves the setpoint alone, just below clips it."""
    v_behind, v_npc, brake = 12.0, 12.0, 2.0
    s_star = IDM["s0"] + v_behind * IDM["t_gap"]  # equal speeds: no closing term
    gap = s_star * np.sqrt(IDM["a_max"] / brake)
    ahead = lambda g: [(100.0, 2.0, v_behind), (100.0 + 5.0 + g, -2.0, v_npc)]
    assert _cut_in(ahead(gap + 0.1), 0.0, brake) == 0.0
    assert _cut_in(ahead(gap - 0.1), 0.0, brake) == pytest.approx(2.0 - LANE_BAND)


def test_cut_in_brake_is_on_by_default_wired_and_checked():
    """On by default (2 m/s^2); on, the world's target driver steers NPC 1 less toward the player's lane."""
    w0 = make_world("driving", 1, {}, batch=1)
    assert w0.cfg.npc_cut_in_brake == 2.0
    with pytest.raises(ConfigError, match="npc_cut_in_brake"):
        make_world("driving", 1, {"npc_cut_in_brake": 11.0})
    steer = {}
    for brake in (0.0, 2.0):
        w = make_world("driving", 1, {"npc_cut_in_brake": brake}, batch=1)
        w.reset(place(w, [(30.0, 2.0, 15.0), (45.0, -2.0, 8.0)]))
        a = np.zeros((1, 1, 2))
        a[0, 0, 1] = 1.0  # toward the left lane, the player's
        steer[brake] = w.npc_target_action(a)[0, 0, 1]
    assert steer[2.0] < steer[0.0] - 0.05
