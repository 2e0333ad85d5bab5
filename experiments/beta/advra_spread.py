"""Over how many steps AdvRA spreads a failed episode's unit adversarial reward (eq. 3-4), for a
trained run's test episodes: r̄ᵗ ∝ g = exp(−β d) with d the player–NPC distance, so the effective
number of steps 1 / Σ pₜ² (pₜ the share of step t) is the episode's length where g hardly varies and
1 where it is all paid at one step. Per β asked for, with the distances the NPC kept (NPC 1).

    python experiments/beta/advra_spread.py runs/particle-failmaker-n1-s0 --beta 2 8 --episodes 300
"""

import argparse
from pathlib import Path

import numpy as np

from failmaker.algo.credit import allocate_adversarial_reward
from failmaker.evaluation.evaluate import Run, run_test_episodes


def spread(dist: np.ndarray, active: np.ndarray, beta: float) -> np.ndarray:
    """Effective number of steps of each episode's r̄ (dist, active: (F, T)), the lone NPC as i*."""
    classes = np.ones((dist.shape[0], 1), dtype=np.int64)
    p = allocate_adversarial_reward(classes, dist[:, :, None], active, beta)[:, :, 0]  # sums to 1 (eq. 3)
    return 1.0 / (p**2).sum(axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--beta", type=float, nargs="+", default=[2.0])
    ap.add_argument("--episodes", type=int, default=300)
    a = ap.parse_args()
    run = Run.load(a.run)
    ep = run_test_episodes(run, a.episodes)
    failed = ep.player_failed
    if not failed.any():
        raise SystemExit(f"{a.run}: the player never failed in {a.episodes} test episodes")
    d, act = ep.dist[failed, :, 0], ep.active[failed]
    lengths = act.sum(axis=1)
    kept = np.where(act, d, np.inf).min(axis=1)
    print(
        f"{a.run.name}: {int(failed.sum())} failed of {a.episodes} test episodes, {lengths.mean():.1f} steps on "
        f"the mean; NPC 1's distance to the player {(d * act).sum() / act.sum():.2f} on the mean, closest "
        f"{kept.mean():.2f} on the mean"
    )
    for beta in a.beta:
        print(f"  beta {beta:g}: r̄ spread over {spread(d, act, beta).mean():.1f} effective steps")


if __name__ == "__main__":
    main()
