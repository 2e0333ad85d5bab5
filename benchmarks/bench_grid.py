"""How a grid should use the cores: two runs at once with 1 torch thread each, or one run at a
time with 2 threads? Two FailMaker trainings (seeds 0 and 1) both ways, wall time for the pair.
And one run with restarts=3 (the driving default for a cold run): its two restarts one after
another before it (`--workers 1`) or beside it in background processes (`--workers` = cores).

    python benchmarks/bench_grid.py                 # particle N=3 and driving N=2, 600 / 200 episodes
    python benchmarks/bench_grid.py --quick         # tiny sizes (the test suite runs it)
    python benchmarks/bench_grid.py --restarts-only # only the run with restarts

Run it on an otherwise idle machine: it uses every core it is given.
"""

from __future__ import annotations

import argparse
import datetime as dt
import multiprocessing as mp
import os
import time


def _train(world: str, npcs: int, seed: int, episodes: int, threads: int, precision: str) -> float:
    import torch

    torch.set_num_threads(threads)
    from failmaker.training.pipeline import train_run
    from failmaker.training.setup import make_config
    from failmaker.training.trainer import Trainer

    t = Trainer(
        make_config(
            world=world, npcs=npcs, seed=seed, episodes=episodes, precision=precision, warm_start="", restarts=1
        ),
        None,
        progress=False,
    )
    start = time.perf_counter()
    train_run(t)
    return time.perf_counter() - start


def pair(world: str, npcs: int, episodes: int, precision: str, cores: int) -> dict[str, float]:
    ctx = mp.get_context("spawn")  # a fresh process per run: thread settings do not leak
    jobs = [(world, npcs, s, episodes) for s in (0, 1)]
    start = time.perf_counter()
    with ctx.Pool(cores) as pool:
        pool.starmap(_train, [(*j, 1, precision) for j in jobs])
    parallel = time.perf_counter() - start
    start = time.perf_counter()
    with ctx.Pool(1) as pool:
        for j in jobs:
            pool.apply(_train, (*j, cores, precision))
    serial = time.perf_counter() - start
    return {"parallel_1_thread": parallel, "serial_n_threads": serial}


def _restarts(world: str, npcs: int, episodes: int, precision: str, workers: int) -> float:
    import tempfile
    from pathlib import Path

    import torch

    torch.set_num_threads(1)
    from failmaker.training.pipeline import train_run
    from failmaker.training.setup import make_config
    from failmaker.training.trainer import Trainer

    cfg = make_config(
        world=world,
        npcs=npcs,
        seed=0,
        episodes=episodes,
        precision=precision,
        warm_start="",
        restarts=3,
        select_every=max(1, episodes // 4),
    )
    with tempfile.TemporaryDirectory() as d:
        t = Trainer(cfg, Path(d) / "run", progress=False)
        start = time.perf_counter()
        train_run(t, workers)
        return time.perf_counter() - start


def restarts(world: str, npcs: int, episodes: int, precision: str, cores: int) -> dict[str, float]:
    from concurrent.futures import ProcessPoolExecutor

    out = {}
    for name, workers in (("serial", 1), ("beside", cores)):  # a fresh process each (not a daemon: it has children)
        with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
            out[name] = pool.submit(_restarts, world, npcs, episodes, precision, workers).result()
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--precision", default="auto")
    ap.add_argument("--restarts-only", action="store_true")
    args = ap.parse_args()
    cores = min(2, os.cpu_count() or 1)
    cases = [("particle", 3, 64 if args.quick else 600), ("driving", 2, 32 if args.quick else 200)]
    print(
        f"# {dt.datetime.now().isoformat(timespec='seconds')}  {os.cpu_count()} cores, precision {args.precision}"
        f"{'  (--quick: tiny sizes, figures meaningless)' if args.quick else ''}"
    )
    for world, n, eps in [] if args.restarts_only else cases:
        r = pair(world, n, eps, args.precision, cores)
        print(
            f"{world} N={n}, 2 trainings of {eps} episodes: {cores} at once with 1 thread each "
            f"{r['parallel_1_thread']:.1f} s | one at a time with {cores} threads {r['serial_n_threads']:.1f} s | "
            f"ratio {r['serial_n_threads'] / r['parallel_1_thread']:.2f}x"
        )
    world, n, eps = "driving", 1, 32 if args.quick else 200
    r = restarts(world, n, eps, args.precision, cores)
    print(
        f"{world} N={n}, one run of {eps} episodes with restarts=3: restarts before it (--workers 1) "
        f"{r['serial']:.1f} s | beside it (--workers {cores}) {r['beside']:.1f} s | ratio "
        f"{r['serial'] / r['beside']:.2f}x"
    )


if __name__ == "__main__":
    main()
