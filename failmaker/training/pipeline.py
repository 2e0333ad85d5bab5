"""From a configuration to a delivered policy: the one place that starts runs other than the one
asked for. A run with restarts has them trained (here, or in background processes beside it); a
warm-started run has its one-NPC sources trained first; then the Trainer trains the run itself and
the delivery steps pick among what was trained: the best validated policy (Trainer.validate), the
best restart (restarts.deliver_best_restart), the best on the confirmation episodes
(confirm.deliver_confirmed). Those steps never train; finish_run recurses into the runs they need."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import torch
from tqdm import tqdm

from failmaker.config.options import WARM_N1, TrainConfig
from failmaker.config.retired import check_not_retired
from failmaker.errors import ConfigError
from failmaker.io import write_json
from failmaker.training.batch import train_batch
from failmaker.training.confirm import deliver_confirmed
from failmaker.training.folders import restart_path
from failmaker.training.restarts import adoptable, deliver_best_restart, redeliver, restart_config
from failmaker.training.run_folder import check_same_config, config_differences
from failmaker.training.setup import load_config
from failmaker.training.trainer import Trainer
from failmaker.training.warm_start import check_world, source_candidates, source_config, source_path, warm_restarts


def run_state(cfg: TrainConfig, out: Path) -> str:
    """What `out` holds for cfg: "new" (no run), "unfinished", "finished", or "adopt" (a finished run
    of cfg but for restarts 1, which becomes its restart 0). A run of another config: ConfigError."""
    out = Path(out)
    if (out / "config.json").exists():
        have = load_config(out)  # (read and compared once: each comparison builds both worlds)
        check_not_retired(have.retired, f"training into {out}")
        diff = config_differences(have, cfg)
        if adoptable(out, have, cfg, diff):
            return "adopt"
        check_same_config(out, diff)
        return "finished" if (out / "checkpoints" / "final.pt").exists() else "unfinished"
    return "finished" if (out / "checkpoints" / "final.pt").exists() else "new"  # (a final.pt is never overwritten)


def finish_run(cfg: TrainConfig, out: Path, progress: bool = True, workers: int = 1, state: str | None = None) -> None:
    """Make `out` a finished run of cfg: train it, go on from its last checkpoint if it was killed,
    keep it if it is finished, or adopt a finished run of cfg with restarts 1 as its restart 0
    (a run of another config there: ConfigError, nothing overwritten). `state`: run_state's answer,
    where the caller has it."""
    out = Path(out)
    state = state or run_state(cfg, out)
    if state == "adopt":
        if cfg.selection.restarts > 1:
            finish_restarts(train_restarts(cfg, out, progress, workers), progress)
        redeliver(Trainer(cfg, out, progress=progress), deliver, lambda msg: _say(msg, progress))
    elif state != "finished":
        trainer = Trainer.resume(out, progress) if state == "unfinished" else Trainer(cfg, out, progress)
        train_run(trainer, workers)


def train(cfg: TrainConfig, out: Path | None = None, progress: bool = True, workers: int = 1) -> Trainer:
    """Train cfg into `out` (None: no run folder) and deliver its policy; returns the Trainer."""
    trainer = Trainer(cfg, out, progress)
    train_run(trainer, workers)
    return trainer


def train_run(trainer: Trainer, workers: int = 1) -> dict:
    """Everything a run of trainer.cfg needs: its warm-start sources, its restarts (trained in one
    batch with it where they are at its episode, training/batch.py; else first, or beside it with
    workers >= 2), its own episodes, then the delivery; writes final.pt and train_summary.json.
    Returns the summary."""
    return train_runs([trainer], workers)[0]


def train_runs(trainers: list[Trainer], workers: int = 1) -> list[dict]:
    """train_run for several runs of one configuration but the seed, all at one episode (a grid's
    cells of other seeds): their packed restarts and they train in one batch; each is delivered on
    its own. Returns their summaries."""
    batch, warms, mates, pools = [], [], [], []
    try:
        for trainer in trainers:
            cfg = trainer.cfg
            warm = warm_sources(trainer, workers) if cfg.warm is not None and trainer.episode == 0 else None
            restarts = cfg.selection.restarts > 1
            mine = packed_restarts(trainer, workers) if restarts else []
            packed = [m.cfg.restart for m in mine]
            pools.append(train_restarts(cfg, trainer.out, trainer.progress, workers, packed) if restarts else None)
            # (a restart starts from the same sources: restart_config keeps the warm start)
            batch += [trainer, *mine]
            warms += [warm] + [warm if warm is not None and m.episode == 0 else None for m in mine]
            mates.append(mine)
        for t in batch[1:]:
            t.progress = False  # one bar: the batch's
        summaries = iter(train_batch(batch, warms))
        results = []
        for i, trainer in enumerate(trainers):
            summary = next(summaries)
            for mate in mates[i]:  # each restart is a plain run: delivered and saved as one
                finish_trained(mate, next(summaries))
            finish_restarts(pools[i], trainer.progress)
            pools[i] = None
            results.append(finish_trained(trainer, summary))
    finally:
        for pool in pools:
            if pool is not None:
                pool.shutdown(wait=False, cancel_futures=True)  # (after an error; a running restart finishes)
    return results


def finish_trained(trainer: Trainer, summary: dict) -> dict:
    """A trained run's delivery, final.pt and train_summary.json; returns the summary."""
    summary.update(deliver(trainer))
    if trainer.out is not None:
        trainer.save("final.pt", trainer.wall)
        write_json(trainer.out / "train_summary.json", summary)
    return summary


def restarts_pack(cfg: TrainConfig, workers: int) -> bool:
    """Do a run's restarts train in one batch with it (else as runs of their own, in processes when
    workers >= 2)? A restart is bitwise the same either way (training/batch.py); on a CPU, processes
    of one thread each on separate cores are faster than one batch at one thread, so a batch only
    where there is one worker (`--threads 2 --workers 1` gives it both cores) or a GPU."""
    return workers < 2 or cfg.hardware.device != "cpu"


def packed_restarts(trainer: Trainer, workers: int = 1) -> list[Trainer]:
    """Trainers of the run's restarts that train in one batch with it: those new, or killed at the
    run's own episode (a batch resumed), where restarts_pack says so; the others train_restarts
    finishes apart."""
    cfg, out = trainer.cfg, trainer.out
    if out is None:
        return []  # (train_restarts says why restarts need a run folder)
    if not restarts_pack(cfg, workers) and not multiprocessing.current_process().daemon:
        return []
    mates = []
    for k in range(1, cfg.selection.restarts):
        rc, path = restart_config(cfg, k), restart_path(out, k)
        state = run_state(rc, path)
        if state == "new" and trainer.episode == 0 and not trainer._resumed:
            mates.append(Trainer(rc, path, trainer.progress))
        elif state == "unfinished":
            mate = Trainer.resume(path, trainer.progress)
            if mate.episode == trainer.episode:
                mates.append(mate)
    return mates


def deliver(trainer: Trainer) -> dict:
    """The delivered policy of a trained run: the best validated one, with restarts the best of
    theirs, with confirm_episodes the best of all of them on the confirmation episodes; returns the
    summary's entries."""
    own, entries = trainer.selected, {}
    if own is not None:  # the best validated policy (latest.pt keeps the last, to resume)
        trainer.agent.load_state_dict(own["maddpg"])
    with trainer.profile("delivery"):
        if trainer.cfg.selection.restarts > 1:
            entries.update(deliver_best_restart(trainer))
        if trainer.cfg.selection.confirm_episodes and trainer.selected is not None:
            entries.update(deliver_confirmed(trainer, own or trainer.selected))
    return entries


def warm_sources(trainer: Trainer, workers: int) -> list:
    """The warm start's candidates: each source run's (trained first when warm_start is 'n1'),
    checked before the run folder is written."""
    cfg = trainer.cfg
    if cfg.warm.source == WARM_N1 and cfg.npcs > 1:
        check_world(cfg, trainer.world)
    warm = []
    for r in range(warm_restarts(cfg)):  # (1 unless warm_start is "n1")
        path = source_path(cfg, trainer.out, r)
        if cfg.warm.source == WARM_N1:
            _say(f"warm start: first the one-NPC run {path}", trainer.progress)
            try:
                finish_run(source_config(cfg, r), path, trainer.progress, workers)
            except ConfigError as exc:
                raise ConfigError(
                    f"warm_start 'n1' (the one-NPC run {path}): {exc}; or pass --warm-start '' to start cold"
                ) from None
        warm += source_candidates(cfg, trainer.world, path)
    return warm


def train_restarts(cfg: TrainConfig, out: Path | None, progress: bool = True, workers: int = 1, packed=()):
    """Make restarts 1 .. R-1 of cfg but those in `packed` (trained in a batch with the run) finished
    runs next to `out` (trained, resumed or reused).
    With workers >= 2 they train in up to workers - 1 background processes while the caller trains
    restart 0 (the same runs: each has its own streams and folder); returns that pool, for
    `finish_restarts`, or None when they were trained here, one after another."""
    if out is None:
        raise ConfigError(
            f"restarts {cfg.selection.restarts} trains its restarts next to the run folder: the run "
            "needs one (or restarts=1)"
        )
    todo = []
    for k in range(1, cfg.selection.restarts):  # (a restart of another config: refused now, not after this run)
        if run_state(restart_config(cfg, k), restart_path(out, k)) != "finished" and k not in packed:
            todo.append(k)
    if workers >= 2 and todo and not multiprocessing.current_process().daemon:  # (a daemon may not have children)
        _say(
            f"restarts: training {', '.join(restart_path(out, k).name for k in todo)} in "
            f"{min(workers - 1, len(todo))} background process(es) beside this run",
            progress,
        )
        pool = ProcessPoolExecutor(min(workers - 1, len(todo)), mp_context=multiprocessing.get_context("spawn"))
        pool.futures = [
            pool.submit(_train_one, restart_config(cfg, k), restart_path(out, k), torch.get_num_threads()) for k in todo
        ]
        return pool
    for k in todo:
        _say(f"restarts: first restart {k} of {cfg.selection.restarts - 1}, {restart_path(out, k)}", progress)
        finish_run(restart_config(cfg, k), restart_path(out, k), progress)
    return None


def _train_one(cfg: TrainConfig, out: Path, threads: int) -> None:
    """One restart in a worker process, with the caller's torch thread count (results depend on it)."""
    torch.set_num_threads(threads)
    finish_run(cfg, out, progress=False)


def finish_restarts(pool, progress: bool = True) -> None:
    """Wait for train_restarts' background restarts (their errors are raised here); None: nothing
    to wait for (they were trained before this run, or were finished already)."""
    if pool is None:
        return
    try:
        if not all(f.done() for f in pool.futures):
            _say("restarts: waiting for the background restarts", progress)
        for f in pool.futures:
            f.result()
    finally:
        pool.shutdown(cancel_futures=True)


def _say(msg: str, progress: bool) -> None:
    """A line beside the progress bars (tqdm.write keeps them intact)."""
    if progress:
        tqdm.write(msg)
