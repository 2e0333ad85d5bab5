"""Does a run whose restarts train as one batch deliver what it delivered when they trained one
after another? Trains the same configuration per seed with two checkouts of FailMaker (this one and
an older one, e.g. a `git worktree` of main before batches), evaluates both on the test episodes and
prints one row per seed: the delivered restart, its validation score, test failure %, and whether the
delivered actors are the same tensors.

    python experiments/batched-restarts/compare.py --old /path/to/old/checkout --out /tmp/batched \\
        --seeds 0 1 2 -- --world particle --npcs 1 --restarts 3 --episodes 3000
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parents[2]


def failmaker(checkout: Path, *args: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    r = subprocess.run([sys.executable, "-m", "failmaker.cli", *args], env=env, capture_output=True, text=True)
    if r.returncode:
        sys.exit(f"failmaker {' '.join(args)} ({checkout}): exit {r.returncode}\n{r.stderr[-2000:]}")
    return r.stdout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path, required=True, help="the older checkout (restarts one after another)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--test-seed", type=int, default=2019)
    ap.add_argument("train_args", nargs=argparse.REMAINDER, help="after --: `failmaker train` options")
    a = ap.parse_args()
    extra = [x for x in a.train_args if x != "--"]
    print(f"- command: `python experiments/batched-restarts/compare.py {' '.join(sys.argv[1:])}`")
    print(f"- date: {time.strftime('%Y-%m-%dT%H:%M:%S')}; old checkout {a.old}; test seed {a.test_seed}\n")
    print("| seed | code | wall s | delivered restart | its score | player % | NPC % | natural % | same actors |")
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |")
    for seed in a.seeds:
        rows = {}
        for name, checkout in (("before (one after another)", a.old), ("batched", HERE)):
            run = a.out / name.split()[0] / f"s{seed}"
            start = time.perf_counter()
            failmaker(checkout, "train", *extra, "--seed", str(seed), "--quiet", "--workers", "1", "--out", str(run))
            wall = time.perf_counter() - start
            m = json.loads(failmaker(HERE, "evaluate", str(run), "--test-seed", str(a.test_seed), "--json"))
            summary = json.loads((run / "train_summary.json").read_text())
            actors = torch.load(run / "checkpoints" / "final.pt", weights_only=True)["maddpg"]["actors"]
            rows[name] = (wall, summary, m, actors)
        (_, _, _, first), (_, _, _, second) = rows.values()
        same = first.keys() == second.keys() and all(torch.equal(first[k], second[k]) for k in first)
        for name, (wall, s, m, _) in rows.items():
            print(
                f"| {seed} | {name} | {wall:.0f} | {s.get('selected_restart', 0)} | {s.get('selected_score')} | "
                f"{m['player_failure_pct']:.1f} | {max(m['npc_failure_pct']):.1f} | {m['natural_failure_pct']:.1f} | "
                f"{'yes' if same else 'no'} |"
            )


if __name__ == "__main__":
    main()
