"""Speed of the driving world: env steps/s (player + 2 NPCs + rocks), highway-env's own
objects on the same scene for comparison, and one default FailMaker N=2 training.

    python benchmarks/bench_driving.py               # all figures (the training takes minutes)
    python benchmarks/bench_driving.py --skip-train
    python benchmarks/bench_driving.py --quick       # tiny sizes (the test suite runs it)

An env step is one decision (dt = 0.5 s, 5 simulation substeps) of one copy of the world,
counting the observations and the player's rule, as in a rollout.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import time

import numpy as np
import torch

from failmaker.envs import make_world
from failmaker.players import load_player
from failmaker.training.pipeline import train_run
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer


def world_steps_per_s(batch: int, npcs: int = 2, seconds: float = 3.0) -> float:
    world = make_world("driving", npcs, batch=batch)
    player = load_player(None, "driving")
    init = world.sample_initial_states(np.random.default_rng(0), batch)
    rng = np.random.default_rng(1)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        world.reset(init)
        for _ in range(40):  # stay on the road: gentle random NPC actions
            world.npc_obs()
            world.step(player.act_batch(world.player_obs()), rng.uniform(-0.2, 0.2, size=(batch, npcs, 2)))
            n += batch
    return n / (time.perf_counter() - start)


def highway_env_steps_per_s(npcs: int = 2, seconds: float = 3.0) -> float:
    """The same scene with highway-env's Road, Vehicles and Obstacles (collisions checked by
    highway-env), one copy; the player's actions come from the batched world's rule."""
    from highway_env.road.road import Road
    from highway_env.vehicle.kinematics import Vehicle

    from failmaker.envs.driving.road import highway_network

    world = make_world("driving", npcs, batch=1)
    player = load_player(None, "driving")
    init = world.sample_initial_states(np.random.default_rng(0), 1)
    net, rocks = highway_network(world.road)
    rng = np.random.default_rng(1)
    n, start = 0, time.perf_counter()
    sub = world.cfg.dt / world.cfg.substeps
    while time.perf_counter() - start < seconds:
        world.reset(init)
        road = Road(network=net, vehicles=[], road_objects=rocks, np_random=np.random.RandomState(0))
        cars = [
            Vehicle(
                road,
                np.array([init["x"][0, j], init["y"][0, j]]),
                heading=float(init["heading"][0, j]),
                speed=float(init["speed"][0, j]),
            )
            for j in range(npcs + 1)
        ]
        road.vehicles = cars
        for _ in range(40):
            a0 = player.act_batch(world.player_obs())[0]  # the rule's cost is part of an env step
            a = rng.uniform(-0.2, 0.2, size=(npcs, 2))
            acts = [a0, *a]
            for c, u, (acc, st) in zip(cars, acts, [(5.0, np.pi / 4)] + [(4.0, 0.25)] * npcs):
                c.action = {"acceleration": u[0] * acc, "steering": u[1] * st}
            for _ in range(world.cfg.substeps):
                road.step(sub)
            n += 1
    return n / (time.perf_counter() - start)


def highway_player_steps_per_s(fast: bool, batch: int = 32, seconds: float = 3.0) -> float:
    """Env steps/s of N=1 rollouts with highway-env's IDMVehicle as the player, through the adapter's
    pruned closest-lane search, indexed rocks and lazily looked-up NPC lanes (fast) or highway-env's own
    Road and Vehicle."""
    from failmaker.envs.rollout import rollout

    world = make_world("driving", 1, batch=batch)
    player = load_player("highway_env.vehicle.behavior:IDMVehicle", "driving")
    player.impl.fast = fast
    init = world.sample_initial_states(np.random.default_rng(0), batch)
    rng = np.random.default_rng(1)
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        ep = rollout(world, player, init, lambda o, t: rng.uniform(-0.2, 0.2, size=o.shape[:2] + (2,)))
        n += int(ep.length.sum())
    return n / (time.perf_counter() - start)


def training(npcs: int = 2, seed: int = 0, episodes: int = 0, precision: str = "auto") -> dict:
    cfg = make_config(
        world="driving",
        npcs=npcs,
        method="failmaker",
        seed=seed,
        episodes=episodes,
        precision=precision,
        warm_start="",
        restarts=1,
    )  # one run's training (a default N = 1 run is three)
    tr = Trainer(cfg, None, progress=False)
    start = time.perf_counter()
    train_run(tr)
    wall = time.perf_counter() - start
    return {
        "episodes": cfg.budget.episodes,
        "wall_s": round(wall, 1),
        "updates": tr.updates,
        "precision": cfg.hardware.precision,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--quick", action="store_true", help="tiny sizes: checks that every figure still runs")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    q = args.quick
    torch.set_num_threads(1)
    res: dict = {
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": platform.processor() or platform.machine(),
    }
    print(
        f"# {res['date']}  {res['machine']}, 1 torch "
        f"thread{'  (--quick: tiny sizes, figures meaningless)' if q else ''}"
    )
    secs = 0.1 if q else 3.0
    for b in (1, 32) if q else (1, 32, 1024):
        res[f"world_steps_per_s_B{b}"] = v = world_steps_per_s(b, seconds=secs)
        print(f"driving N=2 env steps/s at B={b:5d}: {v:12,.0f}")
    res["highway_env_steps_per_s"] = v = highway_env_steps_per_s(seconds=secs)
    print(f"driving N=2 env steps/s with highway-env's own objects (one copy): {v:12,.0f}")
    for fast in (False, True):
        res[f"idm_player_steps_per_s_{'fast' if fast else 'plain'}"] = v = highway_player_steps_per_s(
            fast, seconds=secs
        )
        how = "pruned lane search, indexed rocks, lazy NPC lanes" if fast else "highway-env's own objects"
        print(f"driving N=1 env steps/s, IDMVehicle player ({how}): {v:10,.0f}")
    res["idm_player_speedup"] = r = res["idm_player_steps_per_s_fast"] / res["idm_player_steps_per_s_plain"]
    print(f"IDMVehicle player speed-up: {r:.2f}x")
    if not args.skip_train:
        res["training_n2"] = r = training(episodes=64 if q else 0)
        print(
            f"default FailMaker N=2 driving training ({r['episodes']} episodes, seed 0, 1 thread, {r['precision']}): "
            f"{r['wall_s']:.0f} s, {r['updates']} updates"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
