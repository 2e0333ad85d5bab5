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


def train_restarts(cfg: TrainConfig, out: Path | None, progress: bool = True) -> None:
    """Make restarts 1 .. R-1 of cfg finished runs next to `out` (trained, resumed or reused)."""
    from failmaker.train import finish_run

    if out is None:
        raise ConfigError(f"restarts {cfg.restarts} trains its restarts next to the run folder: the run needs one "
                          "(or restarts=1)")
    for k in range(1, cfg.restarts):
        if progress:
            from tqdm import tqdm

            tqdm.write(f"restarts: first restart {k} of {cfg.restarts - 1}, {restart_path(out, k)}")
        finish_run(restart_config(cfg, k), restart_path(out, k), progress)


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
