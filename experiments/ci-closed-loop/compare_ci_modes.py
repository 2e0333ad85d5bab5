"""How often open-loop (replay) and closed-loop CI give different contributor classes.

For each run, the failed test episodes of `evaluate` (test seed 2019) go through CI twice:
kept NPCs replay their recorded actions, or act again with the trained policies. Prints a
Markdown table of the share of failed episodes whose classes differ, and the class counts.

    python experiments/ci-closed-loop/compare_ci_modes.py runs/reproduce-driving/driving-failmaker-n2-s{0,1,2}
        --episodes 1000
"""

import argparse
import datetime as dt
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from failmaker.algo.credit import identify_contributors
from failmaker.evaluation.evaluate import Run, run_test_episodes

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--episodes", type=int, default=1000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(
        f"`python experiments/ci-closed-loop/compare_ci_modes.py {' '.join(map(str, args.runs))} --episodes "
        f"{args.episodes}`, "
        f"{dt.date.today().isoformat()}\n"
    )
    print(
        "| run | failed test episodes | classes differ | replay classes (NPC 1, NPC 2, …): count | closed-loop "
        "classes: count |"
    )
    print("|---|---:|---:|---|---|")
    for path in args.runs:
        run = Run.load(path)
        ep = run_test_episodes(run, args.episodes)
        failed = ep.select(np.nonzero(ep.player_failed)[0])
        K = run.cfg.algo.K
        kw = dict(noise=np.zeros(failed.act.shape), actor=lambda obs, _: run.agent.act(obs))
        a = identify_contributors(run.world, run.player, failed, K, "replay", **kw)
        b = identify_contributors(run.world, run.player, failed, K, "closed-loop", **kw)
        differ = (a != b).any(axis=1)
        fmt = lambda c: ", ".join(f"{k}: {v}" for k, v in sorted(Counter(map(tuple, c.tolist())).items()))
        pct = 100 * differ.mean() if len(differ) else 0.0
        print(f"| {path.name} | {len(differ)} | {differ.sum()} ({pct:.1f}%) | {fmt(a)} | {fmt(b)} |")
