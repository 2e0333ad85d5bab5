"""resolve(): a run's TrainConfig from the user's values, layered paper preset -> world defaults ->
the user's values, with the combinations that cannot work refused. Pure: the world's defaults and
the canonical world name are given by the caller (training/setup.py asks the world's registry)."""

from __future__ import annotations

from dataclasses import MISSING
from typing import Any

from failmaker.config.methods import METHODS
from failmaker.config.options import OPTIONS, WARM_N1, TrainConfig, nest, option_field
from failmaker.config.presets import FALLBACK_TRAIN, PAPER_TRAIN, Share, warm_defaults
from failmaker.config.retired import check_not_retired
from failmaker.errors import ConfigError


def resolve(values: dict[str, Any], world_defaults: dict[str, Any]) -> TrainConfig:
    """The TrainConfig of the options `values` (flat names, e.g. from the command line; None or
    absent: the default) in a world whose train_defaults are `world_defaults`; values["world"]
    must be canonical. Device and precision stay as given ("auto" too): which machine the run is on is
    the caller's to resolve (training/setup.make_config)."""
    check_not_retired(values, "training option")
    unknown = sorted(set(values) - set(OPTIONS) - {"world_config"})
    if unknown:
        raise ConfigError(f"unknown training option(s): {', '.join(unknown)}")
    v = {name: values.get(name) for name in OPTIONS}
    v["world_config"] = dict(values.get("world_config") or {})
    for name in OPTIONS:  # a field with a fixed default (not None: "the world's") keeps it when not given
        if v[name] is None and name not in PAPER_TRAIN:
            v[name] = _default(name)
    v["world"] = v["world"] or "particle"
    defaults = {**FALLBACK_TRAIN, **world_defaults}
    asked = {k: values.get(k) for k in ("warm_restarts", "restarts", "confirm_episodes")}
    if v["warm_start"] is None:
        v["warm_start"] = defaults.get("warm_start", "")
    own_source = v["warm_start"] == WARM_N1 and v["npcs"] == 1
    if own_source:
        v["warm_start"] = ""  # a one-NPC run is its own source (so its warm knobs mean nothing)
    if not v["warm_start"] and asked["warm_restarts"] not in (None, 1) and not own_source:
        raise ConfigError(
            f"warm_restarts {asked['warm_restarts']} needs warm_start 'n1' and select_every >= 1 "
            "(the candidates are chosen on validation episodes)"
        )
    if v["restart"] and v["restarts"] is None:
        v["restarts"] = 1  # a restart is one run
    if not v["episodes"]:
        v["episodes"] = defaults["episodes"]
    if v["warm_start"]:  # a warm-started run: its fine-tuning knobs' defaults
        defaults = {**defaults, **warm_defaults(world_defaults, v["episodes"])}
    # the paper's Attacker is paid even when it crashes: a world's credit rule is for natural attacks
    method = METHODS.get(v["method"])  # (an unknown one is refused by TrainConfig below)
    if method is not None and method.attacks_only and v["failed_npc_credit"] is None:
        v["failed_npc_credit"] = "keep"
    for name, paper in PAPER_TRAIN.items():
        if v[name] is None:
            v[name] = defaults.get(name, paper)
            if isinstance(v[name], Share):
                v[name] = v[name].of(v["episodes"])
    if not v["hidden"]:
        v["hidden"] = defaults["hidden"]
    if v["K"] is None:
        v["K"] = 1 if v["npcs"] == 1 else 2
    if v["npcs"] == 1 and v["failed_npc_credit"] == "forfeit_all":
        v["failed_npc_credit"] = "forfeit"  # one NPC: the same rule, so one config (and one warm source)
    v["hidden"] = tuple(v["hidden"]) if isinstance(v["hidden"], (list, tuple)) else v["hidden"]
    cfg = TrainConfig(**nest(v))  # every choice and number checked against its field (ConfigError)
    _check_combinations(cfg, asked, own_source)
    cfg.learner.hidden = tuple(int(h) for h in cfg.learner.hidden)
    return cfg


def _default(name: str) -> Any:
    f = option_field(name)
    return f.default_factory() if f.default is MISSING else f.default


def _check_combinations(cfg: TrainConfig, asked: dict[str, Any], own_source: bool) -> None:
    sel = cfg.selection
    if cfg.algo.K > cfg.npcs:
        raise ConfigError(f"K must be in [1, npcs={cfg.npcs}], got {cfg.algo.K}")
    if sel.every and not sel.episodes:
        raise ConfigError("select_every needs select_episodes >= 1")
    # candidates are chosen on validation episodes: without them a world default quietly means 1
    if cfg.warm is not None and cfg.warm.restarts > 1 and not (cfg.warm.source == WARM_N1 and sel.every):
        if asked["warm_restarts"] is not None and not own_source:
            raise ConfigError(
                f"warm_restarts {cfg.warm.restarts} needs warm_start 'n1' and select_every >= 1 "
                "(the candidates are chosen on validation episodes)"
            )
        cfg.warm.restarts = 1
    if sel.restarts > 1 and not sel.every and asked["restarts"] is None:
        sel.restarts = 1  # a world default without validation episodes to choose on
    if sel.restarts > 1 and not sel.every:
        raise ConfigError(
            f"restarts {sel.restarts} needs select_every >= 1 (the delivered run is chosen on validation episodes)"
        )
    if sel.restarts > 1 and cfg.restart:
        raise ConfigError(
            f"restart {cfg.restart} with restarts {sel.restarts}: a restart is one run; restarts belongs to restart 0"
        )
    if sel.confirm_episodes and not sel.every:
        if asked["confirm_episodes"] is not None:
            raise ConfigError(
                f"confirm_episodes {sel.confirm_episodes} needs select_every >= 1 (it confirms the validated policies)"
            )
        sel.confirm_episodes = 0  # a world default without validated policies to confirm
