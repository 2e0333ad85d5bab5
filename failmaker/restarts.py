"""Independent restarts of one run (the `restarts` option).

Restart k of a run is the same configuration and seed with its random streams drawn from
(seed, k) (TrainConfig.stream_seed), trained in the folder <run>-r<k>. Which attack a run
settles on can depend on those streams alone (results/driving/warm_restarts.md), and a user
runs one seed; so a run with restarts R trains restarts 1 .. R-1 first, then itself, and
delivers the policy that scores best on the validation episodes, which every restart shares
(they are drawn from the seed alone). Each restart is a plain run: it can be evaluated,
resumed or reused like any other.

A finished run of the same configuration with restarts 1 trained exactly what restart 0 trains,
so a grid or warm start that asks for restarts R > 1 adopts it (`adopt_one_run`) instead of
training it again: its restarts are trained and the best of all is delivered in place. A finished
run that differs only in confirm_episodes is adopted the same way (failmaker/confirm.py): what it
trained is delivered again.
"""

from __future__ import annotations

import json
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
    import multiprocessing

    from failmaker.train import finish_run, run_state

    if out is None:
        raise ConfigError(f"restarts {cfg.restarts} trains its restarts next to the run folder: the run needs one "
                          "(or restarts=1)")
    todo = []
    for k in range(1, cfg.restarts):  # (a restart of another config: refused now, not after this run has trained)
        if run_state(restart_config(cfg, k), restart_path(out, k)) != "finished":
            todo.append(k)
    if workers >= 2 and todo and not multiprocessing.current_process().daemon:  # (a daemon may not have children)
        from concurrent.futures import ProcessPoolExecutor

        import torch

        _say(f"restarts: training {', '.join(restart_path(out, k).name for k in todo)} in "
             f"{min(workers - 1, len(todo))} background process(es) beside this run", progress)
        pool = ProcessPoolExecutor(min(workers - 1, len(todo)), mp_context=multiprocessing.get_context("spawn"))
        pool.futures = [pool.submit(_train_one, restart_config(cfg, k), restart_path(out, k), torch.get_num_threads())
                        for k in todo]
        return pool
    for k in todo:
        _say(f"restarts: first restart {k} of {cfg.restarts - 1}, {restart_path(out, k)}", progress)
        finish_run(restart_config(cfg, k), restart_path(out, k), progress)
    return None


def _train_one(cfg: TrainConfig, out: Path, threads: int) -> None:
    """One restart in a worker process, with the caller's torch thread count (results depend on it)."""
    import torch

    from failmaker.train import finish_run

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
        from tqdm import tqdm

        tqdm.write(msg)


def delivered_run(run: Path) -> Path:
    """The folder whose training made the policy `run` delivers: restart k's when the run chose it
    (train_summary.json `selected_restart`), else the run itself (its curve.csv is that run's)."""
    from failmaker.io import read_json

    run = Path(run)
    f = run / "train_summary.json"
    k = read_json(f, "train summary").get("selected_restart") if f.is_file() else None
    chosen = restart_path(run, k) if isinstance(k, int) and k > 0 else run
    return chosen if chosen.is_dir() else run


BEFORE_RESTARTS = "before-restarts"  # where an adopted run's evaluations of its own policy go
ADOPTABLE = ("confirm_episodes", "restarts")  # what a finished run can take on without training again


def adoptable(out: Path, cfg: TrainConfig) -> bool:
    """Does `out` hold a finished run of cfg but for restarts 1 (where cfg has more) or another
    confirm_episodes (or an adoption cut short)? Either is a new delivery of what it trained."""
    from failmaker.run_folder import config_differences

    if not (out / "checkpoints" / "final.pt").is_file() or not (out / "checkpoints" / "latest.pt").is_file():
        return False
    have = TrainConfig.from_run(out)
    diff = config_differences(have, cfg)
    if not diff or not set(diff) <= set(ADOPTABLE):
        return False
    return "restarts" not in diff or (have.restarts == 1 and cfg.restarts > 1)


def adopt_one_run(cfg: TrainConfig, out: Path, progress: bool = True, workers: int = 1) -> dict:
    """Make the finished run `out` (adoptable) a run of cfg: train or reuse its restarts (as restart
    0 of them), deliver again from its validated policies (the run's own is latest.pt's `selected`,
    as its validation delivered it; Trainer.deliver), and rewrite final.pt, train_summary.json and,
    last, config.json. Evaluations, scenarios and the catalog of the policy it delivered before move
    to <out>/before-restarts/ (or before-confirm/) when another one is delivered now. Returns the
    summary's new entries."""
    import shutil

    import torch

    from failmaker.io import load_checkpoint, read_json, save_checkpoint, write_json
    from failmaker.train import Trainer

    out = Path(out)
    latest = load_checkpoint(out / "checkpoints" / "latest.pt")
    final = load_checkpoint(out / "checkpoints" / "final.pt")
    if not isinstance(latest.get("selected"), dict):
        raise CheckpointError(f"{out}: latest.pt holds no validated policy to deliver; train the run again")
    have = TrainConfig.from_run(out)
    grows = cfg.restarts > have.restarts
    differ = ", ".join(d for d in ADOPTABLE if getattr(have, d) != getattr(cfg, d))
    _say(f"{out} is a finished run of this config but for {differ}; delivering again from what it trained", progress)
    if cfg.restarts > 1:
        finish_restarts(train_restarts(cfg, out, progress, workers), progress)
    t = Trainer(cfg, out, progress=progress)  # (writes nothing: its agent, validation episodes and the bar are used)
    t.selected, t.episode = latest["selected"], int(latest["episode"])
    t.candidates = list(latest.get("candidates", []))
    entries = t.deliver()
    before = final.get("maddpg", {}).get("actors", {})
    now = t.agent.state_dict()["actors"]
    same = before.keys() == now.keys() and all(torch.equal(before[k], now[k]) for k in now)
    if not same:
        keep = out / (BEFORE_RESTARTS if grows else "before-confirm")
        for name in ("eval", "scenarios", "catalog.json"):
            if (out / name).exists():
                keep.mkdir(exist_ok=True)
                dest = keep / name
                k = 1
                while dest.exists():  # an earlier adoption's: nothing is overwritten
                    dest, k = keep / f"{name}.{k}", k + 1
                shutil.move(str(out / name), str(dest))
    stamp = json.dumps(cfg.to_dict(), sort_keys=True)
    extra = {"validated": t.validated} if t.validated is not None else {}
    kept = {k: v for k, v in final.items() if k != "validated"}
    save_checkpoint(out / "checkpoints" / "final.pt",
                    {**kept, "maddpg": t.agent.state_dict(), "selected": t.selected, "config": stamp, **extra})
    save_checkpoint(out / "checkpoints" / "latest.pt", {**latest, "config": stamp})
    summary_path = out / "train_summary.json"
    old = read_json(summary_path) if summary_path.is_file() else {}
    if not cfg.confirm_episodes:  # (a run confirmed before and not now)
        from failmaker.confirm import SUMMARY_KEYS

        old = {k: v for k, v in old.items() if k not in SUMMARY_KEYS}
    write_json(summary_path, {**old, **entries})
    meta = read_json(out / "config.json", "run config")
    write_json(out / "config.json", {**meta, "train": cfg.to_dict(), "config_hash": cfg.digest()})
    return entries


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
