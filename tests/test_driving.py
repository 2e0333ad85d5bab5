"""The driving world: checked against highway-env's own road, vehicle and collision code."""

import math
import subprocess
import sys
from pathlib import Path

import highway_env  # noqa: F401,E402  (a core dependency: no skip)
import numpy as np
import pytest

from failmaker.algo.credit import identify_contributors
from failmaker.envs import make_world
from failmaker.envs.driving.road import (
    CAR_LENGTH,
    CAR_WIDTH,
    DEFAULT_REFERENCE,
    Road,
    careful_reference,
    highway_network,
    load_reference,
    rectangles_intersect,
)
from failmaker.envs.driving.world import DrivingConfig, DrivingWorld
from failmaker.envs.rollout import replay_policy, rollout
from failmaker.errors import ConfigError
from failmaker.evaluation.scenarios import player_failure
from failmaker.parallel_env import make_env
from failmaker.players import load_player
from tests.driving_helpers import lane_keeper, place, scene, squeezer


def test_road_frame_matches_highway_env_lanes():
    road = Road(DrivingConfig())
    net, rocks = highway_network(road)
    rng = np.random.default_rng(0)
    for k, g in enumerate(road.segments):
        for lane, off in enumerate((2.0, -2.0)):
            L = net.get_lane((f"n{k}", f"n{k + 1}", lane))
            for _ in range(20):
                s_loc, dd = rng.uniform(0.5, g.length - 0.5), rng.uniform(-1.5, 1.5)
                x, y, _ = g.point(np.float64(s_loc), np.float64(off + dd))
                ls, ld = L.local_coordinates(np.array([x, y]))
                assert ld == pytest.approx(dd, abs=1e-9)
                assert ls == pytest.approx(s_loc * (1 - g.kappa * off), abs=1e-9)  # a lane's own arc length
                s, d, h, kappa = road.frame(np.array([x]), np.array([y]))
                assert s[0] == pytest.approx(g.s0 + s_loc, abs=1e-9) and d[0] == pytest.approx(off + dd, abs=1e-9)
                assert h[0] == pytest.approx(L.heading_at(ls), abs=1e-9)
    assert len(rocks) == road.rock_s.size
    assert all(np.allclose(r.position, (x, y)) for r, x, y in zip(rocks, road.rock_x, road.rock_y))
    assert len(DrivingConfig().road) >= 5 and sum(p[0] == "curve" for p in DrivingConfig().road) >= 2


def test_kinematics_are_highway_env_vehicle_step():
    from highway_env.vehicle.kinematics import Vehicle

    w = DrivingWorld(DrivingConfig(npcs=1))
    init = place(w, [(150.0, -2.0, 12.0), (0.0, 2.0, 0.0)])  # on the 50 m straight between the curves
    w.reset(init, np.array([[True, False]]))
    v = Vehicle(None, np.array([init["x"][0, 0], init["y"][0, 0]]), heading=float(init["heading"][0, 0]), speed=12.0)
    rng = np.random.default_rng(1)
    for _ in range(6):
        a = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-0.03, 0.03)])  # stays on the road
        v.action = {"acceleration": a[0] * w.cfg.player_accel, "steering": a[1] * w.cfg.player_steer}
        for _ in range(w.cfg.substeps):
            v.step(w.cfg.dt / w.cfg.substeps)
        w.step(a[None], np.zeros((1, 1, 2)))
        assert w.x[0, 0] == pytest.approx(v.position[0], abs=1e-9)
        assert w.y[0, 0] == pytest.approx(v.position[1], abs=1e-9)
        assert w.heading[0, 0] == pytest.approx(v.heading, abs=1e-12)
        assert w.speed[0, 0] == pytest.approx(v.speed, abs=1e-12)
    assert not w.crashed[0, 0]


def test_rectangle_test_is_highway_env_polygon_test():
    from highway_env.utils import are_polygons_intersecting
    from highway_env.vehicle.kinematics import Vehicle

    rng = np.random.default_rng(2)
    agree = 0
    hits = 0
    for _ in range(400):
        a = Vehicle(None, rng.uniform(-3, 3, size=2), heading=rng.uniform(-np.pi, np.pi))
        b = Vehicle(None, rng.uniform(-3, 3, size=2), heading=rng.uniform(-np.pi, np.pi))
        want = are_polygons_intersecting(a.polygon(), b.polygon(), np.zeros(2), np.zeros(2))[0]
        got = rectangles_intersect(
            np.array(a.position[0]),
            np.array(a.position[1]),
            np.array(a.heading),
            CAR_LENGTH,
            CAR_WIDTH,
            np.array(b.position[0]),
            np.array(b.position[1]),
            np.array(b.heading),
            CAR_LENGTH,
            CAR_WIDTH,
        )
        agree += bool(got) == bool(want)
        hits += bool(want)
    assert agree == 400 and 50 < hits < 350


def test_player_alone_tracks_the_reference_and_arrives_on_time():
    w, _, ep = scene(
        1,
        [(30.0, -2.0, 15.0), (0.0, 2.0, 0.0)],
        lambda w: lambda o, t: np.zeros((1, 1, 2)),
        present=np.array([[True, False]]),
    )
    assert not ep.player_failed[0]
    steps = int(ep.length[0])
    assert steps * w.cfg.dt <= 1.05 * w.reference.duration + w.cfg.dt  # on time: the reference's trip
    s, d, _, _ = w.road.frame(ep.px[0, 4:steps, 0], ep.py[0, 4:steps, 0])
    err = np.abs(d - w.reference.along(s)[0])
    assert err.max() < 0.4 and err.mean() < 0.15  # the slip-angle feed-forward keeps it near the line in curves


@pytest.mark.parametrize("npcs", [1, 2, 3])
def test_any_number_of_npcs_and_pettingzoo_api(npcs):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(make_env("driving", npcs), num_cycles=30)
    w = make_world("driving", npcs)
    init = w.sample_initial_states(np.random.default_rng(0), 5)
    ep = rollout(w, load_player(None, "driving"), init, lambda o, t: np.zeros(o.shape[:2] + (2,)))
    assert ep.obs.shape[2:] == (npcs, w.npc_obs_dim) and ep.heading is not None


def test_failure_types_are_detected():
    # rock: the player placed against a rock
    w = DrivingWorld(DrivingConfig(npcs=1))
    k = 3
    init = place(w, [(w.road.rock_s[k], -3.5, 5.0), (0.0, 2.0, 0.0)])
    w.reset(init, np.array([[True, False]]))
    _, touch, hit = w.step(np.zeros((1, 2)), np.zeros((1, 1, 2)))
    assert hit[0, 0] == 1
    # off road: beyond the left edge (no rocks there), or between two rocks on the right
    for d, s in ((4.5, 60.0), (-4.6, w.road.rock_s[k] + w.cfg.rock_spacing / 2)):
        init = place(w, [(s, d, 0.0), (0.0, 2.0, 0.0)])
        w.reset(init, np.array([[True, False]]))
        _, _, hit = w.step(np.zeros((1, 2)), np.zeros((1, 1, 2)))
        assert hit[0, 0] == 2
    # NPC: a stopped car just ahead in the player's lane; both cars fail
    _, _, ep = scene(1, [(30.0, -2.0, 15.0), (36.0, -2.0, 0.0)], lambda w: lambda o, t: np.zeros((1, 1, 2)))
    assert player_failure(ep, 0) == (0, "npc") and ep.npc_failed[0, 0]
    # late: a slow car ahead that the player will not pass
    w, _, ep = scene(1, [(30.0, -2.0, 15.0), (45.0, -2.0, 6.0)], lambda w: lane_keeper(w, 6.0))
    assert player_failure(ep, 0) == (w.late_step - 1, "late") and not ep.npc_failed[0, 0]
    # the squeeze: an NPC alongside pushes the player's keep-away onto the rocks, untouched itself
    _, _, ep = scene(1, [(30.0, -2.0, 15.0), (30.0, 0.8, 15.0)], lambda w: squeezer(w))
    step, kind = player_failure(ep, 0)
    assert kind in ("rock", "offroad") and not ep.npc_failed[0, 0]


def test_ci_rerun_without_a_bystander_gives_the_identical_player_trajectory():
    cars = [(30.0, -2.0, 15.0), (30.0, 0.8, 15.0), (70.0, 2.0, 15.0)]  # squeezer + a car far ahead
    w, player, ep = scene(2, cars, lambda w: squeezer(w, others=lane_keeper(w, 15.0, 2.0)))
    assert ep.player_failed[0] and not ep.npc_failed[0].any()
    assert ep.dist[0, : ep.length[0], 1].min() * w.cfg.distance_scale > 20  # NPC 2 never came near
    alone = rollout(
        w, player, ep.init, replay_policy(ep.act), present=np.array([[True, True, False]]), horizon=ep.length
    )
    n = int(ep.length[0]) + 1
    assert np.array_equal(alone.px[0, :n, :2], ep.px[0, :n, :2]) and np.array_equal(
        alone.py[0, :n, :2], ep.py[0, :n, :2]
    )
    assert alone.player_fail_step[0] == ep.player_fail_step[0]
    assert identify_contributors(w, player, ep, K=2).tolist() == [[1, 0]]


def test_same_seed_same_episodes_and_batch_independence():
    w = make_world("driving", 2)
    p = load_player(None, "driving")
    init = w.sample_initial_states(np.random.default_rng(5), 6)
    init2 = w.sample_initial_states(np.random.default_rng(5), 6)
    assert all(np.array_equal(init[k], init2[k]) for k in init)
    acts = np.random.default_rng(6).uniform(-1, 1, size=(6, w.cfg.horizon, 2, 2))
    a = rollout(w, p, init, replay_policy(acts))
    b = rollout(w, p, {k: v[3:4] for k, v in init.items()}, replay_policy(acts[3:4]))
    assert np.array_equal(a.px[3], b.px[0]) and np.array_equal(a.hit[3], b.hit[0])
    c = rollout(w, p, init, replay_policy(acts))
    assert np.array_equal(a.px, c.px) and np.array_equal(a.r_hat, c.r_hat)


def test_highway_env_vehicle_class_as_player():
    w, _, ep = scene(
        1,
        [(30.0, -2.0, 15.0), (0.0, 2.0, 0.0)],
        lambda w: lambda o, t: np.zeros((1, 1, 2)),
        player="highway_env.vehicle.behavior:IDMVehicle",
        present=np.array([[True, False]]),
    )
    assert not ep.player_failed[0] and ep.length[0] < w.cfg.horizon  # it arrived
    # IDM brakes behind a slow car (and keeps its lane: lane changes are off)
    w, _, ep = scene(
        1,
        [(30.0, -2.0, 15.0), (55.0, -2.0, 6.0)],
        lambda w: lane_keeper(w, 6.0),
        player="highway_env.vehicle.behavior:IDMVehicle",
    )
    assert not (ep.touch[0, :, 0].any())


@pytest.mark.parametrize("vehicle", ["IDMVehicle", "AggressiveVehicle"])
def test_highway_player_fast_path_drives_exactly_as_highway_envs_own_objects(vehicle):
    # the adapter's pruned lane search, rock index and lazily looked-up NPC lanes must not change one action
    world = make_world("driving", 2, batch=8)
    init = world.sample_initial_states(np.random.default_rng(5), 8)
    runs = []
    for fast in (True, False):
        player = load_player(f"highway_env.vehicle.behavior:{vehicle}", "driving")
        player.impl.fast = fast
        rng = np.random.default_rng(1)
        runs.append(
            rollout(world, player, init, lambda o, t: rng.uniform(-0.6, 0.6, size=o.shape[:2] + (2,)), horizon=30)
        )
    fast, plain = runs
    assert np.array_equal(fast.obs0, plain.obs0) and np.array_equal(fast.obs, plain.obs)
    assert np.array_equal(fast.player_fail_step, plain.player_fail_step)
    assert np.abs(np.diff(fast.obs0[:, :, 4], axis=1)).max() > 0.5  # the player's speed changed: it did act


@pytest.mark.parametrize("step", [1.0, 25.0])  # the default sampling, and one so coarse that the slack matters
def test_pruned_lane_search_finds_highway_envs_closest_lane(step):
    from failmaker.players.highway import _fast_classes

    net, _ = make_world("driving", 1).highway_road()
    pruned = type("Coarse", (_fast_classes()[0],), {"STEP": step}).of(net)
    assert pruned is not net
    lanes = net.lanes_list()
    rng = np.random.default_rng(0)
    for k in range(3000):
        lane = lanes[rng.integers(len(lanes))]
        s = rng.uniform(-20, lane.length + 20)
        p = lane.position(s, rng.uniform(-8, 8)) if k % 10 else rng.uniform(-50, 250, size=2)
        if k % 7 == 0:
            p = lane.position(lane.length, rng.choice([-2.0, 2.0]))  # a lane's end: a tie between two lanes
        h = None if k % 5 == 0 else float(lane.heading_at(s) + rng.normal(0, 0.5))
        assert pruned.get_closest_lane_index(p, h) == net.get_closest_lane_index(p, h)


def test_rock_index_finds_the_same_neighbours_as_highway_envs_search():
    # the driving world keeps its rocks off the lanes, so put rocks (two at the same spot: a tie) on them here
    from highway_env.road.road import Road as HighwayRoad
    from highway_env.vehicle.kinematics import Vehicle
    from highway_env.vehicle.objects import Obstacle

    from failmaker.players.highway import _fast_classes

    _, rock_road, observed = _fast_classes()
    net, _ = make_world("driving", 1).highway_road()
    lanes = list(net.lanes_dict())
    rng = np.random.default_rng(0)
    rocks = []
    for index in rng.choice(len(lanes), 40):
        lane = net.get_lane(lanes[index])
        rocks.append(Obstacle(None, lane.position(rng.uniform(0, lane.length), rng.uniform(-2.5, 2.5))))
    rocks.append(Obstacle(None, rocks[0].position.copy()))
    fast, plain = rock_road(network=net, road_objects=rocks), HighwayRoad(network=net, road_objects=rocks)
    found = 0
    for _ in range(300):
        lane = net.get_lane(lanes[rng.integers(len(lanes))])
        cars = [lane.position(rng.uniform(0, lane.length), rng.uniform(-2, 2)) for _ in range(3)]
        for road, cls in ((fast, observed), (plain, Vehicle)):
            road.vehicles = [cls(road, p, heading=0.0, speed=10.0) for p in cars]
        for index in [None, *lanes]:
            got = fast.neighbour_vehicles(fast.vehicles[0], index)
            want = plain.neighbour_vehicles(plain.vehicles[0], index)
            for g, w in zip(got, want):
                assert (g is None) == (w is None)
                if w is not None:
                    assert np.array_equal(g.position, w.position)
                    if isinstance(w, Obstacle):  # the same rock objects: ties must break as highway-env's do
                        assert g is w
                        found += 1
    assert found > 100  # rocks were found as neighbours, not only cars


def test_reference_file_is_the_scripts_output_and_bad_files_are_named(tmp_path):
    out = tmp_path / "ref.csv"
    subprocess.run(
        [sys.executable, "tools/make_reference.py", "-o", str(out)],
        check=True,
        cwd=Path(__file__).resolve().parent.parent,
        capture_output=True,
    )
    assert out.read_text() == DEFAULT_REFERENCE.read_text()
    road = Road(DrivingConfig())
    ref = load_reference(out, road)
    assert ref.duration > 20 and np.allclose(ref.d, -2.0, atol=1e-3)
    assert len(careful_reference(road)) == len(ref.t)
    bad = tmp_path / "bad.csv"
    for text, match in [
        ("a,b\n1,2\n", "columns"),
        ("t,x,y,yaw,speed\n0,30,-2,0,15\n0,31,-2,0,15\n", "increase"),
        ("t,x,y,yaw,speed\n0,30,-2,0,15\n1,20,-2,0,15\n", "forward"),
        ("t,x,y,yaw,speed\n0,30,-2,0,x\n1,31,-2,0,15\n", "not a number"),
        ("t,x,y,yaw,speed\n0,30,-9,0,15\n1,31,-9,0,15\n", "leaves the road"),
    ]:
        bad.write_text(text)
        with pytest.raises(ConfigError, match=match):
            DrivingWorld(DrivingConfig(reference=str(bad)))
    with pytest.raises(ConfigError, match="not found"):
        DrivingWorld(DrivingConfig(reference=str(tmp_path / "missing.csv")))
    with pytest.raises(ConfigError, match="unknown driving world option"):
        make_world("driving", 1, {"lanes": 3})
    with pytest.raises(ConfigError, match="road piece"):
        DrivingConfig(road=[["zigzag", 3]])


def test_world_defaults_follow_the_paper():
    from failmaker.errors import PlayerError
    from failmaker.training.setup import make_config

    d, p = make_config(world="driving", npcs=2), make_config()
    assert d.learner.hidden == (256, 256, 256) and p.learner.hidden == (64, 64)  # paper §5.2 / §5.1
    assert d.algo.K == 2 and d.budget.episodes == 5000 and p.budget.episodes == 15000  # driving: docs/driving.md#budget
    assert make_config(world="driving", hidden=(32,)).learner.hidden == (32,)
    w = make_world("driving", 1)
    with pytest.raises(PlayerError, match="only in a world with a highway-env road"):
        rollout(
            make_world("particle", 1),
            load_player("highway_env.vehicle.behavior:IDMVehicle", "particle"),
            make_world("particle", 1).sample_initial_states(np.random.default_rng(0), 1),
            lambda o, t: np.zeros((1, 1, 2)),
        )
    assert w.cfg.horizon == w.late_step == math.ceil(1.5 * w.reference.duration / w.cfg.dt - 1e-9)


def test_cli_train_uses_the_worlds_budget(monkeypatch, tmp_path):
    from typer.testing import CliRunner

    from failmaker.cli import commands as cli
    from failmaker.training import pipeline
    from failmaker.training.trainer import Trainer

    seen = {}

    def fake_train(trainer, workers=1):
        seen["cfg"] = trainer.cfg
        trainer.episode = 0

    monkeypatch.setattr(pipeline, "train_run", fake_train)
    monkeypatch.setattr(Trainer, "recent_rates", lambda self: (0.0, 0.0))
    res = CliRunner().invoke(cli.app, ["train", "--world", "driving", "--npcs", "2", "--out", str(tmp_path / "r")])
    assert res.exit_code == 0, res.output
    assert seen["cfg"].budget.episodes == 5000 and seen["cfg"].learner.hidden == (256, 256, 256)
