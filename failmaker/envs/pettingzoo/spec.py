"""Reading a PettingZoo ParallelEnv class for envs/pettingzoo_world.py: its constructor's
world options (the Config dataclass), failure kinds and name, checked access to an env's agents
and spaces, and the checked conversions of its observations, actions and failure kinds; each
problem is a WorldError naming the env and the contract point."""

from __future__ import annotations

import dataclasses
import inspect
import json
import re
from typing import Any

import numpy as np

from failmaker.envs.base import WorldConfig
from failmaker.errors import FailMakerError, WorldError

CONTRACT_DOC = 'docs/worlds.md, "A PettingZoo environment as a world"'
WORKERS = "env_workers"  # the adapter's own option: worker processes for the copies (0: in-process)
RAY = "env_ray"  # and: a Ray address ("local", "auto", "ray://..."): the copies in env_workers Ray actors
RUNTIME = (WORKERS, RAY)  # how the copies run, never what they do: not saved with the world's options
_SKIP_PARAMS = ("self", "npcs", "render_mode")  # constructor parameters that are not world options


def _config_class(env_cls: type, label: str) -> tuple[type, tuple[str, ...]]:
    try:
        params = inspect.signature(env_cls).parameters
    except (TypeError, ValueError) as exc:
        raise WorldError(f"{label}: cannot read its constructor's parameters: {exc}") from None
    if "npcs" not in params and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        raise WorldError(f"{label}: its constructor takes no npcs= ({CONTRACT_DOC}: built as Class(npcs=N, ...))")
    fields, options = [], []
    for name, p in params.items():
        if name in _SKIP_PARAMS or name.startswith("_") or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if p.default is p.empty:
            raise WorldError(
                f"{label}: constructor parameter {name!r} has no default; FailMaker builds the env "
                f"as Class(npcs=N, **world_opts), so every other parameter needs one"
            )
        if not _jsonable(p.default):
            continue  # not a world option (an object): the env keeps its own default
        options.append(name)
        d = p.default
        f = (
            dataclasses.field(default_factory=lambda d=d: json.loads(json.dumps(d)))
            if isinstance(d, (list, dict))
            else dataclasses.field(default=d)
        )
        fields.append((name, Any, f))
    if "horizon" not in params and isinstance(getattr(env_cls, "horizon", None), int):
        fields.append(("horizon", int, dataclasses.field(default=env_cls.horizon)))
    for own in RUNTIME:
        if own in params:
            raise WorldError(f"{label}: constructor parameter {own!r} clashes with the adapter's own option")
    fields.append((WORKERS, int, dataclasses.field(default=0)))
    fields.append((RAY, str, dataclasses.field(default="")))

    def to_dict(self) -> dict[str, Any]:  # RUNTIME options change how the copies run, never what they do
        return {k: v for k, v in WorldConfig.to_dict(self).items() if k not in RUNTIME}

    cfg = dataclasses.make_dataclass(
        f"{env_cls.__name__}Config", fields, bases=(WorldConfig,), namespace={"to_dict": to_dict}
    )
    cfg.__module__ = __name__
    cfg.__doc__ = f"Options of {label}: WorldConfig's and its constructor's (each a --world-opt)."
    try:
        cfg(npcs=1)
    except FailMakerError as exc:
        raise WorldError(f"{label}: its default options are invalid: {exc}") from None
    return cfg, tuple(options)


def _failure_kinds(env_cls: type, label: str) -> tuple[str, ...]:
    kinds = getattr(env_cls, "failure_kinds", None)
    if kinds is None:
        return ("failure",)
    if isinstance(kinds, str) or not all(isinstance(k, str) and k for k in kinds) or not kinds:
        raise WorldError(f"{label}: failure_kinds must be a non-empty tuple of names, got {kinds!r}")
    kinds = tuple(kinds)
    bad = [k for k in kinds if k in ("npc", "player") or "+" in k]
    if bad or len(set(kinds)) != len(kinds) or len(kinds) > 127:
        raise WorldError(
            f"{label}: failure_kinds {kinds!r}: names must be unique, at most 127, and not "
            f"'npc', 'player' or contain '+' (FailMaker's own failure names)"
        )
    return kinds


def _short_name(env_cls: type) -> str:
    meta = getattr(env_cls, "metadata", None)
    raw = meta.get("name") if isinstance(meta, dict) and isinstance(meta.get("name"), str) else env_cls.__name__
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", raw).strip("._-") or "pettingzoo"


def _jsonable(v: Any) -> bool:
    try:
        json.dumps(v, allow_nan=False)
        return True
    except (TypeError, ValueError):
        return False


def _construct(env_cls: type, kwargs: dict[str, Any], label: str):
    try:
        return env_cls(**kwargs)
    except FailMakerError:
        raise
    except Exception as exc:
        args = ", ".join(f"{k}={v!r}" for k, v in kwargs.items())
        raise WorldError(f"{label}: {env_cls.__name__}({args}) raised {type(exc).__name__}: {exc}") from None


def _close(env) -> None:
    try:
        env.close()
    except Exception:
        pass


def _possible_agents(env, label: str) -> list:
    ids = getattr(env, "possible_agents", None)
    if not isinstance(ids, (list, tuple)):
        raise WorldError(f"{label}: possible_agents is {ids!r}, expected a list of NPC ids ({CONTRACT_DOC})")
    return list(ids)


def _space(env, which: str, agent: Any, label: str):
    from gymnasium import spaces

    try:
        s = getattr(env, which)(agent)
    except Exception as exc:
        raise WorldError(f"{label}: {which}({agent!r}) raised {type(exc).__name__}: {exc}") from None
    if not isinstance(s, spaces.Space):
        raise WorldError(f"{label}: {which}({agent!r}) is {s!r}, not a gymnasium space")
    return s


def _flatdim(space, agent: Any, label: str) -> int:
    from gymnasium import spaces

    try:
        d = int(spaces.flatdim(space))
    except Exception as exc:
        raise WorldError(f"{label}: observation_space({agent!r}) {space} cannot be flattened: {exc}") from None
    if d < 1:
        raise WorldError(f"{label}: observation_space({agent!r}) is empty")
    return d


def _action_scaling(act_spaces: list, ids: list, label: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N, action_dim) low, high and where both are finite, from each NPC's Box action space."""
    from gymnasium import spaces

    lows, highs = [], []
    for s, a in zip(act_spaces, ids):
        if not isinstance(s, spaces.Box):
            raise WorldError(
                f"{label}: action_space({a!r}) is {s}; FailMaker's NPCs act in a Box "
                f"(continuous actions, {CONTRACT_DOC})"
            )
        lows.append(np.asarray(s.low, dtype=np.float64).reshape(-1))
        highs.append(np.asarray(s.high, dtype=np.float64).reshape(-1))
    sizes = {x.size for x in lows}
    if len(sizes) != 1 or 0 in sizes:
        raise WorldError(
            f"{label}: every NPC's action_space needs the same non-zero size, got "
            f"{[x.size for x in lows]} ({CONTRACT_DOC})"
        )
    low, high = np.stack(lows), np.stack(highs)
    return low, high, np.isfinite(low) & np.isfinite(high)


def _kind_code(kind: Any, kinds: tuple[str, ...], what: str) -> int:
    """The hit code of a reported failure kind: 1 + its index in the env's failure_kinds (None: 1)."""
    if kind is None:
        return 1
    try:
        return kinds.index(str(kind)) + 1
    except ValueError:
        raise WorldError(
            f"{what} {kind!r}, not one of the env's failure_kinds {list(kinds)} ({CONTRACT_DOC})"
        ) from None


def _flat_observation(space, o: Any, dim: int, out_dim: int, what: str) -> np.ndarray:
    """An NPC's observation flattened by its space, checked to have `dim` entries, zero-padded to `out_dim`."""
    from gymnasium import spaces

    try:
        flat = (
            np.asarray(o, dtype=np.float64).reshape(-1)
            if isinstance(space, spaces.Box)
            else np.asarray(spaces.flatten(space, o), dtype=np.float64)
        )
    except Exception as exc:
        raise WorldError(f"{what} does not fit its observation_space: {type(exc).__name__}: {exc}") from None
    if flat.size != dim:
        raise WorldError(f"{what} has {flat.size} entries, its observation_space {dim}")
    out = np.zeros(out_dim)
    out[: flat.size] = flat
    return out


def _scaled_action(space, a: np.ndarray, lo: np.ndarray, hi: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """An action in [-1, 1] scaled to the Box [lo, hi] where both are finite (elsewhere as is)."""
    a = np.clip(a, -1.0, 1.0)
    scaled = np.where(ok, lo + (a + 1.0) * 0.5 * (np.where(ok, hi, 1.0) - np.where(ok, lo, 0.0)), a)
    return scaled.reshape(space.shape).astype(space.dtype)


def _xy(v: Any, where: str, label: str) -> tuple[float, float]:
    try:
        x, y = (float(c) for c in np.asarray(v, dtype=np.float64).reshape(-1)[:2])
    except Exception:
        raise WorldError(f"{label}: {where} is {v!r}, expected (x, y)") from None
    return x, y
