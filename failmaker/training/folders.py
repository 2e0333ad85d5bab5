"""How run folders are named, in one place: a run <world>-<method>-n<N>-s<seed>, its restart k
<run>-r<k> next to it, a warm start's one-NPC source next to the run that starts from it."""

from __future__ import annotations

from pathlib import Path


def run_name(world: str, method: str, npcs: int, seed: int, restart: int = 0) -> str:
    """The folder name of a run; `world` is the world's short name (a user's world: its own)."""
    name = f"{world}-{method}-n{npcs}-s{seed}"
    return f"{name}-r{restart}" if restart else name


def restart_path(out: Path, k: int) -> Path:
    """Restart k's folder: <run>-r<k> next to the run (a run's default folder plus -r<k>, as
    `failmaker train` names a run with restart k)."""
    out = Path(out)
    return out.parent / f"{out.name}-r{k}"
