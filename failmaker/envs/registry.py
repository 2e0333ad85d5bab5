"""One registration per world: `--world NAME` for the built-in ones, `--world module:Class` or
`--world path/to/file.py:Class` for a user's. Every place that needs a world-specific value asks
the WorldSpec; nothing else checks a world's name."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from failmaker.envs.base import missing_members, option_type_problems, restore_options
from failmaker.envs.driving.world import DrivingWorld
from failmaker.envs.particle.world import ParticleWorld
from failmaker.envs.pettingzoo.build import world_class
from failmaker.errors import ConfigError, WorldError
from failmaker.plugins import import_target, is_file_spec, moved

# the built-in worlds, by the name they are saved under
BUILTIN: dict[str, type] = {"particle": ParticleWorld, "driving": DrivingWorld}
# a PettingZoo ParallelEnv through the adapter: 'pettingzoo:module:Class' or 'pettingzoo:file.py:Class'
PETTINGZOO = "pettingzoo:"
# PettingZoo envs shipped with FailMaker: `--world NAME` is short for (and saved as) 'pettingzoo:' + target,
# loaded by that name like a user's env (importing highway-env is slow: only a run of these worlds does)
PETTINGZOO_BUILTIN: dict[str, str] = {
    "highway-intersection": "failmaker.envs.highway.scenes:IntersectionEnv",
    "highway-multilane": "failmaker.envs.highway.scenes:MultilaneEnv",
}


@dataclass(frozen=True)
class WorldSpec:
    """Everything FailMaker knows about a world besides its simulation (read from the class)."""

    key: str  # what --world said, saved in runs and scenarios: a built-in name or an import path
    name: str  # the world's short name (folders, ids)
    cls: type
    config_class: type
    default_player: str | None
    train_defaults: dict[str, Any]  # episodes, hidden and knobs whose TrainConfig default is None
    grid_npcs: tuple[int, ...]
    paper_options: dict[str, Any]
    paper_train: dict[str, Any]
    saved_before: dict[str, Any]
    length_unit: float
    frame_rate: int
    hit_kinds: tuple[str, ...]
    hit_text: dict[str, str]
    frames: Callable[..., list]  # frames(record, size) -> RGB arrays

    @property
    def builtin(self) -> bool:
        return self.key in BUILTIN

    def make(self, npcs: int, overrides: dict[str, Any] | None = None, batch: int = 1):
        """The world with N NPCs, its defaults with `overrides` applied."""
        problems = option_type_problems(self.config_class, overrides or {})
        if problems:
            raise ConfigError("; ".join(problems))
        cfg = self.config_class.for_npcs(npcs, **(overrides or {}))
        try:
            return self.cls(cfg, batch=batch)
        except (ConfigError, WorldError):
            raise
        except Exception as exc:
            raise WorldError(f"world {self.key!r}: constructing it failed: {type(exc).__name__}: {exc}") from None

    def saved_options(self, saved: dict[str, Any]) -> dict[str, Any]:
        """Options as saved in a run or a scenario (without "npcs"), with options added since at
        the value they had before, so the world is rebuilt as it was, not with today's defaults."""
        return restore_options(self.saved_before, saved)


_CACHE: dict[str, WorldSpec] = {}


def canonical(world: str) -> str:
    """The key a world is saved under: a built-in name, a module path, or an absolute file path
    (so a run still finds its world when the command runs from another folder)."""
    if not isinstance(world, str) or not world:
        raise ConfigError(f"world must be a name or 'module:Class', got {world!r}")
    if world in PETTINGZOO_BUILTIN:
        return PETTINGZOO + PETTINGZOO_BUILTIN[world]
    if world.startswith(PETTINGZOO):
        return PETTINGZOO + canonical(world[len(PETTINGZOO) :])
    if world in BUILTIN or ":" not in world:
        return world
    world = moved(world)
    if is_file_spec(world):
        where, _, cls = world.rpartition(":")
        return f"{Path(where).resolve()}:{cls}"
    return world


def world_spec(world: str) -> WorldSpec:
    """The spec of a built-in world name or of a user's 'module:Class' / 'file.py:Class'."""
    key = canonical(world)
    if key in _CACHE:
        return _CACHE[key]
    if key in BUILTIN:
        cls = BUILTIN[key]
    elif key.startswith(PETTINGZOO):
        cls = world_class(key[len(PETTINGZOO) :])
    elif ":" in key:
        cls = import_target(key, "world", WorldError)
    else:
        raise ConfigError(
            f"unknown world {world!r}; available: {', '.join([*BUILTIN, *PETTINGZOO_BUILTIN])}, "
            "or a world class as 'module:Class' or 'path/to/file.py:Class' "
            "(a PettingZoo ParallelEnv: 'pettingzoo:module:Class')"
        )
    if not isinstance(cls, type):
        raise WorldError(f"world {world!r}: {cls!r} is not a class")
    missing = missing_members(cls)
    if missing:
        raise WorldError(
            f"world {world!r}: {cls.__name__} does not follow the World contract "
            f"(docs/worlds.md); missing: {', '.join(missing)}"
        )
    spec = WorldSpec(
        key=key,
        name=str(cls.name),
        cls=cls,
        config_class=cls.Config,
        default_player=getattr(cls, "default_player", None),
        train_defaults=_train_defaults(cls),
        grid_npcs=tuple(getattr(cls, "grid_npcs", (1,))),
        paper_options=dict(getattr(cls, "paper_options", {})),
        paper_train=dict(getattr(cls, "paper_train", {})),
        saved_before=dict(getattr(cls, "saved_before", {})),
        length_unit=float(getattr(cls, "length_unit", 1.0)),
        frame_rate=int(getattr(cls, "frame_rate", 8)),
        hit_kinds=tuple(cls.hit_kinds),
        hit_text=dict(getattr(cls, "hit_text", {})),
        frames=cls.frames,
    )
    _CACHE[key] = spec
    return spec


def _train_defaults(cls: type) -> dict[str, Any]:
    """The world's own train_defaults, and what it reports that the fallback recipe must follow: no
    warm start where an NPC's observation does not grow with N (World.npc_obs_grows)."""
    defaults = dict(getattr(cls, "train_defaults", {}))
    if not getattr(cls, "npc_obs_grows", False):
        defaults.setdefault("warm_start", "")
    return defaults


def builtin_specs() -> list[WorldSpec]:
    return [world_spec(k) for k in BUILTIN]


def record_world(record: dict) -> WorldSpec:
    """The WorldSpec of the world a scenario record was made in ("import": a user's world)."""
    w = record["world"]
    return world_spec(w.get("import", w["name"]))
