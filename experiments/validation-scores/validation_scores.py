"""What a warm-started run's fine-tuning did on its held-out validation: each run's score (natural
failure % less NPC failure %, train_summary.json `validation_scores`) at its start, just before and
after the actors' first update (actor_delay), its best afterwards and the episode it delivered.

    python experiments/validation-scores/validation_scores.py runs/cutin/runs --runs 'driving-*-n[23]-s*'
"""

import argparse
from pathlib import Path

from failmaker.io import read_json
from failmaker.training.setup import load_config


def row(run: Path) -> str | None:
    summary, config = run / "train_summary.json", run / "config.json"
    if not (summary.is_file() and config.is_file()):
        return None
    s, cfg = read_json(summary, "train summary"), load_config(run)
    scores = s.get("validation_scores") or []
    if not scores or not cfg.warm.source:
        return None
    upe, delay = cfg.budget.updates_per_episode, cfg.learner.actor_delay  # actor_delay counts network updates
    before = [v for e, v in scores if e * upe <= delay]
    after = [(e, v) for e, v in scores if e * upe > delay]
    if not before or not after:
        return None
    best_e, best = max(after, key=lambda ev: (ev[1], ev[0]))
    chosen = s.get("selected_episode")
    start = "yes" if chosen is not None and chosen * upe <= delay else "no"
    return (
        f"| {run.name} | {scores[0][1]:.1f} | {before[-1]:.1f} | {after[0][1]:.1f} (@{after[0][0]}) "
        f"| {best:.1f} (@{best_e}) | {chosen} | {start} |"
    )


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", type=Path, help="a folder of run folders")
    ap.add_argument("--runs", default="*", help="glob of the run folders' names")
    args = ap.parse_args()
    rows = [r for r in (row(p) for p in sorted(args.root.glob(args.runs))) if r]
    print(
        "| run | start | last before the actors learn | first after | best after | delivered episode | "
        "delivered its start |"
    )
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows) if rows else "| (no warm-started run with validation scores) | | | | | | |")
