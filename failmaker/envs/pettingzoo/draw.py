"""Frames of a recorded episode drawn by a PettingZoo env itself (for envs/pettingzoo/world.py), and
whether an env draws at all (check-world says; a record of an env that does not is drawn as dots)."""

from __future__ import annotations

import inspect
import warnings
from typing import Any

import numpy as np

from failmaker.envs.base import restore_options
from failmaker.envs.pettingzoo.spec import _close, _construct
from failmaker.errors import WorldError


class DrawingWarning(UserWarning):
    """An env that lists rgb_array rendering could not draw a record: it is drawn as dots instead."""


def _declares_drawing(env_cls: type) -> bool:
    modes = (getattr(env_cls, "metadata", None) or {}).get("render_modes", ())
    return "rgb_array" in modes and "render_mode" in inspect.signature(env_cls).parameters


def frames_or_none(cls: type, record: dict) -> list[np.ndarray] | None:
    """env_frames, or None with a one-line DrawingWarning where the env's renderer raises or gives
    nothing usable (the caller then draws the record as dots)."""
    try:
        return env_frames(cls, record)
    except Exception as exc:  # the env's own drawing code: whatever it raises, the record is still drawn
        label = getattr(cls.env_class, "__name__", "the env")
        warnings.warn(
            f"{label}: render() failed ({type(exc).__name__}: {str(exc) or 'no message'}); drawing the record "
            "as dots and paths",
            DrawingWarning,
            stacklevel=2,
        )
        return None


def drawing_status(cls: type, world) -> tuple[bool, str]:
    """(whether the env draws its own frames, one line saying how records of it are drawn)."""
    env_cls = cls.env_class
    if not _declares_drawing(env_cls):
        return False, "its env declares no rgb_array rendering: records are drawn as dots and paths"
    try:
        env = _construct(env_cls, {**world.env_kwargs(), "render_mode": "rgb_array"}, world.label)
        env.reset(seed=0)
        img = _rgb(env.render(), world.label)
        _close(env)
    except Exception as exc:
        return False, (
            f"its env lists rgb_array but render() failed ({type(exc).__name__}: {str(exc) or 'no message'}): "
            "records are drawn as dots and paths"
        )
    return True, f"its env draws its own {img.shape[1]}x{img.shape[0]} frames"


def env_frames(cls: type, record: dict) -> list[np.ndarray] | None:
    """The record replayed in one copy of the world class `cls`'s env built with render_mode="rgb_array":
    a frame after reset and after each step, at the env's size. None where the env has no such drawing
    (`metadata["render_modes"]` lacks "rgb_array" or the constructor takes no `render_mode`)."""
    env_cls = cls.env_class
    if not _declares_drawing(env_cls):
        return None
    n = int(record["world"]["npcs"])
    cfg = cls.Config.for_npcs(n, **restore_options(getattr(cls, "saved_before", {}), record["world"]["config"]))
    world = cls(cfg)  # the action scaling of these options
    env = _construct(env_cls, {**world.env_kwargs(), "render_mode": "rgb_array"}, world.label)
    ids = [a for i, a in enumerate(world.agent_ids) if record["present"][i + 1]]
    env.reset(seed=int(record["initial_state"]["seed"][0]), options={"npcs_present": ids})
    out = [_rgb(env.render(), world.label)]
    for acts in record["actions"]["npcs"]:
        if not env.agents:
            break
        env.step(
            {
                a: world._env_action(world.index[a], np.asarray(acts[world.index[a]], dtype=np.float64))
                for a in ids
                if a in env.agents
            }
        )
        out.append(_rgb(env.render(), world.label))
    _close(env)
    world.close()
    return out


def _rgb(img: Any, label: str) -> np.ndarray:
    a = np.asarray(img) if img is not None else np.zeros(0)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise WorldError(f"{label}: render() with render_mode='rgb_array' gave {a.shape}, expected (H, W, 3)")
    return np.ascontiguousarray(a[:, :, :3], dtype=np.uint8)
