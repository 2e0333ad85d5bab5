"""The PettingZoo adapter on a highway-env scene: env steps/s and the price of CI re-runs.

    python benchmarks/pettingzoo_adapter.py          # about 1-2 minutes on 2 cores
    python benchmarks/pettingzoo_adapter.py --quick  # tiny sizes: checks that it still runs

1. Env steps/s of `--world highway-intersection` (N = 2, failmaker/envs/highway/scenes.py) through
   the adapter (failmaker/envs/pettingzoo/world.py), B copies, in-process and with
   `--world-opt env_workers=W` for W = 1, 2, 8: full rollouts with random NPC actions (the same
   episodes for every W), the configurations interleaved in each repeat, median of the repeats.
   An env step is one copy stepped once (copies that ended are not counted). Worker processes
   are started before timing.
2. The price of CI: `failmaker.algo.credit.identify_contributors` (K = 2, replay mode) on the
   failed episodes of a rollout, relative to the time of that rollout, in-process and with workers.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
from importlib.metadata import version

import numpy as np

from failmaker.algo.credit import identify_contributors
from failmaker.envs import make_world
from failmaker.envs.rollout import replay_policy, rollout
from failmaker.players import load_player

WORLD = "highway-intersection"
N = 2


def make(workers: int):
    return make_world(WORLD, N, {"env_workers": workers}) if workers else make_world(WORLD, N)


def episodes(world, B: int, seed: int):
    """Initial states and random NPC actions of B episodes (the same for every world built alike)."""
    rng = np.random.default_rng(seed)
    init = world.sample_initial_states(rng, B)
    acts = rng.uniform(-1, 1, size=(B, world.cfg.horizon, N, world.action_dim))
    return init, acts


def timed_rollout(world, player, init, acts):
    start = time.perf_counter()
    ep = rollout(world, player, init, replay_policy(acts))
    return time.perf_counter() - start, ep


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="tiny sizes: checks that the script still runs")
    q = ap.parse_args().quick
    B, reps, workers = (4, 1, (0, 2)) if q else (16, 3, (0, 1, 2, 8))
    print(
        f"# {dt.datetime.now().isoformat(timespec='seconds')}  {platform.machine()}, {os.cpu_count()} cores, "
        f"highway-env {version('highway-env')}, pettingzoo {version('pettingzoo')}"
        f"{'  (--quick: tiny sizes, figures meaningless)' if q else ''}"
    )
    print(f"# {WORLD} N={N}, B={B} copies, {reps} repeats (median), random NPC actions")
    player = load_player(None, WORLD)
    worlds = {w: make(w) for w in workers}
    for w, world in worlds.items():  # start the workers and every copy before timing
        init, acts = episodes(world, B, seed=99)
        rollout(world, player, init, replay_policy(acts))
    sps: dict[int, list[float]] = {w: [] for w in workers}
    times: dict[int, list[float]] = {w: [] for w in workers}
    last = {}
    for rep in range(reps):
        for w, world in worlds.items():  # interleaved: each repeat runs every configuration once
            init, acts = episodes(world, B, seed=rep)
            t, ep = timed_rollout(world, player, init, acts)
            times[w].append(t)
            sps[w].append(int(ep.active.sum()) / t)
            last[w] = (ep, t)
    base = float(np.median(sps[0]))
    print(f"{'stepping':<16} {'env steps/s':>12} {'rollout s':>10} {'vs in-process':>14}")
    for w in workers:
        med = float(np.median(sps[w]))
        label = "in-process" if w == 0 else f"env_workers={w}"
        print(f"{label:<16} {med:>12.0f} {float(np.median(times[w])):>10.2f} {med / base:>13.2f}x")
    print(f"{'CI (K=2)':<16} {'failed eps':>12} {'re-runs':>10} {'CI s':>8} {'rollout s':>10} {'CI / rollout':>13}")
    for w in (0, max(workers)):
        world = worlds[w]
        ep, t_roll = last[w]
        failed = ep.select(np.nonzero(ep.player_failed)[0])
        F = failed.player_fail_step.shape[0]
        if F == 0:
            print(f"{'in-process' if w == 0 else f'env_workers={w}':<16} no failed episode in this rollout")
            continue
        ci = []
        for _ in range(reps):
            start = time.perf_counter()
            classes = identify_contributors(world, player, failed, K=2)
            ci.append(time.perf_counter() - start)
        reruns = F * N + int((classes == 2).all(axis=1).sum())  # level 1: each NPC alone; level 2: the pair
        med = float(np.median(ci))
        label = "in-process" if w == 0 else f"env_workers={w}"
        print(f"{label:<16} {F:>12} {reruns:>10} {med:>8.2f} {t_roll:>10.2f} {med / t_roll:>12.2f}x")
    for world in worlds.values():
        world.close()


if __name__ == "__main__":
    main()
