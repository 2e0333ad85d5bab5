"""Worlds: batched simulators following the World contract (base.py), found through the registry."""

from __future__ import annotations

from typing import Any

from failmaker.envs.base import World, WorldConfig
from failmaker.envs.registry import BUILTIN, WorldSpec, world_spec

WORLDS = tuple(BUILTIN)

__all__ = ["World", "WorldConfig", "WorldSpec", "world_spec", "make_world", "WORLDS"]


def make_world(world: str, npcs: int, overrides: dict[str, Any] | None = None, batch: int = 1):
    """World `world` (a built-in name or 'module:Class') with N NPCs and its options overridden."""
    return world_spec(world).make(npcs, overrides, batch)
