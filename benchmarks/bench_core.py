"""Speed of the core: env steps/s, the MADDPG update in fp32 and bf16, default trainings.

    python benchmarks/bench_core.py               # all figures (about 15 minutes on 2 cores)
    python benchmarks/bench_core.py --skip-train  # env and update figures only (about 1 minute)
    python benchmarks/bench_core.py --quick       # every code path at a tiny size (the test suite runs it)

Every ratio is measured side by side in this one process: the two sides alternate, and each
figure is a median. Prints one line per figure and, with --json FILE, writes them as JSON.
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

from failmaker.config.hardware import describe
from failmaker.envs import make_world
from failmaker.players import load_player
from failmaker.training.pipeline import train_run
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer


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


def update_ms(world: str, npcs: int, batch_size: int = 1024, reps: int = 40) -> dict[str, float]:
    """Median ms of one MADDPG update in fp32 and in bf16 on the same minibatch, the two
    alternating call by call so that both see the same machine."""
    t = Trainer(
        make_config(world=world, npcs=npcs, batch_size=batch_size, episodes=10**6, precision="fp32", warm_start=""),
        None,
        progress=False,
    )
    while len(t.buffer) < 4 * batch_size:
        t.run_round(32)
    batch = t.sample()
    times: dict[str, list[float]] = {"fp32": [], "bf16": []}
    for k in range(reps + 3):
        for prec in ("fp32", "bf16"):
            t.agent.precision = prec
            s = time.perf_counter()
            t.agent.update(batch)
            if k >= 3:  # warm-up calls
                times[prec].append(time.perf_counter() - s)
    out = {p: 1e3 * float(np.median(v)) for p, v in times.items()}
    out["ratio"] = out["fp32"] / out["bf16"]
    return out


def training(world: str, npcs: int, precision: str, episodes: int | None = None, seed: int = 0) -> dict:
    """Wall time of one default FailMaker training and the test failure % it reaches."""
    from failmaker.evaluation.evaluate import Run, metrics, run_test_episodes

    # the training loop of one run, started cold (a default driving run with N >= 2 first trains its
    # N = 1 source; one with N = 1 its two restarts)
    cfg = make_config(
        world=world,
        npcs=npcs,
        seed=seed,
        precision=precision,
        warm_start="",
        restarts=1,
        **({"episodes": episodes} if episodes else {}),
    )
    t = Trainer(cfg, None, progress=False)
    start = time.perf_counter()
    train_run(t)
    wall = time.perf_counter() - start
    run = Run(None, cfg, t.world, t.player, t.agent, t.episode)
    m = metrics(run_test_episodes(run, 1000 if episodes is None else 50), t.world.cfg.horizon)
    return {
        "episodes": cfg.budget.episodes,
        "precision": cfg.hardware.precision,
        "wall_s": wall,
        "updates": t.updates,
        "test_player_failure_pct": m["player_failure_pct"],
        "test_npc_failure_pct": max(m["npc_failure_pct"]),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-train", action="store_true", help="no default trainings")
    ap.add_argument("--quick", action="store_true", help="tiny sizes: checks that every figure still runs")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    q = args.quick
    res: dict = {
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, {describe()}",
    }
    print(f"# {res['date']}  {res['machine']}{'  (--quick: tiny sizes, figures meaningless)' if q else ''}")
    torch.set_num_threads(1)
    secs = 0.1 if q else 2.0
    for b in (64,) if q else (1, 64, 1024):
        r = env_steps_per_s(b, seconds=secs)
        res[f"env_steps_per_s_B{b}"] = r
        print(
            f"particle N=1 env steps/s at B={b:5d}: world.step {r['step']:12,.0f}   full step (obs + player + step) "
            f"{r['full']:12,.0f}"
        )
    b = 64 if q else 1024
    r = env_steps_per_s(b, npcs=3, seconds=secs)
    res[f"env_steps_per_s_B{b}_N3"] = r
    print(
        f"particle N=3 env steps/s at B={b:5d}: world.step {r['step']:12,.0f}   full step (obs + player + step) "
        f"{r['full']:12,.0f}"
    )
    bs, reps = (64, 2) if q else (1024, 40)
    for threads in (1,) if q else (1, 2):
        torch.set_num_threads(threads)
        for world, n, nets in (("particle", 3, "2 x 64"), ("driving", 2, "3 x 256")):
            u = update_ms(world, n, bs, reps)
            res[f"update_ms_{world}_N{n}_threads{threads}"] = u
            print(
                f"MADDPG update, {world} N={n} ({nets}), batch {bs}, {threads} thread(s): fp32 {u['fp32']:6.2f} ms | "
                f"bf16 {u['bf16']:6.2f} ms | ratio {u['ratio']:.2f}x"
            )
    torch.set_num_threads(1)
    if args.skip_train:
        return _dump(args.json, res)
    eps = 64 if q else None
    r = training("particle", 1, "auto", episodes=eps)
    res["failmaker_particle_n1_training"] = r
    print(
        f"default FailMaker particle N=1 training ({r['episodes']} episodes, seed 0, 1 thread, {r['precision']}): "
        f"{r['wall_s']:.0f} s; test player failure {r['test_player_failure_pct']:.1f}%, NPC "
        f"{r['test_npc_failure_pct']:.1f}%"
    )
    pair = {p: training("driving", 2, p, episodes=eps) for p in ("fp32", "auto")}
    res["failmaker_driving_n2_training"] = pair
    for p, r in pair.items():
        print(
            f"default FailMaker driving N=2 training ({r['episodes']} episodes, seed 0, 1 thread, --precision {p} -> "
            f"{r['precision']}): {r['wall_s']:.0f} s; test player failure {r['test_player_failure_pct']:.1f}%, "
            f"NPC {r['test_npc_failure_pct']:.1f}%"
        )
    print(f"driving N=2 training, fp32 / auto wall time: ratio {pair['fp32']['wall_s'] / pair['auto']['wall_s']:.2f}x")
    _dump(args.json, res)


def _dump(path: str | None, res: dict) -> None:
    if path:
        with open(path, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
