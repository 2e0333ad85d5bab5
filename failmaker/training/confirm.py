"""Confirming the delivered policy on episodes of its own (the `confirm_episodes` option).

A run with select_every delivers the policy that scored best on its validation episodes (200 in
the built-in worlds), best of some twenty validations, and with restarts best of their best too.
At 99 % failure a 200-episode score cannot tell 99.0 from 99.9 (two episodes), and the highest of
many such scores is mostly the luckiest (experiments/confirm/confirm.md: a policy that scored 100.0
there failed the player naturally in 99.0 % of the test episodes). So, with confirm_episodes C,
every policy the run could deliver is played once more on C initial states drawn from a stream of
their own (not the validation or test ones):

- the run's kept validated policies (its WARM_CANDIDATES_KEPT best), and with restarts each
  restart's;
- with a warm start of every NPC, each source run's kept policies, copied to the NPCs as the
  warm start copies them (the start the run could have taken).

The validation pick stays unless another scores strictly higher there (ties keep it). final.pt
then holds the confirmed actors (its critics are those of the validated policy they replace), and
`validated` keeps what the validation alone delivered, which is what a run warm-started from this
one starts from: its start is chosen on its own validation episodes, so it is the same with or
without confirmation here.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import NamedTuple

import numpy as np
from tqdm import tqdm

from failmaker.config.options import WARM_CANDIDATES_KEPT
from failmaker.errors import CheckpointError, ConfigError
from failmaker.io import load_checkpoint
from failmaker.training.agent import build_agent
from failmaker.training.batch import play_agents
from failmaker.training.folders import restart_path
from failmaker.training.warm_start import source_candidates, source_path, warm_restarts

CONFIRM_STREAM = 7920  # confirmation draws from (seed, 7920); validation from (seed, 7919), tests from (2019, k)
SUMMARY_KEYS = ("confirm_episodes", "confirm_scores", "confirmed", "confirm_score")  # its train_summary.json entries


class Candidate(NamedTuple):
    """A policy the run could deliver."""

    label: str  # "<folder>@<episode>", or "... (warm start)"
    actors: dict  # the NPCs' actor state dict
    score: float | None  # its validation score; None for a warm source's policy (not validated here)
    restart: int
    episode: int
    maddpg: dict  # the MADDPG state it is delivered with (its critics are that state's)


def confirm_initial_states(world, cfg) -> dict[str, np.ndarray]:
    """The run's confirmation episodes: drawn from the seed alone, so every restart shares them."""
    return world.sample_initial_states(
        np.random.default_rng([cfg.seed, CONFIRM_STREAM]), cfg.selection.confirm_episodes
    )


def _kept(path: Path) -> tuple[list[dict], dict]:
    """A finished run's kept validated policies and its delivered MADDPG state (one read of final.pt)."""
    ck = load_checkpoint(path / "checkpoints" / "final.pt")
    cands = ck.get("candidates")
    if not isinstance(cands, list) or not isinstance(ck.get("maddpg"), dict):
        raise CheckpointError(
            f"{path}: final.pt keeps no validated policies to confirm (a run saved before they "
            "were kept); train it again or pass --config confirm_episodes=0"
        )
    return [c for c in cands if isinstance(c, dict) and "actors" in c], ck["maddpg"]


def candidates(trainer, own: dict) -> list[Candidate]:
    """Every policy the run could deliver: the run's own first (best validated first), then each
    restart's, then each warm source's; `own` is this run's own validated policy."""
    cfg, out = trainer.cfg, trainer.out
    found = [
        Candidate(f"{_folder(trainer, 0)}@{c['episode']}", c["actors"], c["score"], 0, int(c["episode"]), own["maddpg"])
        for c in trainer.candidates
    ]
    for k in range(1, cfg.selection.restarts):  # (restarts need a run folder: TrainConfig and train_restarts say so)
        path = restart_path(out, k)
        kept, maddpg = _kept(path)
        found += [
            Candidate(f"{path.name}@{c['episode']}", c["actors"], c["score"], k, int(c["episode"]), maddpg)
            for c in kept
        ]
    if cfg.warm is not None:
        found += warm_candidates(trainer, own["maddpg"])
    return found


def warm_candidates(trainer, maddpg: dict) -> list[Candidate]:
    """Each warm source's kept policies as this run's actors (every NPC warm), episode 0, delivered
    with `maddpg`'s critics."""
    cfg = trainer.cfg
    scratch = build_agent(cfg, trainer.world)
    found = []
    for r in range(warm_restarts(cfg)):
        try:
            found_here = source_candidates(
                cfg, trainer.world, source_path(cfg, trainer.out, r), limit=WARM_CANDIDATES_KEPT
            )
        except (ConfigError, CheckpointError) as exc:  # e.g. a resumed run whose source was moved away
            raise type(exc)(
                f"{exc}; the confirmation plays the warm start's kept policies too: put the source "
                "back and resume the run (what it trained is saved in checkpoints/latest.pt)"
            ) from None
        for label, weights, biases in found_here:
            scratch.warm_start_actors(weights, biases)
            found.append(
                Candidate(f"{label} (warm start)", copy.deepcopy(scratch.actors.state_dict()), None, 0, 0, maddpg)
            )
    return found


def deliver_confirmed(trainer, own: dict) -> dict:
    """Play every candidate on the confirmation episodes and deliver the best (ties: the validation
    pick, then the first listed); returns the summary's entries. trainer.selected is the validation
    pick (with restarts: deliver_best_restart's) and becomes the confirmed one; `own` is this run's
    own validated policy (whose critics a candidate of this run is delivered with)."""
    cfg, agent = trainer.cfg, trainer.agent
    init = confirm_initial_states(trainer.world, cfg)
    picked = trainer.selected
    k0 = int(picked.get("restart", 0))
    pick_label = f"{_folder(trainer, k0)}@{picked['episode']}"
    others = [c for c in candidates(trainer, own) if c.label != pick_label]
    # a slow player makes this minutes per candidate: a bar of its own
    bar = tqdm(
        total=1 + len(others),
        disable=not trainer.progress,
        unit="policy",
        dynamic_ncols=True,
        desc=f"confirm on {cfg.selection.confirm_episodes} ep",
    )

    policies = [picked["maddpg"]["actors"], *(c.actors for c in others)]
    played = play_policies(trainer, init, policies, bar.update)
    agent.load_state_dict(picked["maddpg"])
    best_score, best = played[0], None  # None: the validation pick
    scores = [[pick_label, picked["score"], best_score]]
    for c, score in zip(others, played[1:]):
        scores.append([c.label, c.score, score])
        if score > best_score:
            best_score, best = score, c
    bar.close()
    entries = dict(
        zip(
            SUMMARY_KEYS,
            (cfg.selection.confirm_episodes, scores, pick_label if best is None else best.label, best_score),
        )
    )
    trainer.validated = {
        "episode": int(picked["episode"]),
        "restart": k0,
        "actors": copy.deepcopy(picked["maddpg"]["actors"]),
    }
    if best is None:  # the validation pick stands
        agent.load_state_dict(picked["maddpg"])
        trainer.selected = {**picked, "confirm_score": best_score}
        return entries
    agent.load_state_dict({**best.maddpg, "actors": best.actors})
    val = best.score
    if val is None:  # a warm source's policy: its score on this run's validation episodes
        val = round(trainer.validation_score(), 4)
    trainer.selected = {
        "episode": best.episode,
        "score": val,
        "restart": best.restart,
        "maddpg": copy.deepcopy(agent.state_dict()),
        "confirm_score": best_score,
    }
    return {**entries, "selected_episode": best.episode, "selected_score": val, "selected_restart": best.restart}


CONFIRM_BATCH = 4096  # episodes a confirmation rollout plays at once (candidates x confirm_episodes)


def play_policies(trainer, init: dict[str, np.ndarray], policies: list[dict], done=lambda n: None) -> list[float]:
    """Each policy's (actors state dict) score on the episodes `init`, several policies in one
    rollout (batch.play_agents; each scores what it scores alone)."""
    per = max(1, CONFIRM_BATCH // max(1, next(iter(init.values())).shape[0]))
    scores = []
    for lo in range(0, len(policies), per):
        chunk = policies[lo : lo + per]
        agents = []
        for actors in chunk:
            a = copy.deepcopy(trainer.agent)
            a.actors.load_state_dict(actors)
            agents.append(a)
        played = play_agents(trainer.world, trainer.player, agents, [init] * len(chunk))
        scores += [round(trainer.score_episodes(part), 4) for part in played]
        done(len(chunk))
    return scores


def _folder(trainer, k: int) -> str:
    if trainer.out is None:  # a run trained without a folder (train(cfg)): no restarts, no warm source
        return "run"
    return restart_path(trainer.out, k).name if k else trainer.out.name
