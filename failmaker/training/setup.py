"""A run's configuration from what the user gives and from what a run folder saved: the world's
registry supplies the defaults that config/resolve.py layers."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from failmaker.config.hardware import resolve_device, resolve_precision
from failmaker.config.options import GROUPS, TrainConfig
from failmaker.config.presets import preset as preset_options, saved_train
from failmaker.config.resolve import resolve
from failmaker.envs.registry import canonical, world_spec
from failmaker.errors import CheckpointError, ConfigError
from failmaker.io import read_json
from failmaker.training.folders import run_name


def make_config(**values: Any) -> TrainConfig:
    """The resolved TrainConfig of options given by their flat names (the flags' names, e.g.
    select_every=250): paper preset -> the world's train_defaults -> these values."""
    world = canonical(values.get("world") or "particle")  # a user's world file is saved by its absolute path
    cfg = resolve({**values, "world": world}, world_spec(world).train_defaults)
    hw = cfg.hardware  # saved resolved: `auto` depends on this machine (and, for precision, the network width)
    hw.device = resolve_device(hw.device)
    hw.precision = resolve_precision(hw.precision, hw.device, cfg.learner.hidden)
    return cfg


def preset(name: str, world: str = "particle") -> dict[str, Any]:
    """The flat options of the named configuration `name` in `world` (its world options under "world_config")."""
    spec = world_spec(world)
    return preset_options(name, spec.paper_train, spec.paper_options)


def saved_config(train: dict[str, Any]) -> TrainConfig:
    """A saved training config (config.json's "train", a checkpoint's): the grouped form, or the flat
    one written before the groups with the options added after it at the values its run used."""
    if not isinstance(train, dict):
        raise ConfigError(f"bad config: expected a mapping, got {type(train).__name__}")
    return TrainConfig.from_dict(train if any(isinstance(train.get(g), dict) for g in GROUPS) else saved_train(train))


def load_config(run) -> TrainConfig:
    """The training config saved in a run folder's config.json (a run written before the option
    groups: its flat config mapped onto them)."""
    path = Path(run) / "config.json"
    meta = read_json(path, "run config")
    if not isinstance(meta, dict) or "train" not in meta:
        raise CheckpointError(f"{path} is not a FailMaker run config (no 'train' entry)")
    train = meta["train"]
    if not isinstance(train, dict):
        raise CheckpointError(f"{path}: its 'train' entry is not a mapping")
    cfg = saved_config(train)
    cfg.world = canonical(cfg.world)  # a module that moved since (plugins.MOVED_MODULES)
    world = meta.get("world")
    if isinstance(world, dict):
        # the world the run trained in, not today's defaults (a default may have changed since)
        cfg.world_config = {**world_spec(cfg.world).saved_options(world), **(cfg.world_config or {})}
    return cfg


def default_out(cfg: TrainConfig) -> Path:
    """runs/<world>-<method>-n<N>-s<seed> (a restart: -r<k> after it), as `failmaker train` and the grids name runs."""
    return Path("runs") / run_name(world_spec(cfg.world).name, cfg.method, cfg.npcs, cfg.seed, cfg.restart)
