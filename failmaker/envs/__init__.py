"""Worlds: batched simulators plus a PettingZoo face for one copy."""

from __future__ import annotations

from typing import Any

from failmaker.envs.particle import ParticleConfig, ParticleWorld
from failmaker.errors import ConfigError

WORLDS = ("particle", "driving")


def make_world(world: str, npcs: int, overrides: dict[str, Any] | None = None, batch: int = 1):
    if world == "particle":
        return ParticleWorld(ParticleConfig.for_npcs(npcs, **(overrides or {})), batch=batch)
    if world == "driving":
        from failmaker.envs.driving import DrivingConfig, DrivingWorld

        return DrivingWorld(DrivingConfig.for_npcs(npcs, **(overrides or {})), batch=batch)
    raise ConfigError(f"unknown world {world!r}; available: {', '.join(WORLDS)}")


def make_env(world: str = "particle", npcs: int = 1, player: str | None = None, **overrides: Any):
    """A single-copy PettingZoo ParallelEnv whose agents are the NPCs (the player is part of the world)."""
    from failmaker.envs.pettingzoo_env import FailMakerParallelEnv

    return FailMakerParallelEnv(make_world(world, npcs, overrides), player=player)
