"""Episode 0 of a warm start, every way: each source candidate with every set of NPCs warm (the
others at their cold start), scored as the run's validation scores it (natural failure % less
the % of episodes in which an NPC failed), on the run's own validation episodes. No training.

    python experiments/warm-start-choices/warm_subsets.py runs/a300-r3/runs --npcs 3 --seeds 0 1 2 [--method
        failmaker] [--test 1000]
        [--source 'runs/a300-r3/runs/driving-failmaker-n2-s{seed}']

RUNS holds the warm start's one-NPC sources (driving-<method>-n1-s<seed>[-r<k>]); the N-NPC
configuration is the source's with N NPCs and today's warm-start defaults, or RUNS/…-n<N>-s<seed>'s
own when that run exists. `warm_subsets` tries a greedy part of these (one NPC dropped at a
time); this prints all 2^N - 1 sets, so that the greedy choice can be checked against the best.
--test E also plays each on evaluate's E test episodes (test seed 2019) and prints the worst NPC's
failure %: how well the 200 validation episodes rank the starts. Each line ends with its test
natural failure % and worst NPC failure % then.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import torch

from failmaker.config.options import TrainConfig
from failmaker.envs.rollout import rollout
from failmaker.evaluation.evaluate import TEST_SEED, test_initial_states
from failmaker.training.setup import load_config
from failmaker.training.trainer import Trainer
from failmaker.training.warm_start import cold_actors, source_candidates, source_path, start_from


def config(runs: Path, method: str, n: int, seed: int, source: str = "") -> TrainConfig:
    run = runs / f"driving-{method}-n{n}-s{seed}"
    if (run / "config.json").exists() and not source:
        return load_config(run)
    d = load_config(runs / f"driving-{method}-n1-s{seed}").to_dict()
    # the warm-start knobs back to "the world's default" for N NPCs
    d.update(
        npcs=n,
        K=None,
        warm_start=source or "n1",
        warm_restarts=None,
        warm_subsets=None,
        restarts=None,
        actor_delay=None,
        actor_anchor=None,
    )
    return TrainConfig.from_dict(d)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path)
    ap.add_argument("--npcs", type=int, default=3)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--method", default="failmaker")
    ap.add_argument(
        "--source",
        default="",
        help="another warm start than 'n1': a run folder, '{seed}' filled in (e.g. RUNS/driving-failmaker-n2-s{seed})",
    )
    ap.add_argument("--test", type=int, default=0, help="also play each start on this many test episodes")
    args = ap.parse_args()
    n = args.npcs
    print(
        "seed candidate NPCs_warm score natural_% any_NPC_failed_% player_%"
        + (" test_natural_% test_worst_NPC_%" if args.test else "")
    )
    for seed in args.seeds:
        cfg = config(args.runs, args.method, n, seed, args.source)
        t = Trainer(cfg, args.runs / f"driving-{args.method}-n{n}-s{seed}", progress=False)
        cold = cold_actors(t.agent)
        cands = [
            c for r in range(cfg.warm.restarts) for c in source_candidates(cfg, t.world, source_path(cfg, t.out, r))
        ]
        best = {}
        for cand in cands:
            name = cand[0]
            for k in range(n, 0, -1):
                for npcs in itertools.combinations(range(n), k):
                    start_from(t.agent, cold, cand, npcs)
                    with torch.no_grad():
                        ep = rollout(t.world, t.player, t._val_init, lambda obs, _t: t.agent.act(obs))
                    nat, npc = 100 * ep.natural_failed.mean(), 100 * ep.npc_failed.any(axis=1).mean()
                    score = t.score_episodes(ep)
                    warm = " ".join(str(j + 1) for j in npcs)
                    best[(name, warm)] = score
                    line = (
                        f"s{seed} {name} [{warm}] {score:.1f} {nat:.1f} {npc:.1f} {100 * ep.player_failed.mean():.1f}"
                    )
                    if args.test:
                        with torch.no_grad():
                            te = rollout(
                                t.world,
                                t.player,
                                test_initial_states(t.world, args.test, TEST_SEED),
                                lambda obs, _t: t.agent.act(obs),
                            )
                        line += f" {100 * te.natural_failed.mean():.1f} {100 * te.npc_failed.mean(axis=0).max():.1f}"
                    print(line, flush=True)
        (name, warm), score = max(best.items(), key=lambda kv: kv[1])
        every = max(s for (c, w), s in best.items() if w == " ".join(str(j + 1) for j in range(n)))
        print(f"s{seed} best: {name} NPCs [{warm}] warm, {score:.1f} (every NPC warm at best: {every:.1f})")


if __name__ == "__main__":
    main()
