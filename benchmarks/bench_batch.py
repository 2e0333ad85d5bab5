"""What restarts and NPCs cost when runs train as one batch (training/batch.py, issue 54).

1. Bars: the wall time of R restarts trained as one batch against one restart alone, side by side
   in this process at one thread count: driving N=1 at R=3 (bar <= 1.6x) and particle N=1 at R=8
   (bar <= 2.5x), each at the world's default training options (validation included; confirmation
   and delivery are not training).
2. The cost table of docs/benchmarks.md: training seconds per episode for N = 1, 2, 3, 5, 8 NPCs and
   R = 1, 3, 8 restarts in one batch (particle world), and CI's seconds per failed episode against N.
3. Where a run's time goes (Trainer.profile) for the batch of the first bar.

    python benchmarks/bench_batch.py            # 1000 driving / 2000 particle episodes, table at 256
    python benchmarks/bench_batch.py --quick    # tiny sizes (the test suite runs it)
    python benchmarks/bench_batch.py --bars-only
"""

from __future__ import annotations

import argparse
import datetime as dt
import multiprocessing as mp
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import torch

from failmaker.algo.credit import identify_contributors
from failmaker.config.hardware import describe
from failmaker.envs.rollout import rollout
from failmaker.training.batch import train_batch
from failmaker.training.profile import PARTS, Profile
from failmaker.training.restarts import restart_config
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

PRECISION = "fp32"  # of the runs timed (--precision)


def batch_wall(world: str, npcs: int, restarts: int, episodes: int, profile: bool = False, **over) -> tuple:
    """Seconds to train `restarts` restarts of the default run as one batch; (seconds, profile)."""
    cfg = make_config(
        world=world,
        npcs=npcs,
        method="failmaker",
        seed=0,
        episodes=episodes,
        warm_start="",
        **{"precision": PRECISION, **over},
    )
    trainers = [Trainer(restart_config(cfg, k), None, progress=False) for k in range(restarts)]
    trainers[0].profile = Profile(enabled=profile)
    start = time.perf_counter()
    train_batch(trainers)
    return time.perf_counter() - start, trainers[0].profile


def _alone(world: str, k: int, episodes: int, over: dict) -> None:
    torch.set_num_threads(1)
    cfg = make_config(
        world=world,
        npcs=1,
        method="failmaker",
        seed=0,
        episodes=episodes,
        warm_start="",
        **{"precision": PRECISION, **over},
    )
    train_batch([Trainer(restart_config(cfg, k), None, progress=False)])


def processes_wall(world: str, restarts: int, episodes: int, **over) -> float:
    """The same restarts as separate processes, as many at once as there are cores, one thread each
    (a run's restarts with --workers = cores before batches)."""
    ctx = mp.get_context("spawn")
    start = time.perf_counter()
    with ProcessPoolExecutor(min(restarts, os.cpu_count() or 1), mp_context=ctx) as pool:
        over = {"precision": PRECISION, **over}  # (a spawned process reads the module's default)
        list(pool.map(_alone, [world] * restarts, range(restarts), [episodes] * restarts, [over] * restarts))
    return time.perf_counter() - start


def ratio_line(world: str, restarts: int, episodes: int, bar: float | None, **over) -> None:
    one, p1 = batch_wall(world, 1, 1, episodes, profile=True, **over)
    many, pr = batch_wall(world, 1, restarts, episodes, profile=True, **over)
    verdict = "" if bar is None else f" (bar <= {bar}x: {'meets' if many / one <= bar else 'misses'})"
    print(
        f"{world} N=1, {episodes} episodes: 1 restart {one:7.1f} s | {restarts} restarts in one batch "
        f"{many:7.1f} s | ratio {many / one:.2f}x{verdict}"
    )
    apart = processes_wall(world, restarts, episodes, **over)
    print(
        f"  the same {restarts} restarts as separate processes ({min(restarts, os.cpu_count() or 1)} at once, "
        f"1 thread each): {apart:7.1f} s | ratio to one restart {apart / one:.2f}x | batch / processes "
        f"{many / apart:.2f}x"
    )
    print(f"  {'part':<20} {'1 restart':>10} {f'{restarts} in a batch':>14} {'ratio':>7}")
    for part in PARTS:
        a, b = p1.seconds[part], pr.seconds[part]
        if a or b:
            print(f"  {part:<20} {a:9.2f}s {b:13.2f}s {b / a if a else float('nan'):6.2f}x")


def ci_cost(npcs: int, episodes: int) -> tuple[float, int]:
    """CI's seconds per failed episode of the default particle run's untrained policy (K of the world)."""
    cfg = make_config(npcs=npcs, method="failmaker", seed=0, episodes=episodes, warm_start="", precision="fp32")
    t = Trainer(cfg, None, False)
    init = t.world.sample_initial_states(np.random.default_rng(0), episodes)
    noise = t.exploration_noise(episodes, t.world.cfg.horizon)
    ep = rollout(t.world, t.player, init, lambda o, s: t.agent.act(o) + noise[:, s])
    failed = np.nonzero(ep.player_failed)[0]
    if failed.size == 0:
        return float("nan"), 0
    start = time.perf_counter()
    identify_contributors(
        t.world,
        t.player,
        ep.select(failed),
        t.cfg.algo.K,
        t.cfg.algo.ci_mode,
        actor=lambda o, _: t.agent.act(o),
        noise=noise[failed],
    )
    return (time.perf_counter() - start) / failed.size, int(failed.size)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (the test suite)")
    ap.add_argument("--bars-only", action="store_true")
    ap.add_argument("--precision", default="fp32", help="of the bars' runs (the issue's bars: fp32)")
    ap.add_argument("--driving-only", action="store_true", help="only the driving bar")
    args = ap.parse_args()
    global PRECISION
    PRECISION = args.precision
    q = args.quick
    print(
        f"# {dt.datetime.now().isoformat(timespec='seconds')}  {platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s); {describe()}; --precision {PRECISION}"
    )
    tiny = dict(hidden=(16, 16), batch_size=64, warmup=64, select_every=64, select_episodes=16) if q else {}
    if q:  # (the bars' sizes with tiny networks: the lines, not the figures)
        ratio_line("driving", 3, 64, None, **tiny)
        ratio_line("particle", 8, 64, None, **tiny)
    else:
        ratio_line("driving", 3, 1000, 1.6)
        if not args.driving_only:
            ratio_line("particle", 8, 2000, 2.5)
    if args.bars_only or args.driving_only:
        return
    episodes = 64 if q else 256
    print(f"\ntraining seconds per episode, particle world, {episodes} episodes a run (defaults; R runs in one batch)")
    print("| N \\ R | " + " | ".join(f"R={r}" for r in (1, 3, 8)) + " | R=8 per run against R=1 |")
    print("| ---: | ---: | ---: | ---: | ---: |")
    for n in (1, 2, 3, 5, 8) if not q else (1, 2):
        per = [batch_wall("particle", n, r, episodes, **tiny)[0] / episodes for r in (1, 3, 8)]
        print(f"| {n} | " + " | ".join(f"{p * 1000:.1f} ms" for p in per) + f" | {per[2] / 8 / per[0]:.2f}x |")
    print(f"\nCI seconds per failed episode, particle world (untrained policy, {episodes * 4} episodes)")
    for n in (1, 2, 3, 5, 8) if not q else (1, 2):
        s, f = ci_cost(n, episodes * 4)
        print(f"  N={n}: {s * 1000:.2f} ms per failed episode ({f} failed)")


if __name__ == "__main__":
    main()
