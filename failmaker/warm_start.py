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

from failmaker.config import WARM_N1, TrainConfig
from failmaker.errors import CheckpointError, ConfigError


def source_config(cfg: TrainConfig) -> TrainConfig:
    """The configuration of warm_start "n1"'s source: this one with one NPC, no warm start, and the
    fine-tuning knobs at their cold defaults where they hold the warm ones."""
    from failmaker.config import WARM_KNOBS
    from failmaker.envs.registry import world_spec

    warm = world_spec(cfg.world).train_defaults.get("warm", {})
    d = {**cfg.to_dict(), "npcs": 1, "K": None, "warm_start": ""}
    for k in WARM_KNOBS:
        if k in warm and d[k] == warm[k]:
            d[k] = None
    return TrainConfig.from_dict(d)


def source_path(cfg: TrainConfig, out: Path | None = None) -> Path:
    """cfg.warm_start with "{seed}" and "{method}" filled in (a sweep: one source per cell); "n1":
    the one-NPC run's folder next to `out`, named as `failmaker train` and the grids name runs."""
    if cfg.warm_start == WARM_N1:
        if out is None:
            raise ConfigError("warm_start 'n1' trains its source next to the run folder: the run needs one")
        return Path(out).parent / Path(source_config(cfg).default_out()).name
    try:
        return Path(cfg.warm_start.format(seed=cfg.seed, method=cfg.method))
    except (KeyError, IndexError, ValueError) as exc:
        raise ConfigError(f"warm_start {cfg.warm_start!r}: only {{seed}} and {{method}} may be filled in "
                          f"({exc})") from None


def check_world(cfg: TrainConfig, world) -> None:
    if not getattr(world, "npc_obs_grows", False):
        raise ConfigError(f"warm_start {cfg.warm_start}: the {cfg.world} world does not declare that an NPC's "
                          "observation with more NPCs begins with its one-NPC observation (World.npc_obs_grows), "
                          "which warm starts need")


def source_actors(cfg: TrainConfig, world, path: Path) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """The source run's delivered actors (weights, biases per layer, stacked over its NPCs), checked."""
    from failmaker.envs import make_world
    from failmaker.io import load_checkpoint

    where = f"warm_start {path}"
    check_world(cfg, world)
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
