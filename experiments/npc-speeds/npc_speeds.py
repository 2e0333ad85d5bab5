"""Mean speed of each car over a driving run's test episodes (the episodes `evaluate` runs).

python experiments/npc-speeds/npc_speeds.py runs/reproduce-driving/driving-good-n2-s0 --episodes 200
"""

import argparse
from pathlib import Path

import numpy as np
import torch

from failmaker.evaluation.evaluate import Run, run_test_episodes

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--episodes", type=int, default=200)
    args = ap.parse_args()
    torch.set_num_threads(1)
    run = Run.load(args.run)
    ep = run_test_episodes(run, args.episodes)
    speed = np.hypot(np.diff(ep.px, axis=1), np.diff(ep.py, axis=1)) / run.world.cfg.dt  # (B, T, A)
    played = ep.active[:, :, None]
    mean = (speed * played).sum(axis=1) / played.sum(axis=1)  # per episode and car
    ref = run.world.reference
    print(
        f"{args.run.name}, {args.episodes} test episodes: mean speed (m/s) player {mean[:, 0].mean():.2f}, "
        + ", ".join(f"NPC {i} {mean[:, i].mean():.2f}" for i in range(1, mean.shape[1]))
        + f"; reference trip mean {(ref.s[-1] - ref.s[0]) / ref.duration:.2f}"
    )
