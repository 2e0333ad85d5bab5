"""`world_class("module:Class")`: the FailMaker world class of a PettingZoo ParallelEnv class
(envs/pettingzoo_world.py), built once per env class from what envs/pettingzoo_spec.py reads."""

from __future__ import annotations

from failmaker.envs.pettingzoo.spec import (
    CONTRACT_DOC,
    _action_scaling,
    _close,
    _config_class,
    _construct,
    _failure_kinds,
    _possible_agents,
    _short_name,
    _space,
)
from failmaker.envs.pettingzoo.world import PettingZooWorld
from failmaker.errors import WorldError
from failmaker.plugins import import_target

_CLASSES: dict[str, type] = {}


def world_class(target: str) -> type:
    """The PettingZooWorld subclass for the ParallelEnv `target` ('module:Class' or
    '/abs/path/file.py:Class'); built once per target. Its Config has a field for each
    constructor parameter of the env with a JSON-able default (besides npcs, render_mode)."""
    if target in _CLASSES:
        return _CLASSES[target]
    env_cls = import_target(target, "PettingZoo env", WorldError)
    if not isinstance(env_cls, type):
        raise WorldError(f"PettingZoo env {target!r}: {env_cls!r} is not a class")
    label = f"PettingZoo env {env_cls.__name__} ({target})"
    for m in ("reset", "step", "observation_space", "action_space"):
        if not callable(getattr(env_cls, m, None)):
            raise WorldError(f"{label}: has no {m}(); it must be a PettingZoo ParallelEnv ({CONTRACT_DOC})")
    config_cls, options = _config_class(env_cls, label)
    kinds = _failure_kinds(env_cls, label)
    # the NPC action size, a class attribute of a world: from one env built with npcs=1 and the defaults
    probe = _construct(env_cls, {"npcs": 1, **{k: getattr(config_cls(npcs=1), k) for k in options}}, label)
    ids = _possible_agents(probe, label)
    if not ids:
        raise WorldError(f"{label}: built with npcs=1 it has no possible_agents ({CONTRACT_DOC})")
    low, _, _ = _action_scaling([_space(probe, "action_space", a, label) for a in ids], ids, label)
    _close(probe)
    attrs = {
        "env_class": env_cls,
        "env_target": target,
        "env_options": options,
        "name": _short_name(env_cls),
        "Config": config_cls,
        "hit_kinds": kinds,
        "hit_text": dict(getattr(env_cls, "failure_text", {}) or {}),
        "action_dim": int(low.shape[1]),
        "train_defaults": dict(getattr(env_cls, "train_defaults", {}) or {}),
        "grid_npcs": tuple(getattr(env_cls, "grid_npcs", (1,))),
        "__module__": PettingZooWorld.__module__,
        "__doc__": f"FailMaker world of the PettingZoo env {env_cls.__module__}.{env_cls.__qualname__}.",
    }
    for key in ("length_unit", "frame_rate", "saved_before"):
        if hasattr(env_cls, key):
            attrs[key] = getattr(env_cls, key)
    cls = type(f"PettingZooWorld_{env_cls.__name__}", (PettingZooWorld,), attrs)
    _CLASSES[target] = cls
    return cls
