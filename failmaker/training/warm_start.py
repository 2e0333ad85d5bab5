"""Warm starts: a run's NPC actors begin as another run's (e.g. N = 2 from a trained N = 1).

The source is a finished run of the same world, options, NPC control and network sizes with
no more NPCs. NPC j of the new run starts as the source's NPC j mod n_src; the observation
features the source did not have (the extra NPCs') start at zero weight, so at the first
step every NPC acts exactly as the source NPC would with the others unseen. It needs a world
whose NPC observation with N NPCs begins with its one-NPC observation (`npc_obs_grows`).

A run with select_every keeps the actors of its best validated policies (`keep_candidate`); a
run started from it tries several on its own validation episodes and starts from the best
(`start_warm`): those of independent restarts of the one-NPC run (warm_restarts), because the
best attack for one NPC need not be the best start for two. Restarts validate on the source's
held-out states (drawn from the seed alone). Training the sources is training/pipeline.py's job.
"""

from __future__ import annotations

import copy
from pathlib import Path

import torch

from failmaker.config.options import WARM_CANDIDATES_KEPT, WARM_N1, TrainConfig
from failmaker.config.presets import WARM_KNOBS, warm_defaults
from failmaker.envs import make_world
from failmaker.envs.registry import world_spec
from failmaker.errors import CheckpointError, ConfigError
from failmaker.io import load_checkpoint
from failmaker.training.folders import run_name
from failmaker.training.setup import load_config, make_config


def source_config(cfg: TrainConfig, restart: int = 0) -> TrainConfig:
    """The configuration of warm_start "n1"'s source (or of its restart r): this one with one NPC,
    no warm start, and the fine-tuning knobs at their cold defaults where they hold the warm ones."""
    warm = warm_defaults(world_spec(cfg.world).train_defaults, cfg.budget.episodes)
    d = {
        **cfg.flat(),
        "npcs": 1,
        "K": None,
        "warm_start": "",
        "warm_restarts": None,
        "restart": restart,
        "restarts": cfg.selection.restarts if not restart else 1,
    }  # (the source's restarts are warm_restarts' too)
    for k in WARM_KNOBS:
        if k in warm and d[k] == warm[k]:
            d[k] = None
    return make_config(**d)


def warm_restarts(cfg: TrainConfig) -> int:
    """How many one-NPC runs a warm start chooses among (1 without a warm start)."""
    return cfg.warm.restarts if cfg.warm is not None else 1


def source_path(cfg: TrainConfig, out: Path | None = None, restart: int = 0) -> Path:
    """cfg.warm.source with "{seed}" and "{method}" filled in (a sweep: one source per cell); "n1":
    the one-NPC run's folder (or its restart's) next to `out`, named as `failmaker train` and the
    grids name runs."""
    if cfg.warm.source == WARM_N1:
        if out is None:
            raise ConfigError("warm_start 'n1' trains its source next to the run folder: the run needs one")
        src = source_config(cfg, restart)
        return Path(out).parent / run_name(world_spec(cfg.world).name, src.method, 1, src.seed, src.restart)
    try:
        return Path(cfg.warm.source.format(seed=cfg.seed, method=cfg.method))
    except (KeyError, IndexError, ValueError) as exc:
        raise ConfigError(
            f"warm_start {cfg.warm.source!r}: only {{seed}} and {{method}} may be filled in ({exc})"
        ) from None


def check_world(cfg: TrainConfig, world) -> None:
    if not getattr(world, "npc_obs_grows", False):
        raise ConfigError(
            f"warm_start {cfg.warm.source}: the {cfg.world} world does not declare that an NPC's "
            "observation with more NPCs begins with its one-NPC observation (World.npc_obs_grows), "
            "which a warm start from a run with fewer NPCs needs"
        )


def keep_candidate(
    candidates: list[dict], episode: int, score: float, actors: dict, keep: int = WARM_CANDIDATES_KEPT
) -> None:
    """Keep a validated policy's actors among the run's `keep` best (ties: the later), best first,
    so that a run warm-started from this one can choose among them (and confirmation play them)."""
    candidates.append(
        {"episode": int(episode), "score": float(score), "actors": {k: v.detach().clone() for k, v in actors.items()}}
    )
    candidates.sort(key=lambda c: (c["score"], c["episode"]), reverse=True)
    del candidates[keep:]


def _layers(actors: dict, n_layers: int, where: str) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    try:
        return (
            [actors[f"weights.{k}"].float() for k in range(n_layers)],
            [actors[f"biases.{k}"].float() for k in range(n_layers)],
        )
    except (KeyError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{where} holds no actors of {n_layers} layers ({type(exc).__name__}: {exc})") from None


def source_candidates(
    cfg: TrainConfig, world, path: Path, limit: int = 1
) -> list[tuple[str, list[torch.Tensor], list[torch.Tensor]]]:
    """The source run's delivered actors and, up to `limit` in all, its next-best validated ones:
    ("<source folder>@<episode>", weights, biases per layer stacked over its NPCs), checked."""
    where = f"warm_start {path}"
    if not (path / "config.json").is_file():
        raise ConfigError(f"{where}: not a run folder (no config.json)")
    src = load_config(path)
    if src.world != cfg.world:
        raise ConfigError(f"{where}: a run of world {src.world!r}, this run's is {cfg.world!r}")
    if src.npcs > cfg.npcs:
        raise ConfigError(f"{where}: a run with {src.npcs} NPCs; a warm start needs no more than this run's {cfg.npcs}")
    if src.npcs < cfg.npcs:  # (a source with as many NPCs reads the same observations)
        check_world(cfg, world)
    if tuple(src.learner.hidden) != tuple(cfg.learner.hidden) or src.retired.get("share_actor"):
        raise ConfigError(
            f"{where}: its actors are {list(src.learner.hidden)}"
            f"{' (one shared actor)' if src.retired.get('share_actor') else ''}, this run's "
            f"{list(cfg.learner.hidden)}"
        )
    # the options must agree, except those whose defaults change with N (the particle arena)
    spec_defaults = lambda n: make_world(cfg.world, n).cfg.to_dict()
    by_n = {k for k, v in spec_defaults(src.npcs).items() if spec_defaults(cfg.npcs).get(k) != v}
    mine = make_world(cfg.world, cfg.npcs, cfg.world_config).cfg.to_dict()
    theirs = make_world(src.world, src.npcs, src.world_config).cfg.to_dict()
    differ = sorted(k for k in set(mine) | set(theirs) if k not in by_n and mine.get(k) != theirs.get(k))
    if differ:
        raise ConfigError(
            f"{where}: world options differ ({', '.join(differ[:6])}); the actions would mean something else"
        )
    final = path / "checkpoints" / "final.pt"
    ck = load_checkpoint(final)
    n_layers = len(cfg.learner.hidden) + 1
    sel, maddpg, cands = ck.get("selected"), ck.get("maddpg"), ck.get("candidates")
    actors = maddpg.get("actors") if isinstance(maddpg, dict) else None
    if isinstance(ck.get("validated"), dict):  # a confirmed source: start from what its validation delivered
        sel = ck["validated"]
        actors = sel.get("actors")
    delivered = int(sel["episode"]) if isinstance(sel, dict) and "episode" in sel else -1
    label = lambda e: f"{path.name}@{e}"
    if (
        isinstance(sel, dict)
        and 0 < int(sel.get("restart", 0)) < warm_restarts(cfg)
        and isinstance(cands, list)
        and cands
    ):
        # a source with restarts delivers one of them, which this run reads from its own folder
        # (warm_restarts): the source offers its own best validated actors (its first kept candidate)
        delivered, actors = int(cands[0]["episode"]), cands[0].get("actors")
    out = [(label(delivered), *_layers(actors, n_layers, str(final)))]
    # a run saved before candidates were kept offers its delivered policy alone
    for c in cands if isinstance(cands, list) else []:
        if len(out) >= limit:
            break
        if isinstance(c, dict) and c.get("episode") != delivered:
            out.append((label(int(c["episode"])), *_layers(c.get("actors"), n_layers, f"{final} (candidate)")))
    src_dim = make_world(cfg.world, src.npcs, src.world_config).npc_obs_dim
    for _, weights, _ in out:
        if weights[0].shape[1] != src_dim:
            raise CheckpointError(
                f"{where}: its actors read {weights[0].shape[1]} features, not the {src.npcs}-NPC "
                f"observation's {src_dim}"
            )
    return out


def start_warm(trainer, candidates: list) -> None:
    """Start the trainer's NPC actors from the candidate that scores best on its validation
    episodes (ties: the earlier tried, the delivered policy first)."""
    agent = trainer.agent
    if trainer._val_init is None or len(candidates) == 1:
        agent.warm_start_actors(*candidates[0][1:])
        return
    cold = [copy.deepcopy(net.state_dict()) for net in (agent.actors, agent.target_actors)]
    scores = []
    for label, weights, biases in candidates:
        _start_from(agent, cold, weights, biases)
        value = trainer.validation_score()
        trainer.warm_choice.append([label, round(value, 4)])
        scores.append(value)
    best = max(range(len(candidates)), key=lambda i: scores[i])  # ties: the first tried
    _start_from(agent, cold, *candidates[best][1:])


def _start_from(agent, cold: list[dict], weights, biases) -> None:
    """The agent's actors back at `cold`, then every NPC warm from (weights, biases)."""
    for net, sd in zip((agent.actors, agent.target_actors), cold):
        net.load_state_dict(sd)
    agent.warm_start_actors(weights, biases)
