"""Named configurations (`--preset`), the paper's values of the knobs whose default is a world's,
and how a saved config written before a knob existed is read."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from failmaker.errors import ConfigError


# A world's training defaults (episodes, network sizes, knobs whose TrainConfig default is None)
# are its WorldSpec's `train_defaults` (envs/registry.py); a user's world that sets none gets these
FALLBACK_TRAIN = {"episodes": 5000, "hidden": (64, 64)}
# the paper's values of those knobs (and Algorithm 1's: no selection, terminal failures)
PAPER_TRAIN = {"alpha": 30.0, "actor_zero_init": False, "failed_npc_credit": "keep", "noise_correlation": 0.0,
               "select_every": 0, "select_npc_penalty": 0.0, "player_failure_end": "terminal",
               "actor_anchor": 0.0, "share_actor": False, "twin_critics": False, "target_noise": 0.0,
               "revert_below": 0.0, "warm_start": "", "actor_delay": 0, "psrbp_mode": "paper", "warm_candidates": 1,
               "warm_restarts": 1, "warm_subsets": False, "ci_mode": "replay", "restarts": 1,
               "confirm_episodes": 0, "advra_timing": "spread"}


# Named configurations (`--preset`). "paper": every knob at the value the paper gives or
# Algorithm 1 implies, and the worlds' options at the paper's reading (raw NPC actions, one
# reference path); it keeps that configuration runnable by name when a default changes.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "train": {"beta": 2.0, "w_base": 0.9, "eta_before": 0.5, "eta_after": 0.25, "eta_switch": 2500,
                  "lr": 0.01, "actor_lr": 0.0, "gamma": 0.95, "tau": 0.01, "batch_size": 1024, "buffer_size": 1_000_000,
                  "updates_per_episode": 1.0, "noise_sigma": 0.2, "noise_hold_sigma": 0.0, "noise_hold_segments": 1,
                  **PAPER_TRAIN},
        # and each world's options at the paper's reading: its WorldSpec's paper_options
        # (and paper_train: the budget the world's paper-preset results were measured with)
    },
}


def saved_train(train: dict[str, Any]) -> dict[str, Any]:
    """A saved training config with the knobs added after it was written at the value its run used."""
    train = dict(train)
    # runs written before --device/--precision existed trained in float32 on the CPU
    train.setdefault("device", "cpu")
    train.setdefault("precision", "fp32")
    for key, value in PAPER_TRAIN.items():  # knobs added later: such a run used the paper's value
        if train.get(key) is None:
            train[key] = value
    return train


def preset(name: str, world: str = "particle") -> dict[str, Any]:
    """TrainConfig keyword arguments of a named configuration in a world (its world options
    under "world_config")."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(PRESETS)}")
    from failmaker.config import TrainConfig
    from failmaker.envs.registry import world_spec

    spec = world_spec(world)
    if name != "paper":
        return {**PRESETS[name]["train"], "world_config": {}}
    knobs = {f.name for f in fields(TrainConfig)} - {"world_config"}
    unknown = sorted(set(spec.paper_train) - knobs)
    if unknown:
        raise ConfigError(f"world {world!r}: paper_train names no training option: {', '.join(unknown)}")
    return {**PRESETS[name]["train"], **spec.paper_train, "world_config": dict(spec.paper_options)}
