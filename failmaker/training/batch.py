"""Several independent runs trained as one batch (issue 54): the restarts of a run, which
pipeline.py packs, and a grid's cells of other seeds (grid/jobs.py). Each
run is a Trainer with its own streams, buffer, networks and folder; here they play their rounds in
one rollout (R x B episodes per world step), re-run their failed episodes in one CI rollout per
level, and update in the same batched matmuls (algo/maddpg.update_runs). A run alone is a batch of
one, and a run inside a batch draws, stores, samples and steps exactly what it would alone, so a
finished run stays a valid restart or warm source whichever way it was trained. Selection stays per
run (Trainer.validate); what a run delivers is chosen by training/pipeline.py."""

from __future__ import annotations

import time

import numpy as np
from tqdm import tqdm

from failmaker.algo.credit import identify_contributors
from failmaker.algo.maddpg import act_runs, update_runs
from failmaker.envs.rollout import Episodes, rollout, split_runs
from failmaker.errors import ConfigError
from failmaker.training.run_folder import CURVE_WINDOW
from failmaker.training.warm_start import start_warm


def check_batch(trainers: list) -> None:
    """Runs train together only where one world and one player serve them all and every round and
    update falls on the same episode: the same configuration but for the seed and restarts, at the
    same episode."""
    free = ("seed", "restart", "restarts")  # (restarts: what a run delivers, not how it trains)
    options = lambda t: {k: v for k, v in t.cfg.flat().items() if k not in free}
    base = options(trainers[0])
    for t in trainers[1:]:
        if options(t) != base or t.episode != trainers[0].episode:
            raise ConfigError(
                f"runs {trainers[0].out} and {t.out} cannot train as one batch: other options or another episode"
            )


def _cat_init(inits: list[dict]) -> dict:
    return inits[0] if len(inits) == 1 else {k: np.concatenate([i[k] for i in inits]) for k in inits[0]}


def play_round(trainers: list, n: int) -> list[Episodes]:
    """Lines 2-21 of Algorithm 1 for n episodes of every run, simulated at once; returns each run's."""
    t0, R = trainers[0], len(trainers)
    world, player, agents, profile = t0.world, t0.player, [t.agent for t in trainers], t0.profile
    T = world.cfg.horizon
    inits, noises = [], []
    for t in trainers:  # (each run's draws in the order it makes them alone)
        inits.append(t.world.sample_initial_states(t.rng_env, n))
        noises.append(t.exploration_noise(n, T))
    noise = noises[0] if R == 1 else np.concatenate(noises)
    with profile("rollout"):
        ep = rollout(world, player, _cat_init(inits), lambda obs, s: act_runs(agents, obs) + noise[:, s])
    with profile("CI re-runs"):
        classes = contributors(trainers, ep, noise)
    parts = split_runs(ep, R)
    for r, t in enumerate(trainers):
        cls = classes[r * n : (r + 1) * n]
        with profile("rewards and buffer"):
            t.store(parts[r], cls)
        t._log(parts[r], cls)
        t.history.append((inits[r], parts[r].act, cls))  # enough to rebuild the buffers on resume
        t.episode += n
        t._update_credit += n * t.cfg.budget.updates_per_episode
    _updates(trainers)
    return parts


def _updates(trainers: list) -> None:
    """Every run's updates of the round (the same count for each: one config, one round size);
    a run whose buffer is short of warmup skips the step, as it would alone."""
    t0 = trainers[0]
    while t0._update_credit >= 1.0:
        ready = []
        for t in trainers:
            t._update_credit -= 1.0
            if len(t.buffer) >= max(t.cfg.learner.warmup, 1):
                ready.append(t)
        if ready:
            with t0.profile("minibatch"):
                batches = [t.sample() for t in ready]
            with t0.profile("update"):
                update_runs([t.agent for t in ready], batches, [t.updates >= t.cfg.learner.actor_delay for t in ready])
            for t in ready:
                t.updates += 1


def contributors(trainers: list, ep: Episodes, noise: np.ndarray) -> np.ndarray:
    """Classes (R B, N) of every run's episodes (run r's B after run r - 1's): CI for failed ones, in
    one batch of re-runs per level, zeros where the player survived."""
    t0, R = trainers[0], len(trainers)
    cfg, world = t0.cfg, t0.world
    total = ep.player_fail_step.shape[0]
    failed = np.nonzero(ep.player_failed)[0]
    classes = np.zeros((total, world.n), dtype=np.int64)
    if failed.size and cfg.spec.ci:
        owner = failed // (total // R)  # the run of each failed episode (ascending)
        agents = [t.agent for t in trainers]
        actor = lambda obs, rows: act_runs(agents, obs, np.bincount(owner[rows], minlength=R).tolist())
        classes[failed] = identify_contributors(
            world, t0.player, ep.select(failed), cfg.algo.K, cfg.algo.ci_mode, actor=actor, noise=noise[failed]
        )
    elif failed.size:  # without CI every NPC counts as a class-1 contributor
        classes[failed] = ep.present[failed, 1:].astype(np.int64)
    return classes


def play_agents(world, player, agents: list, inits: list[dict]) -> list[Episodes]:
    """Each agent's deterministic policy on its own initial states inits[r], all in one rollout."""
    ep = rollout(world, player, _cat_init(inits), lambda obs, s: act_runs(agents, obs))
    return split_runs(ep, len(agents))


def validate_runs(trainers: list) -> None:
    """Every run's deterministic policy on its validation episodes (restarts share them), in one
    rollout; each run keeps its own best (Trainer.validate)."""
    t0 = trainers[0]
    with t0.profile("validation"):
        played = play_agents(t0.world, t0.player, [t.agent for t in trainers], [t._val_init for t in trainers])
        scores = [t.score_episodes(part) for t, part in zip(trainers, played)]
    for t, score in zip(trainers, scores):
        t.validate(score)


def train_batch(trainers: list, warms: list | None = None) -> list[dict]:
    """Train every run's M episodes together (going on from where resumed runs stopped, all at one
    episode); warms[r]: run r's warm-start candidates or None. Returns each run's summary entries of
    the training itself; each run's checkpoints/latest.pt holds it all. A run's wall time is the
    batch's."""
    check_batch(trainers)
    t0, cfg = trainers[0], trainers[0].cfg
    for t in trainers[1:]:  # one world and one player serve the batch (a player is bound to its world)
        t.world, t.player = t0.world, t0.player
    warms = warms or [None] * len(trainers)
    for t in trainers:
        if t.out is not None and t.episode == 0 and not t._resumed:
            t._prepare_out()
    starts = [time.perf_counter() - t._wall_before for t in trainers]
    batch = f" x{len(trainers)}" if len(trainers) > 1 else ""
    bar = tqdm(
        total=cfg.budget.episodes,
        initial=t0.episode,
        disable=not t0.progress,
        unit="ep",
        dynamic_ncols=True,
        desc=f"{cfg.method} n{cfg.npcs} s{cfg.seed}{batch}",
    )
    every = cfg.budget.checkpoint_every
    next_ckpt = (t0.episode // every + 1) * every
    warmed = [t for t, w in zip(trainers, warms) if w is not None]
    for t, w in zip(trainers, warms):  # (a resumed run that had a checkpoint holds its actors already)
        if w is not None:
            start_warm(t, w)
    if warmed and cfg.selection.every:
        validate_runs(warmed)  # the started policy competes for delivery too
    while t0.episode < cfg.budget.episodes:
        n = min(cfg.budget.parallel_episodes, cfg.budget.episodes - t0.episode)
        play_round(trainers, n)
        p, q = t0.recent_rates()
        bar.update(n)
        bar.set_postfix_str(
            f"player fail {p:5.1f}% | NPC fail {q:5.1f}% (last {CURVE_WINDOW}{', run 1' if batch else ''})"
        )
        if cfg.selection.every and t0.episode % cfg.selection.every < n:
            validate_runs(trainers)
        if t0.out is not None and t0.episode >= next_ckpt:
            for t, start in zip(trainers, starts):
                t.save("latest.pt", time.perf_counter() - start)
            next_ckpt += every
    bar.close()
    summaries = []
    for t, start in zip(trainers, starts):
        t.wall = time.perf_counter() - start
        summaries.append(t.summary())
        if t.out is not None:
            t.save("latest.pt", t.wall)
    return summaries
