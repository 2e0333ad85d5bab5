"""Rule-based players under test, and the plug-in loader every player goes through."""

from __future__ import annotations

from typing import Any

import numpy as np

from failmaker.envs.registry import world_spec
from failmaker.errors import PlayerError
from failmaker.players.highway import HighwayVehiclePlayer, is_highway_vehicle_class
from failmaker.plugins import import_target


def _import_target(spec: str):
    return import_target(spec, "player", PlayerError)


class Player:
    """Wraps a user's player class: calls `act_batch` (or `act` per row), checks the output.

    Any exception, NaN/inf or wrongly shaped action becomes a PlayerError naming the player.
    """

    def __init__(self, spec: str, kwargs: dict[str, Any] | None = None):
        self.spec = spec
        target = _import_target(spec)

        try:
            if is_highway_vehicle_class(target):  # a highway-env vehicle with its own behaviour
                self.impl = HighwayVehiclePlayer(target, **(kwargs or {}))
            else:
                self.impl = target(**(kwargs or {})) if isinstance(target, type) else target
        except Exception as exc:
            raise PlayerError(f"player {spec!r}: constructing it failed: {type(exc).__name__}: {exc}") from None
        if not (hasattr(self.impl, "act") or hasattr(self.impl, "act_batch")):
            raise PlayerError(f"player {spec!r}: has neither act(obs) nor act_batch(obs)")
        # a player that acts at every simulation sub-step (World.player_substep), through these checks
        self.acts_every_substep = bool(getattr(self.impl, "acts_every_substep", False))
        self.action_dim = 2

    def bind(self, world) -> None:
        """Called before each rollout; players that need more than their observation hook in here."""
        self.action_dim = int(getattr(world, "player_action_dim", 2))
        if hasattr(self.impl, "bind"):
            try:
                self.impl.bind(world)
            except PlayerError:
                raise
            except Exception as exc:
                raise PlayerError(f"player {self.spec!r}: bind(world) raised {type(exc).__name__}: {exc}") from None

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        try:
            if hasattr(self.impl, "act_batch"):
                a = self.impl.act_batch(obs)
            else:
                a = np.stack([np.asarray(self.impl.act(o), dtype=np.float64) for o in obs])
            a = np.asarray(a, dtype=np.float64)
        except PlayerError:
            raise
        except Exception as exc:
            raise PlayerError(f"player {self.spec!r} raised {type(exc).__name__}: {exc}") from None
        if a.shape != (obs.shape[0], self.action_dim):
            raise PlayerError(
                f"player {self.spec!r} returned actions of shape {a.shape}, "
                f"expected ({obs.shape[0]}, {self.action_dim})"
            )
        if not np.all(np.isfinite(a)):
            raise PlayerError(f"player {self.spec!r} returned a non-finite action (NaN or inf)")
        return a


def load_player(spec: str | None, world="particle") -> Player:
    """`spec` ('module:Class' / 'file.py:Class'), or the built-in player of `world` (a --world
    spelling or a world object) when None."""
    if spec is None:
        spec = world_spec(world).default_player if isinstance(world, str) else getattr(world, "default_player", None)
        if spec is None:
            raise PlayerError(f"world {world!r} has no built-in player; pass --player module:Class")
    return Player(spec)
