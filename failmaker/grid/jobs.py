"""The grid of (method, N, seed) runs: which runs it trains (cells, their restarts, warm-start
sources), in what order, on which backend; and the folder each one trains in."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from failmaker.config.options import WARM_N1
from failmaker.config.presets import WARM_KNOBS
from failmaker.envs.registry import world_spec
from failmaker.errors import ConfigError
from failmaker.evaluation.evaluate import TEST_SEED, evaluate, saved_evaluation
from failmaker.grid.backends import PoolJobs, RayJobs, SerialJobs
from failmaker.io import read_json
from failmaker.training.folders import restart_path, run_name
from failmaker.training.pipeline import finish_run, restarts_pack, run_state, train_runs
from failmaker.training.restarts import restart_config
from failmaker.training.run_folder import config_differences
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer
from failmaker.training.warm_start import source_config, source_path, warm_restarts

TEST_EPISODES = 1000


@dataclass(frozen=True)
class Cell:
    method: str
    npcs: int
    seed: int

    def folder(self, world: str) -> str:
        return run_name(world_spec(world).name, self.method, self.npcs, self.seed)  # a user's world: its short name


def _short(world: str) -> str:
    return world_spec(world).name


def run_cells(
    world: str, cells: tuple, runs_dir: str, overrides: dict[str, Any], test_episodes: int, test_seed: int = TEST_SEED
) -> dict:
    """Train the cells (resuming broken runs, skipping finished ones) and evaluate each on the test
    episodes of `test_seed`; returns {cell: its eval JSON}. Cells of one method and N but other seeds
    that are at one episode train as one batch (pipeline.train_runs): each is what it would be alone."""
    torch.set_num_threads(1)  # one core per worker
    results, todo = {}, {}
    outs = {cell: job_folder(world, "cell", cell, 0, runs_dir, overrides) for cell in cells}
    for cell in cells:
        out = outs[cell]
        cfg = make_config(world=world, method=cell.method, npcs=cell.npcs, seed=cell.seed, **overrides)
        state = run_state(cfg, out)
        if state == "finished":
            saved = saved_evaluation(out, test_episodes, test_seed)
            if saved is not None and ("contributors" in saved or cell.npcs == 1):
                results[cell] = {**saved, "reused": True, "delivered": delivered_policy(out)}
        elif state == "adopt":
            finish_run(cfg, out, progress=False, state=state)
        else:
            trainer = Trainer.resume(out, False) if state == "unfinished" else Trainer(cfg, out, False)
            todo.setdefault(trainer.episode, []).append(trainer)
    for group in todo.values():
        train_runs(group)
    for cell in cells:
        if cell not in results:
            m = evaluate(outs[cell], test_episodes, test_seed, scenarios=False, contributors=True)
            results[cell] = {**m, "delivered": delivered_policy(outs[cell])}
    return results


def delivered_policy(out: Path) -> dict | None:
    """Which policy a finished run delivered (its train_summary.json): its label ("<folder>@<episode>", a
    restart's, or a warm start's source policy "... (warm start)"), and whether that is the policy the run was
    warm-started from, unchanged (the run's own training lost to it)."""
    path = Path(out) / "train_summary.json"
    if not path.is_file():
        return None
    s = read_json(path, "train summary")
    label = s.get("confirmed") or (f"{Path(out).name}@{s['selected_episode']}" if "selected_episode" in s else None)
    if label is None:
        return None
    return {
        "policy": str(label),
        "warm_started_from": s.get("warm_started_from"),
        "warm_copy": str(label).endswith("(warm start)"),
    }


def prepare_job(world: str, kind: str, cell: Cell, runs_dir: str, overrides: dict[str, Any], k: int) -> dict:
    """Train (or resume, or reuse) a run a cell waits for, in its own job: kind "source" is the
    one-NPC source (k = 0) or its restart k of a warm-started cell that the grid does not hold;
    kind "restart" is restart k of a cell with restarts."""
    torch.set_num_threads(1)
    cfg = make_config(world=world, method=cell.method, npcs=cell.npcs, seed=cell.seed, **overrides)
    run_cfg = source_config(cfg, k) if kind == "source" else restart_config(cfg, k)
    finish_run(run_cfg, job_folder(world, kind, cell, k, runs_dir, overrides), progress=False)
    return {}


def job_graph(
    world: str, methods: list[str], npcs: list[int], seeds: list[int], overrides: dict[str, Any], workers: int = 1
) -> tuple[list[Cell], list[tuple], dict[tuple, list], dict[tuple, Cell]]:
    """The grid's cells and jobs in the order they start, what each job waits for, and the N >= 2
    cell whose configuration each source job trains from. A job: ("cell", Cell), ("source", Cell,
    restart) (a one-NPC source or its restart that the grid does not hold) or ("restart", Cell, k).
    Restarts that train in one batch with their run (pipeline.restarts_pack for `workers`) are no
    jobs of their own: the run's job trains them."""
    cells = [Cell(m, n, s) for n in npcs for m in methods for s in seeds]
    deps: dict[tuple, list] = {}
    packed: dict[tuple, tuple] = {}  # a source's restarts that train in one batch with it -> the job training it
    cfgs = {c: make_config(world=world, method=c.method, npcs=c.npcs, seed=c.seed, **overrides) for c in cells}
    for c in cells:
        cfg = cfgs[c]
        if c.npcs > 1 and cfg.warm is not None and cfg.warm.source == WARM_N1:
            src, src_cfg = Cell(c.method, 1, c.seed), source_config(cfg)
            # its restarts 1, 2, ...: those warm_restarts plays and those the source's restarts choose among
            src_restarts = [("source", src, r) for r in range(1, max(warm_restarts(cfg), src_cfg.selection.restarts))]
            if src not in cells:
                deps[("source", src, 0)] = [j for j in src_restarts if j[2] < src_cfg.selection.restarts]
            trains = ("cell", src) if src in cells else ("source", src, 0)
            deps[("cell", c)] = [trains, *src_restarts]
            if restarts_pack(src_cfg, workers):
                packed.update({("source", src, r): trains for r in range(1, src_cfg.selection.restarts)})
            if src in cells:  # the grid's N=1 cell must be the source run: say so before anything trains
                differ = config_differences(cfgs[src], src_cfg)
                if differ:
                    raise ConfigError(
                        f"warm_start 'n1': the grid's N=1 cells are not the N={c.npcs} cells' sources "
                        f"({', '.join(differ)} differ; a source trains with {', '.join(WARM_KNOBS)} "
                        "at their cold defaults where they hold the warm ones); pass "
                        'other values, or warm_start="" for a cold grid'
                    )
    deps = {j: list(dict.fromkeys(packed.get(d, d) for d in ds if packed.get(d, d) != j)) for j, ds in deps.items()}
    sources = {d: j[1] for j, ds in deps.items() for d in ds if d[0] == "source"}  # one N >= 2 cell per source
    restarts = []  # a cell's restarts train side by side, after what the cell waits for
    for c in cells:
        before = list(deps.get(("cell", c), []))
        if restarts_pack(cfgs[c], workers):
            continue
        for k in range(1, cfgs[c].selection.restarts):
            restarts.append(("restart", c, k))
            deps[restarts[-1]] = list(before)
            deps.setdefault(("cell", c), []).append(restarts[-1])
    # a grid N=1 cell's restart k is also restart k of the N >= 2 cells' source: one job
    same = {("source", j[1], j[2]): j for j in restarts}
    deps = {j: [same.get(d, d) for d in ds] for j, ds in deps.items()}
    sources = {d: c for d, c in sources.items() if d not in same}
    # what others wait for first, then longest first (more NPCs cost more per update)
    needed = {d for ds in deps.values() for d in ds}
    jobs = sorted([*sources, *restarts, *(("cell", c) for c in cells)], key=lambda j: (j not in needed, -j[1].npcs))
    jobs, deps = _pack_seeds(cells, cfgs, jobs, deps, workers)
    return cells, jobs, deps, sources


def _pack_seeds(cells: list[Cell], cfgs: dict, jobs: list, deps: dict, workers: int) -> tuple[list, dict]:
    """Where restarts train in one batch with their run, so do a method's cells of one N at other
    seeds: one job ("cells", (cell, ...)) trains them all (run_cells), waiting for what each waits for."""
    packs: dict[tuple, list[Cell]] = {}
    for c in cells:
        if restarts_pack(cfgs[c], workers):
            packs.setdefault((c.method, c.npcs), []).append(c)
    pack_of = {("cell", c): ("cells", tuple(cs)) for cs in packs.values() if len(cs) > 1 for c in cs}
    if not pack_of:
        return jobs, deps
    merged: dict[tuple, list] = {}
    for j, ds in deps.items():
        job = pack_of.get(j, j)
        merged.setdefault(job, []).extend(pack_of.get(d, d) for d in ds if pack_of.get(d, d) != job)
    packed_jobs = list(dict.fromkeys(pack_of.get(j, j) for j in jobs))
    return packed_jobs, {j: list(dict.fromkeys(ds)) for j, ds in merged.items()}


def run_grid(
    world: str,
    methods: list[str],
    npcs: list[int],
    seeds: list[int],
    runs_dir: Path,
    workers: int,
    overrides: dict[str, Any],
    test_episodes: int = TEST_EPISODES,
    progress: bool = True,
    ray_address: str | None = None,
    test_seed: int = TEST_SEED,
) -> dict[Cell, dict]:
    """Run every (method, N, seed) cell on a local process pool, or as Ray tasks when
    `ray_address` is given ("local" starts a Ray instance on this machine). A cell warm-started
    from its one-NPC run (warm_start "n1") waits for that run: the grid's N=1 cell, or a source
    job the grid adds (trained, not tabulated)."""
    from tqdm import tqdm

    cells, jobs, deps, sources = job_graph(world, methods, npcs, seeds, overrides, workers)
    root = str(Path(runs_dir).resolve())

    def call(j: tuple) -> tuple:
        if j[0] in ("cell", "cells"):
            return run_cells, (world, _cells(j), root, overrides, test_episodes, test_seed)
        kind, cell, k = _job_target(j, sources)
        return prepare_job, (world, kind, cell, root, overrides, k)

    results: dict[Cell, dict] = {}
    bar = tqdm(total=len(cells), disable=not progress, unit="run", desc=f"{_short(world)} grid")

    def done(j: tuple, r: dict) -> None:
        for c, m in r.items():  # (a cell job's {cell: eval}; other jobs return {})
            results[c] = m
            bar.set_postfix_str(f"last: {c.method} n{c.npcs} s{c.seed} player {m['player_failure_pct']:.1f}%")
            bar.update(1)

    if ray_address is not None:
        backend = RayJobs(workers, ray_address)
    elif workers <= 1:
        backend = SerialJobs()
    else:
        backend = PoolJobs(workers)
    with backend:
        waiting, finished = list(jobs), set()
        while waiting or backend.running:
            for j in [j for j in waiting if all(d in finished for d in deps.get(j, []))]:
                waiting.remove(j)
                backend.submit(j, *call(j))
            j, r = backend.next_done()
            finished.add(j)
            done(j, r)
    bar.close()
    return results


def _cells(job: tuple) -> tuple:
    """The cells a cell job trains: one, or a pack of seeds."""
    return job[1] if job[0] == "cells" else (job[1],)


def _job_target(job: tuple, sources: dict[tuple, Cell]) -> tuple[str, Cell, int]:
    """A source or restart job's (kind, cell, k): a source job trains from its N >= 2 cell's configuration."""
    return job[0], sources[job] if job[0] == "source" else job[1], job[2]


def job_folder(world: str, kind: str, cell: Cell, k: int, runs_dir: str | Path, overrides: dict[str, Any]) -> Path:
    """The run folder a job trains: a cell's own (kind "cell"), its restart k's ("restart"), or
    restart k of the one-NPC source of the warm-started N >= 2 `cell` ("source")."""
    folder = Path(runs_dir) / cell.folder(world)
    if kind == "source":
        cfg = make_config(world=world, method=cell.method, npcs=cell.npcs, seed=cell.seed, **overrides)
        return source_path(cfg, folder, k)
    return restart_path(folder, k) if kind == "restart" else folder


def training_compute(
    world: str,
    methods: list[str],
    npcs: list[int],
    seeds: list[int],
    runs_dir: Path,
    overrides: dict[str, Any],
    workers: int = 1,
) -> tuple[float, int]:
    """Training seconds (train_summary.json's wall_time_s) summed over every job the grid runs: its
    cells, their restarts and the warm-start sources (restarts trained in one batch with their run
    count once, in the run's wall time); and how many jobs that is."""
    _, jobs, _, sources = job_graph(world, methods, npcs, seeds, overrides, workers)
    total, runs = 0.0, 0
    for j in jobs:
        if j[0] in ("cell", "cells"):  # (cells packed in one batch share its wall time: counted once)
            folders = [job_folder(world, "cell", c, 0, runs_dir, overrides) for c in _cells(j)]
        else:
            folders = [job_folder(world, *_job_target(j, sources), runs_dir, overrides)]
        summaries = [f / "train_summary.json" for f in folders]
        walls = [float(read_json(p).get("wall_time_s", 0.0)) for p in summaries if p.exists()]
        if walls:
            total += max(walls)
            runs += 1
    return total, runs
