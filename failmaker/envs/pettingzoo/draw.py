"""Frames of a recorded episode drawn by a PettingZoo env itself (for envs/pettingzoo_world.py)."""

from __future__ import annotations

import inspect
from typing import Any

import numpy as np

from failmaker.envs.base import restore_options
from failmaker.envs.pettingzoo.spec import _close, _construct
from failmaker.errors import WorldError


def env_frames(cls: type, record: dict) -> list[np.ndarray] | None:
    """The record replayed in one copy of the world class `cls`'s env built with render_mode="rgb_array":
    a frame after reset and after each step, at the env's size. None where the env has no such drawing
    (`metadata["render_modes"]` lacks "rgb_array" or the constructor takes no `render_mode`)."""
    env_cls = cls.env_class
    modes = (getattr(env_cls, "metadata", None) or {}).get("render_modes", ())
    if "rgb_array" not in modes or "render_mode" not in inspect.signature(env_cls).parameters:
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
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise WorldError(f"{label}: render() with render_mode='rgb_array' gave {a.shape}, expected (H, W, 3)")
    return np.ascontiguousarray(a[:, :, :3], dtype=np.uint8)
