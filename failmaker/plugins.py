"""Load a user's class from 'module:Class' or 'path/to/file.py:Class' (players and worlds)."""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Any

from failmaker.errors import FailMakerError

# modules of FailMaker that moved (issue 52): a saved 'module:Class' (a run's world, a scenario's
# player) that names the old place still loads
MOVED_MODULES = {
    "failmaker.envs.particle": "failmaker.envs.particle.world",
    "failmaker.envs.driving": "failmaker.envs.driving.world",
    "failmaker.envs.driving_config": "failmaker.envs.driving.config",
    "failmaker.envs.driving_draw": "failmaker.envs.driving.draw",
    "failmaker.envs.cars": "failmaker.envs.driving.cars",
    "failmaker.envs.road": "failmaker.envs.driving.road",
    "failmaker.envs.npc_driver": "failmaker.envs.driving.npc_driver",
    "failmaker.envs.pettingzoo_world": "failmaker.envs.pettingzoo.world",
    "failmaker.envs.pettingzoo_build": "failmaker.envs.pettingzoo.build",
    "failmaker.envs.pettingzoo_spec": "failmaker.envs.pettingzoo.spec",
    "failmaker.envs.pettingzoo_workers": "failmaker.envs.pettingzoo.workers",
    "failmaker.envs.pettingzoo_draw": "failmaker.envs.pettingzoo.draw",
    "failmaker.envs.highway_pz": "failmaker.envs.highway.scenes",
    "failmaker.envs.highway_pz_base": "failmaker.envs.highway.base",
    "failmaker.envs.highway_vehicles": "failmaker.envs.highway.vehicles",
}


def moved(spec: str) -> str:
    """`spec` ('module:Class') with a moved FailMaker module named by its new place."""
    where, sep, name = spec.rpartition(":")
    return f"{MOVED_MODULES[where]}{sep}{name}" if where in MOVED_MODULES else spec


def is_file_spec(spec: str) -> bool:
    where = spec.rpartition(":")[0]
    return where.endswith(".py") or "/" in where or "\\" in where


def import_target(spec: str, what: str, error: type[FailMakerError]) -> Any:
    """The object `spec` names; any failure is an `error` naming `what` and the spec."""
    if ":" not in spec:
        raise error(f"{what} {spec!r}: expected 'module:Class' or 'path/to/file.py:Class'")
    spec = moved(spec)
    where, _, name = spec.rpartition(":")
    try:
        if is_file_spec(spec):
            path = Path(where)
            if not path.is_file():
                raise error(f"{what} {spec!r}: file {where} not found")
            # one module per file, whatever the spelling of its path, so classes compare equal
            mod_name = f"failmaker_plugin_{hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]}"
            module = sys.modules.get(mod_name)
            if module is None:
                loader_spec = importlib.util.spec_from_file_location(mod_name, path)
                module = importlib.util.module_from_spec(loader_spec)
                sys.modules[mod_name] = module
                try:
                    loader_spec.loader.exec_module(module)
                except BaseException:
                    del sys.modules[mod_name]
                    raise
        else:
            module = importlib.import_module(where)
    except FailMakerError:
        raise
    except Exception as exc:  # the user's module failed to import
        raise error(f"{what} {spec!r}: importing {where} failed: {type(exc).__name__}: {exc}") from None
    try:
        return getattr(module, name)
    except AttributeError:
        raise error(f"{what} {spec!r}: {where} has no attribute {name!r}") from None
