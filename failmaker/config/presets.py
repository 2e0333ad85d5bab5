"""Named configurations (`--preset`) and the defaults resolve.py layers, as data: the paper's
values of the options whose default is a world's, the fallback a world that sets none gets, and
how a saved config written before an option existed is read."""

from __future__ import annotations

from typing import Any

from failmaker.config.options import OPTIONS
from failmaker.errors import ConfigError


class Share(float):
    """A default given as a share of the run's episode budget (resolved to max(1, int(share * episodes)))."""

    def of(self, episodes: int) -> int:
        return max(1, int(self * episodes))


# A world's training defaults (episodes, network sizes, options whose default is None) are its
# WorldSpec's `train_defaults` (envs/registry.py); a world that sets none (a user's, a PettingZoo env,
# highway-env's scenes) gets this recipe: what the built-in worlds learned that is not about cars or
# particles (experiments/fallback-recipe/). An NPC that fails earns no adversarial reward (touching the
# player never pays), actors start at the world's zero action (check-world reports how competent it is),
# the delivered policy is the best of 20 validations by natural failure % less NPC failure %, confirmed
# on 1000 further episodes, among 3 restarts (a user runs one seed); N >= 2 starts from the best lone
# attack, critics first (a fifth of the budget), held near it. alpha stays the paper's 30: the
# world's returns before training do not predict the alpha an attack needs (reward_scale.md).
FALLBACK_TRAIN = {
    "episodes": 5000,
    "hidden": (64, 64),
    "failed_npc_credit": "forfeit",
    "actor_zero_init": True,
    "select_every": Share(0.05),
    "select_npc_penalty": 1.0,
    "confirm_episodes": 1000,
    "restarts": 3,
    "warm_start": "n1",
    "warm": {"actor_delay": Share(0.2), "actor_anchor": 0.1, "warm_restarts": 3, "restarts": 1},
}
# the paper's values of those options (and Algorithm 1's: no selection, no restarts)
PAPER_TRAIN = {
    "alpha": 30.0,
    "actor_zero_init": False,
    "failed_npc_credit": "keep",
    "select_every": 0,
    "select_npc_penalty": 0.0,
    "actor_anchor": 0.0,
    "warm_start": "",
    "actor_delay": 0,
    "warm_restarts": 1,
    "ci_mode": "replay",
    "restarts": 1,
    "confirm_episodes": 0,
}
# the options a world's train_defaults["warm"] sets for a warm-started run (a cold run keeps the
# plain defaults); warm_start "n1" trains its source with them at the cold defaults
WARM_KNOBS = ("actor_delay", "actor_anchor", "warm_restarts", "restarts")


def warm_defaults(world_defaults: dict[str, Any], episodes: int) -> dict[str, Any]:
    """The warm-started run's knob defaults of a world whose train_defaults are `world_defaults` (the
    fallback recipe's where it sets none), shares of the budget resolved for `episodes`."""
    warm = {**FALLBACK_TRAIN, **world_defaults}.get("warm", {})
    return {k: (x.of(episodes) if isinstance(x, Share) else x) for k, x in warm.items() if k in WARM_KNOBS}


# Named configurations (`--preset`). "paper": every option at the value the paper gives or
# Algorithm 1 implies, and the worlds' options at the paper's reading (raw NPC actions, one
# reference path; each world's paper_options, and its paper_train: the budget its paper-preset
# results were measured with); it keeps that configuration runnable by name when a default changes.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "beta": 2.0,
        "w_base": 0.9,
        "eta_before": 0.5,
        "eta_after": 0.25,
        "eta_switch": 2500,
        "lr": 0.01,
        "gamma": 0.95,
        "tau": 0.01,
        "batch_size": 1024,
        "buffer_size": 1_000_000,
        "updates_per_episode": 1.0,
        "noise_sigma": 0.2,
        **PAPER_TRAIN,
    },
}


def saved_train(train: dict[str, Any]) -> dict[str, Any]:
    """A saved flat training config with the options added after it was written at the value its run used."""
    train = dict(train)
    # runs written before --device/--precision existed trained in float32 on the CPU
    train.setdefault("device", "cpu")
    train.setdefault("precision", "fp32")
    for key, value in PAPER_TRAIN.items():  # options added later: such a run used the paper's value
        if train.get(key) is None:
            train[key] = value
    return train


def preset(name: str, paper_train: dict[str, Any], paper_options: dict[str, Any]) -> dict[str, Any]:
    """The flat options of a named configuration in a world whose paper_train / paper_options are
    given (its world options under "world_config")."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(PRESETS)}")
    unknown = sorted(set(paper_train) - set(OPTIONS))
    if unknown:
        raise ConfigError(f"paper_train names no training option: {', '.join(unknown)}")
    return {**PRESETS[name], **paper_train, "world_config": dict(paper_options)}
