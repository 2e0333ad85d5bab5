"""Speed of the core: batched env steps/s, ms per MADDPG update, one default FailMaker training.

    python benchmarks/bench_core.py            # all figures (about 3 minutes on 2 cores)
    python benchmarks/bench_core.py --skip-train

Prints one line per figure and, with --json FILE, writes them as JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import time

import numpy as np
import torch

from failmaker.config import TrainConfig
from failmaker.envs import make_world
from failmaker.players import load_player
from failmaker.train import Trainer


def env_steps_per_s(batch: int, npcs: int = 1, seconds: float = 2.0) -> dict[str, float]:
    """Env steps/s counting each copy: world.step alone, and a full simulation step
    (observations, the player's rule, the step), as in a rollout."""
    world = make_world("particle", npcs, batch=batch)
    player = load_player(None)
    rng = np.random.default_rng(0)
    init = world.sample_initial_states(rng, batch)
    a = rng.uniform(-1, 1, size=(batch, npcs, 2))
    out = {}
    for label in ("step", "full"):
        world.reset(init)
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            for _ in range(25):
                if label == "full":
                    world.npc_obs()
                    a0 = player.act_batch(world.player_obs())
                else:
                    a0 = a[:, 0]
                world.step(a0, a)
            n += 25
        out[label] = n * batch / (time.perf_counter() - start)
    return out


def update_ms(npcs: int = 3, batch_size: int = 1024, threads: int = 1, reps: int = 60) -> float:
    torch.set_num_threads(threads)
    t = Trainer(TrainConfig(npcs=npcs, batch_size=batch_size, episodes=10**6), None, progress=False)
    while len(t.buffer) < 4 * batch_size:
        t.run_round(32)
    batch = t.sample()
    for _ in range(5):
        t.agent.update(batch)
    times = []
    for _ in range(reps):
        s = time.perf_counter()
        t.agent.update(batch)
        times.append(time.perf_counter() - s)
    return 1e3 * float(np.median(times))


def default_training(npcs: int = 1, seed: int = 0) -> dict[str, float]:
    """Wall time of one default FailMaker training and the test player failure % it reaches."""
    from failmaker.evaluate import Run, metrics, run_test_episodes

    torch.set_num_threads(1)
    cfg = TrainConfig(npcs=npcs, seed=seed)
    t = Trainer(cfg, None, progress=False)
    start = time.perf_counter()
    reached = None
    while t.episode < cfg.episodes:
        t.run_round(cfg.parallel_episodes)
        if reached is None and t.episode >= 100 and t.recent_rates()[0] >= 90:
            reached = time.perf_counter() - start
    wall = time.perf_counter() - start
    m = metrics(run_test_episodes(Run(None, cfg, t.world, t.player, t.agent, t.episode), 1000), t.world.cfg.horizon)
    return {"wall_s": wall, "first_90pct_last100_s": reached, "test_player_failure_pct": m["player_failure_pct"],
            "test_npc_failure_pct": max(m["npc_failure_pct"]), "episodes": cfg.episodes}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-train", action="store_true")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    res: dict = {"date": dt.datetime.now().isoformat(timespec="seconds"),
                 "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}"}
    print(f"# {res['date']}  {res['machine']}")
    torch.set_num_threads(1)
    for b in (1, 64, 1024):
        r = env_steps_per_s(b)
        res[f"env_steps_per_s_B{b}"] = r
        print(f"particle N=1 env steps/s at B={b:5d}: world.step {r['step']:12,.0f}   full step (obs + player + step) {r['full']:12,.0f}")
    r = env_steps_per_s(1024, npcs=3)
    res["env_steps_per_s_B1024_N3"] = r
    print(f"particle N=3 env steps/s at B= 1024: world.step {r['step']:12,.0f}   full step (obs + player + step) {r['full']:12,.0f}")
    for th in (1, 2):
        ms = update_ms(threads=th)
        res[f"update_ms_N3_S1024_threads{th}"] = ms
        print(f"MADDPG update, N=3, batch 1024, {th} torch thread(s): {ms:6.2f} ms")
    torch.set_num_threads(1)
    if not args.skip_train:
        r = default_training()
        res["failmaker_n1_training"] = r
        first = f"{r['first_90pct_last100_s']:.0f} s" if r["first_90pct_last100_s"] else "never"
        print(f"default FailMaker N=1 training ({r['episodes']} episodes, seed 0, 1 thread): {r['wall_s']:.0f} s; "
              f"training curve first at >= 90% after {first}; test player failure {r['test_player_failure_pct']:.1f}%, "
              f"NPC {r['test_npc_failure_pct']:.1f}%")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
