"""Rule-based players under test, and the plug-in loader every player goes through."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.errors import PlayerError

DEFAULT_PLAYERS = {"particle": "failmaker.players.particle:GoalSeeker",
                   "driving": "failmaker.players.driving:ReferenceTracker"}


def _import_target(spec: str) -> Any:
    if ":" not in spec:
        raise PlayerError(f"player {spec!r}: expected 'module:Class' or 'path/to/file.py:Class'")
    where, _, name = spec.rpartition(":")
    try:
        if where.endswith(".py") or "/" in where or "\\" in where:
            path = Path(where)
            if not path.is_file():
                raise PlayerError(f"player {spec!r}: file {where} not found")
            mod_name = f"failmaker_player_{abs(hash(str(path.resolve())))}"
            loader_spec = importlib.util.spec_from_file_location(mod_name, path)
            module = importlib.util.module_from_spec(loader_spec)
            sys.modules[mod_name] = module
            loader_spec.loader.exec_module(module)
        else:
            module = importlib.import_module(where)
    except PlayerError:
        raise
    except Exception as exc:  # the user's module failed to import
        raise PlayerError(f"player {spec!r}: importing {where} failed: {type(exc).__name__}: {exc}") from None
    try:
        return getattr(module, name)
    except AttributeError:
        raise PlayerError(f"player {spec!r}: {where} has no attribute {name!r}") from None


class Player:
    """Wraps a user's player class: calls `act_batch` (or `act` per row), checks the output.

    Any exception, NaN/inf or wrongly shaped action becomes a PlayerError naming the player.
    """

    def __init__(self, spec: str, kwargs: dict[str, Any] | None = None):
        self.spec = spec
        target = _import_target(spec)
        from failmaker.players.highway import HighwayVehiclePlayer, is_highway_vehicle_class

        try:
            if is_highway_vehicle_class(target):  # a highway-env vehicle with its own behaviour
                self.impl = HighwayVehiclePlayer(target, **(kwargs or {}))
            else:
                self.impl = target(**(kwargs or {})) if isinstance(target, type) else target
        except Exception as exc:
            raise PlayerError(f"player {spec!r}: constructing it failed: {type(exc).__name__}: {exc}") from None
        if not (hasattr(self.impl, "act") or hasattr(self.impl, "act_batch")):
            raise PlayerError(f"player {spec!r}: has neither act(obs) nor act_batch(obs)")

    def bind(self, world) -> None:
        """Called before each rollout; players that need more than their observation hook in here."""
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
        if a.shape != (obs.shape[0], 2):
            raise PlayerError(f"player {self.spec!r} returned actions of shape {a.shape}, expected ({obs.shape[0]}, 2)")
        if not np.all(np.isfinite(a)):
            raise PlayerError(f"player {self.spec!r} returned a non-finite action (NaN or inf)")
        return a


def load_player(spec: str | None, world: str = "particle") -> Player:
    if spec is None and world not in DEFAULT_PLAYERS:
        raise PlayerError(f"no built-in player for world {world!r}; pass --player module:Class")
    return Player(spec or DEFAULT_PLAYERS[world])
