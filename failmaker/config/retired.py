"""Options of studies that ended "not a default", removed from FailMaker (issue 52). Each one's
study, its script and its tables, lives in experiments/<study>/. A run folder saved with one of
them still loads: at its "off" value the option is dropped (the run trained as FailMaker does
today); at another value it is kept in TrainConfig.retired, so that the run still evaluates,
replays, regresses and reports, while resuming or retraining it is refused (`check_not_retired`)."""

from __future__ import annotations

from typing import Any

from failmaker.errors import ConfigError

# option -> (its value in every shipped configuration, the study folder that measured it)
RETIRED: dict[str, tuple[Any, str]] = {
    "psrbp_mode": ("paper", "experiments/psrbp-toward-failures"),
    "advra_timing": ("spread", "experiments/advra-timing"),
    "player_failure_end": ("terminal", "experiments/player-failure-end"),
    "share_actor": (False, "experiments/shared-actor"),
    "twin_critics": (False, "experiments/td3"),
    "target_noise": (0.0, "experiments/td3"),
    "revert_below": (0.0, "experiments/revert-below"),
    "noise_correlation": (0.0, "experiments/exploration-noise"),
    "noise_hold_sigma": (0.0, "experiments/exploration-noise"),
    "noise_hold_segments": (1, "experiments/exploration-noise"),
    "warm_candidates": (1, "experiments/warm-start-choices"),
    "warm_subsets": (False, "experiments/warm-start-choices"),
    "warm_npcs": (0, "experiments/warm-start-choices"),
    "actor_lr": (0.0, "experiments/actor-lr"),
    "near_miss": (0.0, "experiments/near-miss"),
    "safety": (0.0, "experiments/safety-critic"),
}
# the network shapes a retired option gave a run's checkpoint (what evaluating it must rebuild)
NETWORK_SHAPES = ("share_actor", "twin_critics")


def _off(name: str, value: Any) -> bool:
    off = RETIRED[name][0]
    if value is None or value == off:
        return True
    if isinstance(value, (list, tuple)):  # a per-dimension sigma of zeros
        return all(v == off for v in value)
    return False


def split_retired(flat: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """A saved flat config as (today's options, the retired options it holds at a value other than off)."""
    kept = {k: v for k, v in flat.items() if k not in RETIRED}
    retired = {k: v for k, v in flat.items() if k in RETIRED and not _off(k, v)}
    return kept, retired


def retired_error(names: list[str], what: str) -> ConfigError:
    where = ", ".join(f"{n} ({RETIRED[n][1]}/)" for n in names)
    return ConfigError(
        f"{what}: FailMaker no longer has the option(s) {where}: their studies ended 'not a "
        "default' and the options were retired; runs trained with them still evaluate, replay, "
        "regress and report, but do not train on (train a new run without them)"
    )


def check_not_retired(names, what: str) -> None:
    """ConfigError naming each retired option among `names` (a user's flags or --config keys, or a
    saved run's TrainConfig.retired) and its study: nothing trains with one."""
    found = sorted(n for n in names if n in RETIRED)
    if found:
        raise retired_error(found, what)
