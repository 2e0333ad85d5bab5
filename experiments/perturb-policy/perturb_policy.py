"""Is a trained NPC policy fragile? Natural failure % with its actors' weights perturbed.

    python experiments/perturb-policy/perturb_policy.py runs/ablation/natural-long-n2/runs/driving-failmaker-n2-s1

Each weight tensor gets Gaussian noise of sigma rel x mean |w| of that tensor (two draws per
level); the run's delivered policy (checkpoints/final.pt) plays the first test initial states.
If small perturbations keep the figure, a policy that collapses in training has moved far,
not a little.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from failmaker.evaluation.evaluate import Run, run_test_episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+")
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--levels", type=float, nargs="+", default=[0.01, 0.03, 0.1])
    args = ap.parse_args()
    print("| run | unperturbed natural % | " + " | ".join(f"rel {r:g}: two draws" for r in args.levels) + " |")
    print("|---|---:|" + "---|" * len(args.levels))
    for path in args.runs:
        run = Run.load(path)
        base = {k: v.clone() for k, v in run.agent.actors.state_dict().items()}
        natural = lambda: 100 * run_test_episodes(run, args.episodes).natural_failed.mean()
        cells = [f"{natural():.1f}"]
        for rel in args.levels:
            draws = []
            for rep in range(2):
                g = torch.Generator().manual_seed(rep)
                run.agent.actors.load_state_dict(
                    {
                        k: v + rel * v.abs().mean() * torch.randn(v.shape, generator=g) if v.is_floating_point() else v
                        for k, v in base.items()
                    }
                )
                draws.append(f"{natural():.1f}")
            cells.append(" / ".join(draws))
        run.agent.actors.load_state_dict(base)
        print(f"| {path} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
