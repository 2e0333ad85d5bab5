"""Independent restarts of one run (the `restarts` option), and the delivery that picks among them.

Restart k of a run is the same configuration and seed with its random streams drawn from
(seed, k) (TrainConfig.stream_seed), trained in the folder <run>-r<k>. Which attack a run
settles on can depend on those streams alone (experiments/warm-restarts/), and a user runs one
seed; so a run with restarts R has restarts 1 .. R-1 trained too (training/pipeline.py trains
them) and delivers the policy that scores best on the validation episodes, which every restart
shares (they are drawn from the seed alone). Each restart is a plain run: it can be evaluated,
resumed or reused like any other.

A finished run of the same configuration with restarts 1 trained exactly what restart 0 trains,
so a grid or warm start that asks for restarts R > 1 adopts it instead of training it again: its
restarts are trained and the best of all is delivered in place (`redeliver`). A finished run that
differs only in confirm_episodes is adopted the same way (training/confirm.py): what it trained
is delivered again.
"""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import torch

from failmaker.config.options import TrainConfig
from failmaker.errors import CheckpointError
from failmaker.io import load_checkpoint, read_json, save_checkpoint, write_json
from failmaker.training.confirm import SUMMARY_KEYS
from failmaker.training.folders import restart_path
from failmaker.training.setup import load_config


def restart_config(cfg: TrainConfig, k: int) -> TrainConfig:
    """Restart k of cfg: the same options, streams from (seed, k), one run (restarts 1)."""
    d = cfg.to_dict()
    d["restart"], d["selection"]["restarts"] = k, 1
    return TrainConfig.from_dict(d)


def delivered_run(run: Path) -> Path:
    """The folder whose training made the policy `run` delivers: restart k's when the run chose it
    (train_summary.json `selected_restart`), else the run itself (its curve.csv is that run's)."""
    run = Path(run)
    f = run / "train_summary.json"
    k = read_json(f, "train summary").get("selected_restart") if f.is_file() else None
    chosen = restart_path(run, k) if isinstance(k, int) and k > 0 else run
    return chosen if chosen.is_dir() else run


BEFORE_RESTARTS = "before-restarts"  # where an adopted run's evaluations of its own policy go
ADOPTABLE = ("confirm_episodes", "restarts")  # what a finished run can take on without training again


def adoptable(out: Path, have: TrainConfig, cfg: TrainConfig, diff: list[str]) -> bool:
    """Does `out` (whose config is `have`, differing from cfg in `diff`: run_folder.config_differences)
    hold a finished run of cfg but for restarts 1 (where cfg has more) or another confirm_episodes
    (or an adoption cut short)? Either is a new delivery of what it trained."""
    if not (out / "checkpoints" / "final.pt").is_file() or not (out / "checkpoints" / "latest.pt").is_file():
        return False
    if not diff or not set(diff) <= set(ADOPTABLE):
        return False
    return "restarts" not in diff or (have.selection.restarts == 1 and cfg.selection.restarts > 1)


def restart_policies(cfg: TrainConfig, out: Path) -> list[tuple[int, dict, dict]]:
    """Each finished restart's delivered policy: (k, its MADDPG state, its `selected` entry or {})."""
    found = []
    for k in range(1, cfg.selection.restarts):
        final = restart_path(out, k) / "checkpoints" / "final.pt"
        if not final.is_file():
            raise CheckpointError(f"restart {k} of {out}: {final} is missing (train the run again to finish it)")
        ck = load_checkpoint(final)
        if not isinstance(ck.get("maddpg"), dict):
            raise CheckpointError(f"{final}: no MADDPG state")
        sel = ck.get("selected") if isinstance(ck.get("selected"), dict) else {}
        found.append((k, ck["maddpg"], sel))
    return found


def deliver_best_restart(trainer) -> dict:
    """With restarts: score each restart's delivered policy on the trainer's validation episodes and
    deliver the best (ties: the lower restart, this run first); returns the summary's entries."""
    if trainer.selected is None:  # a run shorter than select_every: its last policy, validated now
        trainer.selected = {
            "episode": trainer.episode,
            "score": round(trainer.validation_score(), 4),
            "maddpg": copy.deepcopy(trainer.agent.state_dict()),
        }
    best = {**trainer.selected, "restart": 0}
    scores = [[trainer.out.name, trainer.selected["score"]]]
    for k, maddpg, sel in restart_policies(trainer.cfg, trainer.out):
        trainer.agent.load_state_dict(maddpg)
        score = round(trainer.validation_score(), 4)
        scores.append([restart_path(trainer.out, k).name, score])
        if score > best["score"]:
            best = {
                "episode": int(sel.get("episode", -1)),
                "score": score,
                "maddpg": copy.deepcopy(maddpg),
                "restart": k,
            }
    trainer.agent.load_state_dict(best["maddpg"])
    trainer.selected = best
    return {
        "restarts": scores,
        "selected_restart": best["restart"],
        "selected_episode": best["episode"],
        "selected_score": best["score"],
    }


def redeliver(trainer, deliver, say) -> dict:
    """Make the finished, adoptable run in trainer.out a run of trainer.cfg, its restarts already
    trained: deliver again from its validated policies (the run's own is latest.pt's `selected`, as
    its validation delivered it) with `deliver(trainer)`, and rewrite final.pt, train_summary.json
    and, last, config.json. Evaluations, scenarios and the catalog of the policy it delivered before
    move to <out>/before-restarts/ (or before-confirm/) when another one is delivered now. Returns
    the summary's new entries."""
    cfg, out = trainer.cfg, trainer.out
    latest = load_checkpoint(out / "checkpoints" / "latest.pt")
    final = load_checkpoint(out / "checkpoints" / "final.pt")
    if not isinstance(latest.get("selected"), dict):
        raise CheckpointError(f"{out}: latest.pt holds no validated policy to deliver; train the run again")
    have = load_config(out)
    grows = cfg.selection.restarts > have.selection.restarts
    differ = ", ".join(d for d in ADOPTABLE if have.get(d) != cfg.get(d))
    say(f"{out} is a finished run of this config but for {differ}; delivering again from what it trained")
    trainer.selected, trainer.episode = latest["selected"], int(latest["episode"])
    trainer.candidates = list(latest.get("candidates", []))
    entries = deliver(trainer)
    before = final.get("maddpg", {}).get("actors", {})
    now = trainer.agent.state_dict()["actors"]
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
    extra = {"validated": trainer.validated} if trainer.validated is not None else {}
    kept = {k: v for k, v in final.items() if k != "validated"}
    save_checkpoint(
        out / "checkpoints" / "final.pt",
        {**kept, "maddpg": trainer.agent.state_dict(), "selected": trainer.selected, "config": stamp, **extra},
    )
    save_checkpoint(out / "checkpoints" / "latest.pt", {**latest, "config": stamp})
    summary_path = out / "train_summary.json"
    old = read_json(summary_path) if summary_path.is_file() else {}
    if not cfg.selection.confirm_episodes:  # (a run confirmed before and not now)
        old = {k: v for k, v in old.items() if k not in SUMMARY_KEYS}
    write_json(summary_path, {**old, **entries})
    meta = read_json(out / "config.json", "run config")
    write_json(out / "config.json", {**meta, "train": cfg.to_dict(), "config_hash": cfg.digest()})
    return entries
