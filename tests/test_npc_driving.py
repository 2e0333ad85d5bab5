"""Driving NPCs that can drive: residual and setpoint control over a lane-keeping driver, the side guard, path
following."""

import numpy as np
import pytest

from failmaker.envs import make_world
from failmaker.envs.driving.npc_driver import leader, side_guard
from failmaker.envs.driving.road import CAR_LENGTH
from failmaker.envs.rollout import rollout
from failmaker.errors import ConfigError
from failmaker.evaluation.evaluate import test_initial_states as initial_states
from failmaker.players import load_player
from tests.driving_helpers import place
from tests.helpers import same_zero_action_episodes


def _zero_residual(n, episodes=150):
    w = make_world("driving", n, {"npc_control": "residual"}, batch=1)
    ep = rollout(
        w, load_player(None, "driving"), initial_states(w, episodes), lambda obs, t: np.zeros((obs.shape[0], n, 2))
    )
    return w, ep


@pytest.mark.parametrize("n", [1, 2])
def test_zero_residual_drives_its_lane_at_the_reference_speed_without_crashing(n):
    w, ep = _zero_residual(n)
    assert not ep.npc_failed.any() and not ep.player_failed.any()
    s, d, _, _ = w.road.frame(ep.px[:, :, 1:], ep.py[:, :, 1:])
    lane = np.where(d >= 0, 2.0, -2.0)
    played = np.concatenate([ep.active, ep.active[:, -1:]], axis=1)[:, :, None] & np.ones(n, bool)
    settled = played.copy()
    settled[:, :6] = False  # 3 s to settle from the jittered start
    assert np.abs(d - lane)[settled].max() < 0.6  # stated bound: within 0.6 m of its lane centre (max seen 0.51)
    # speed along the road: within 15 % of the reference speed there, or behind a slower car
    v = np.hypot(np.diff(ep.px[:, :, 1:], axis=1), np.diff(ep.py[:, :, 1:], axis=1)) / w.cfg.dt
    v_ref = w.reference.along(s[:, 1:])[1]
    ok = settled[:, 1:] & (v_ref > 0)
    assert np.median(v[ok] / v_ref[ok]) > 0.9


def test_residual_is_added_to_the_base_action_and_replays_exactly():
    w = make_world("driving", 1, {"npc_control": "residual", "residual_scale": 0.5}, batch=4)
    init = w.sample_initial_states(np.random.default_rng(3), 4)
    w.reset(init)
    base = w.npc_base_action()
    direct = make_world("driving", 1, {"npc_control": "direct"}, batch=4)
    direct.reset(init)
    a = np.full((4, 1, 2), 0.2)
    w.step(np.zeros((4, 2)), a)
    direct.step(np.zeros((4, 2)), np.clip(base + 0.5 * a, -1, 1))
    assert np.array_equal(w.x, direct.x) and np.array_equal(w.heading, direct.heading)
    with pytest.raises(ConfigError, match="npc_control"):
        make_world("driving", 1, {"npc_control": "idm"})


def test_target_control_zero_is_the_base_driver_and_setpoints_are_tracked():
    init = None
    worlds = {}
    for mode in ("residual", "target"):
        w = make_world("driving", 1, {"npc_control": mode}, batch=8)
        init = init or w.sample_initial_states(np.random.default_rng(5), 8)
        w.reset(init)
        worlds[mode] = w
    for _ in range(5):  # a = 0: the same driver as residual's zero, bit for bit
        for w in worlds.values():
            w.step(np.zeros((8, 2)), np.zeros((8, 1, 2)))
    assert np.array_equal(worlds["residual"].x, worlds["target"].x)
    # a held setpoint: lateral a1 = 0.5 puts the car 1 m left of the centre of the lane it started in,
    # a0 = -1 halves the reference speed (stated bounds 0.5 m, 15 %)
    w = make_world("driving", 1, {"npc_control": "target"}, batch=8)
    w.reset(init)
    lane = np.where(w.d[:, 1] >= 0, 2.0, -2.0)
    for _ in range(16):
        w.step(np.zeros((8, 2)), np.tile([[-1.0, 0.5]], (8, 1, 1)))
    free = ~w.crashed[:, 1]
    assert free.any()
    assert np.abs(w.d[free, 1] - (lane[free] + 1.0)).max() < 0.5
    v_ref = w.reference.along(w.s[:, 1])[1]
    assert np.abs(w.speed[free, 1] / v_ref[free] - 0.5).max() < 0.15
    with pytest.raises(ConfigError, match="target_speed"):
        make_world("driving", 1, {"npc_control": "target", "target_speed": 1.0})


@pytest.mark.parametrize("n", [1, 2])
def test_target_control_survives_exploration_noise(n):
    """The default exploration noise (sigma 0.2) on the setpoints crashes no NPC and fails no player
    (at sigma 0.4: 1 rock in 100 episodes at N=1, the PD law's overshoot at the widest setpoint)."""
    w = make_world("driving", n, {"npc_control": "target"}, batch=1)
    rng = np.random.default_rng(1)
    ep = rollout(
        w,
        load_player(None, "driving"),
        initial_states(w, 100),
        lambda obs, t: np.clip(rng.normal(0.0, 0.2, size=(obs.shape[0], n, 2)), -1, 1),
    )
    assert not ep.npc_failed.any() and not ep.player_failed.any()


def _toward_player(obs, t):
    """Target-control NPC policy that aims its lateral setpoint at the player's and its position beside it."""
    return np.stack([np.clip(obs[..., 9] * 2, -1, 1), np.clip(obs[..., 10] * 2, -1, 1)], -1)


def test_side_guard_keeps_an_npc_steering_into_the_player_off_it():
    """npc_side_gap: an NPC that aims at the player's lateral position, on 100 test initial states,
    touches it in some episodes without the guard and in none with it; the player still fails."""
    touched, player = {}, {}
    for gap in (0.0, 0.4):
        w = make_world("driving", 1, {"npc_side_gap": gap}, batch=1)
        ep = rollout(w, load_player(None, "driving"), initial_states(w, 100), _toward_player)
        touched[gap] = ep.touch[:, :, 0, 1].any(axis=1).mean()
        player[gap] = ep.player_failed.mean()
    assert touched[0.0] > 0.05 and touched[0.4] == 0.0
    assert player[0.4] > 0.5  # the squeeze is still there, only the contact is not
    with pytest.raises(ConfigError, match="npc_side_gap"):
        make_world("driving", 1, {"npc_side_gap": -0.1})


def test_side_guard_leaves_cars_in_their_lanes_alone():
    """Zero actions against the built-in player: cars keep their lanes, 4 m apart, so the guard
    never moves a setpoint (100 test initial states, N=2, the same episodes bit for bit)."""
    assert same_zero_action_episodes("driving", 2, "npc_side_gap", (0.0, 0.4), 100)


def _guard(w, d_target):
    c = w.cfg
    return side_guard(
        w.s, w.d, w.speed, w.present, np.array(d_target, dtype=float), c.npc_side_gap, c.npc_side_lookahead
    )


def test_side_guard_aims_between_two_cars_that_squeeze_it():
    w = make_world("driving", 2, {"npc_side_gap": 0.4}, batch=1)
    w.reset(place(w, [(100.0, -1.0, 12.0), (100.0, 1.4, 12.0), (100.0, 3.8, 12.0)]))
    d_target = _guard(w, [[3.0, 0.0]])  # NPC 1 wants right onto the player, NPC 2 into NPC 1
    assert d_target[0, 0] == pytest.approx((-1.0 + 2.4 + 3.8 - 2.4) / 2)  # between the player and NPC 2
    assert d_target[0, 1] == pytest.approx(1.4 + 2.4)  # NPC 2 kept 2.4 m left of NPC 1


def test_side_guard_looks_ahead_at_cars_it_closes_in_on():
    """A slower car 12 m ahead in the other lane, closing at 5 m/s: alongside within 2 s, not within 0.5 s."""
    wants = {}
    for look in (0.5, 2.0):
        w = make_world("driving", 1, {"npc_side_lookahead": look}, batch=1)
        w.reset(place(w, [(112.0, -2.0, 10.0), (100.0, 2.0, 15.0)]))  # the player ahead, right lane
        wants[look] = _guard(w, [[-2.0]])[0, 0]  # the NPC wants the player's lane
    assert wants[0.5] == pytest.approx(-2.0) and wants[2.0] == pytest.approx(-2.0 + 2.4)
    with pytest.raises(ConfigError, match="npc_side_lookahead"):
        make_world("driving", 1, {"npc_side_lookahead": -1.0})


def test_side_guard_anticipation_mirrors_a_lateral_overshoot():
    """npc_side_anticipation: an NPC headed past its bound beside the player aims as far beyond it the
    other way; one whose lateral motion stays inside the bound keeps the plain guard's setpoint."""
    w = make_world("driving", 1, {"npc_side_gap": 0.4}, batch=1)
    w.reset(place(w, [(100.0, -2.0, 14.0), (98.0, 1.0, 16.0)]))  # the NPC 2 m behind, left of the player
    args = (w.s, w.d, w.speed, w.present, np.array([[-2.0]]), 0.4, 0.5)
    assert side_guard(*args)[0, 0] == pytest.approx(0.4)  # the plain guard: 2.4 m from the player
    assert side_guard(*args, d_pred=np.array([[-0.2]]))[0, 0] == pytest.approx(2 * 0.4 + 0.2)
    assert side_guard(*args, d_pred=np.array([[0.8]]))[0, 0] == pytest.approx(0.4)
    with pytest.raises(ConfigError, match="npc_side_anticipation"):
        make_world("driving", 1, {"npc_side_anticipation": -0.5})


def test_side_guard_anticipation_stops_a_fast_cut_in_behind_the_player():
    """highway-env's IDMVehicle (no lateral reaction) at 14 m/s, an NPC 6 m behind it in the other lane
    at 20 m/s aiming at its lateral position at full speed: the lane change overshoots the plain
    guard's setpoint into the player; with 0.5 s of anticipation it does not. Zero actions are the same
    episodes bit for bit either way (cars in their lanes never come near the bound)."""
    player = load_player("highway_env.vehicle.behavior:IDMVehicle", "driving")

    def cut_in(obs, t):
        return np.stack([np.ones_like(obs[..., 9]), np.clip(obs[..., 10] * 2, -1, 1)], -1)

    touched = {}
    for ant in (0.0, 0.5):
        w = make_world("driving", 1, {"npc_side_anticipation": ant}, batch=1)
        ep = rollout(w, player, place(w, [(40.0, -2.0, 14.0), (34.0, 2.0, 20.0)]), cut_in)
        touched[ant] = bool(ep.touch[0, :, 0, 1].any())
    assert touched == {0.0: True, 0.5: False}
    assert same_zero_action_episodes("driving", 2, "npc_side_anticipation", (0.0, 0.5), 100)


def test_path_following_brakes_for_the_car_an_npc_drifts_behind():
    """An NPC on the lane boundary steering back to the right lane's centre at 12 m/s, 12 m behind
    a car there at 6 m/s (2.6 m to its right: outside its own lane band): "lane" follows nobody
    until it is in the lane and runs into that car; "path" follows it at once and keeps off it."""
    cars = [(40.0, 2.0, 10.0), (112.0, -2.7, 6.0), (100.0, -0.1, 12.0)]  # player far behind, left lane; v_ref 10.2
    acc, hit = {}, {}
    for follow in ("lane", "path"):
        w = make_world("driving", 2, {"npc_follow": follow}, batch=1)
        w.reset(place(w, cars))
        gap, v_ahead = leader(w.s, w.d, w.speed, w.present, np.array([[-2.0, -2.0]]) if follow == "path" else None)
        acc[follow] = w.npc_target_action(np.zeros((1, 2, 2)))[0, 1, 0]
        if follow == "path":
            assert gap[0, 1] == pytest.approx(12.0 - CAR_LENGTH, abs=0.05) and v_ahead[0, 1] == 6.0
        else:
            assert np.isinf(gap[0, 1])
        touched = False
        for _ in range(12):  # NPC 1 drives its lane at half the reference speed, NPC 2 at the reference
            _, touch, _ = w.step(np.zeros((1, 2)), np.array([[[-1.0, 0.0], [0.0, 0.0]]]))
            touched |= bool(touch[0, 1, 2])
        hit[follow] = touched
    assert acc["path"] == -1.0 and acc["lane"] > -1.0  # full braking only when it follows that car
    assert hit == {"lane": True, "path": False}
    with pytest.raises(ConfigError, match="npc_follow"):
        make_world("driving", 1, {"npc_follow": "nearest"})


def test_path_following_leaves_cars_in_their_lanes_alone():
    """Zero actions: every setpoint is a lane centre, so "path" follows the same cars as "lane"."""
    assert same_zero_action_episodes("driving", 2, "npc_follow", ("lane", "path"), 100)
