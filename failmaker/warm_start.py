"""Warm starts: a run's NPC actors begin as another run's (e.g. N = 2 from a trained N = 1).

The source is a finished run of the same world, options, NPC control and network sizes with
no more NPCs. NPC j of the new run starts as the source's NPC j mod n_src; the observation
features the source did not have (the extra NPCs') start at zero weight, so at the first
step every NPC acts exactly as the source NPC would with the others unseen. It needs a world
whose NPC observation with N NPCs begins with its one-NPC observation (`npc_obs_grows`).
"""

from __future__ import annotations

from pathlib import Path

import torch

from failmaker.config import TrainConfig
from failmaker.errors import CheckpointError, ConfigError


def source_path(cfg: TrainConfig) -> Path:
    """cfg.warm_start with "{seed}" and "{method}" filled in (a sweep: one source per cell)."""
    try:
        return Path(cfg.warm_start.format(seed=cfg.seed, method=cfg.method))
    except (KeyError, IndexError, ValueError) as exc:
        raise ConfigError(f"warm_start {cfg.warm_start!r}: only {{seed}} and {{method}} may be filled in "
                          f"({exc})") from None


def source_actors(cfg: TrainConfig, world) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """The source run's delivered actors (weights, biases per layer, stacked over its NPCs), checked."""
    from failmaker.envs import make_world
    from failmaker.io import load_checkpoint

    path = source_path(cfg)
    where = f"warm_start {path}"
    if not getattr(world, "npc_obs_grows", False):
        raise ConfigError(f"{where}: the {cfg.world} world does not declare that an NPC's observation with more "
                          "NPCs begins with its one-NPC observation (World.npc_obs_grows), which warm starts need")
    if not (path / "config.json").is_file():
        raise ConfigError(f"{where}: not a run folder (no config.json)")
    src = TrainConfig.from_run(path)
    if src.world != cfg.world:
        raise ConfigError(f"{where}: a run of world {src.world!r}, this run's is {cfg.world!r}")
    if src.npcs > cfg.npcs:
        raise ConfigError(f"{where}: a run with {src.npcs} NPCs; a warm start needs no more than this run's {cfg.npcs}")
    if tuple(src.hidden) != tuple(cfg.hidden) or bool(src.share_actor) != bool(cfg.share_actor):
        raise ConfigError(f"{where}: its actors are {list(src.hidden)} (share_actor {src.share_actor}), this run's "
                          f"{list(cfg.hidden)} (share_actor {cfg.share_actor})")
    # the options must agree, except those whose defaults change with N (the particle arena)
    spec_defaults = lambda n: make_world(cfg.world, n).cfg.to_dict()
    by_n = {k for k, v in spec_defaults(src.npcs).items() if spec_defaults(cfg.npcs).get(k) != v}
    mine = make_world(cfg.world, cfg.npcs, cfg.world_config).cfg.to_dict()
    theirs = make_world(src.world, src.npcs, src.world_config).cfg.to_dict()
    differ = sorted(k for k in set(mine) | set(theirs) if k not in by_n and mine.get(k) != theirs.get(k))
    if differ:
        raise ConfigError(f"{where}: world options differ ({', '.join(differ[:6])}); the actions would mean "
                          "something else")
    ck = load_checkpoint(path / "checkpoints" / "final.pt")
    try:
        actors = ck["maddpg"]["actors"]
        n_layers = len(cfg.hidden) + 1
        weights = [actors[f"weights.{k}"].float() for k in range(n_layers)]
        biases = [actors[f"biases.{k}"].float() for k in range(n_layers)]
    except (KeyError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{path / 'checkpoints' / 'final.pt'} holds no actors of {n_layers} layers "
                              f"({type(exc).__name__}: {exc})") from None
    if weights[0].shape[1] != make_world(cfg.world, 1, cfg.world_config).npc_obs_dim:
        raise CheckpointError(f"{where}: its actors read {weights[0].shape[1]} features, not the one-NPC observation")
    return weights, biases
