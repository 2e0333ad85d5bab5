"""Independent restarts of one run (the `restarts` option).

Restart k of a run is the same configuration and seed with its random streams drawn from
(seed, k) (TrainConfig.stream_seed), trained in the folder <run>-r<k>. Which attack a run
settles on can depend on those streams alone (results/driving/warm_restarts.md), and a user
runs one seed; so a run with restarts R trains restarts 1 .. R-1 first, then itself, and
delivers the policy that scores best on the validation episodes, which every restart shares
(they are drawn from the seed alone). Each restart is a plain run: it can be evaluated,
resumed or reused like any other.
"""

from __future__ import annotations

from pathlib import Path

from failmaker.config import TrainConfig
from failmaker.errors import CheckpointError, ConfigError


def restart_config(cfg: TrainConfig, k: int) -> TrainConfig:
    """Restart k of cfg: the same options, streams from (seed, k), one run (restarts 1)."""
    return TrainConfig.from_dict({**cfg.to_dict(), "restart": k, "restarts": 1})


def restart_path(out: Path, k: int) -> Path:
    """Restart k's folder: <run>-r<k> next to the run (a run's default folder plus -r<k>, as
    `failmaker train` names a run with restart k)."""
    out = Path(out)
    return out.parent / f"{out.name}-r{k}"


def train_restarts(cfg: TrainConfig, out: Path | None, progress: bool = True, workers: int = 1):
    """Make restarts 1 .. R-1 of cfg finished runs next to `out` (trained, resumed or reused).
    With workers >= 2 they train in up to workers - 1 background processes while the caller trains
    restart 0 (the same runs: each has its own streams and folder); returns that pool, for
    `finish_restarts`, or None when they were trained here, one after another."""
    from failmaker.run_folder import check_same_config
    from failmaker.train import finish_run

    if out is None:
        raise ConfigError(f"restarts {cfg.restarts} trains its restarts next to the run folder: the run needs one "
                          "(or restarts=1)")
    todo = []
    for k in range(1, cfg.restarts):
        path = restart_path(out, k)
        if (path / "config.json").exists():  # refused now, not after this run has trained
            check_same_config(path, restart_config(cfg, k))
        if not (path / "checkpoints" / "final.pt").exists():
            todo.append(k)
    import multiprocessing

    if workers >= 2 and todo and not multiprocessing.current_process().daemon:  # (a daemon may not have children)
        from concurrent.futures import ProcessPoolExecutor

        import torch

        if progress:
            from tqdm import tqdm

            tqdm.write(f"restarts: training {', '.join(restart_path(out, k).name for k in todo)} in "
                       f"{min(workers - 1, len(todo))} background process(es) beside this run")
        pool = ProcessPoolExecutor(min(workers - 1, len(todo)), mp_context=multiprocessing.get_context("spawn"))
        pool.futures = [pool.submit(_train_one, restart_config(cfg, k), restart_path(out, k), torch.get_num_threads())
                        for k in todo]
        return pool
    for k in todo:
        if progress:
            from tqdm import tqdm

            tqdm.write(f"restarts: first restart {k} of {cfg.restarts - 1}, {restart_path(out, k)}")
        finish_run(restart_config(cfg, k), restart_path(out, k), progress)
    return None


def _train_one(cfg: TrainConfig, out: Path, threads: int) -> None:
    """One restart in a worker process, with the caller's torch thread count (results depend on it)."""
    import torch

    from failmaker.train import finish_run

    torch.set_num_threads(threads)
    finish_run(cfg, out, progress=False)


def finish_restarts(pool, cfg: TrainConfig, out: Path, progress: bool = True) -> None:
    """Wait for the background restarts (their errors are raised here), then train or resume any
    restart still unfinished (a resumed run's: its earlier processes are gone)."""
    if pool is not None:
        try:
            if progress:
                from tqdm import tqdm

                if not all(f.done() for f in pool.futures):
                    tqdm.write("restarts: waiting for the background restarts")
            for f in pool.futures:
                f.result()
        finally:
            pool.shutdown(cancel_futures=True)
    train_restarts(cfg, out, progress)


def restart_policies(cfg: TrainConfig, out: Path) -> list[tuple[int, dict, dict]]:
    """Each finished restart's delivered policy: (k, its MADDPG state, its `selected` entry or {})."""
    from failmaker.io import load_checkpoint

    found = []
    for k in range(1, cfg.restarts):
        final = restart_path(out, k) / "checkpoints" / "final.pt"
        if not final.is_file():
            raise CheckpointError(f"restart {k} of {out}: {final} is missing (train the run again to finish it)")
        ck = load_checkpoint(final)
        if not isinstance(ck.get("maddpg"), dict):
            raise CheckpointError(f"{final}: no MADDPG state")
        sel = ck.get("selected") if isinstance(ck.get("selected"), dict) else {}
        found.append((k, ck["maddpg"], sel))
    return found
