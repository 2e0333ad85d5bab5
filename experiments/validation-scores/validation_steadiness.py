"""How steady each run's held-out validation score is once it has learned: over the checks after
episode AFTER (train_summary.json `validation_scores`: natural failure % less NPC failure %, on the
run's 200 validation episodes), their lowest, mean and highest score and how many were 100, beside
the score the delivered policy confirmed on 1000 further episodes.

    python experiments/validation-scores/validation_steadiness.py runs/ --runs 'particle-*-n1-s*' --after 15000
"""

import argparse
from pathlib import Path

from failmaker.io import read_json


def row(run: Path, after: int) -> str | None:
    summary = run / "train_summary.json"
    if not summary.is_file():
        return None
    s = read_json(summary, "train summary")
    late = [v for e, v in s.get("validation_scores") or [] if e > after]
    if not late:
        return None
    top = sum(v >= 100.0 for v in late)
    confirmed = s.get("confirm_score")
    confirmed = "–" if confirmed is None else f"{confirmed:.1f}"
    return (
        f"| {run.name} | {len(late)} | {min(late):.1f} | {sum(late) / len(late):.1f} | {max(late):.1f} | "
        f"{top} | {s.get('selected_episode', '–')} | {confirmed} |"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root", type=Path, help="a folder of run folders")
    ap.add_argument("--runs", default="*", help="glob of the run folders' names")
    ap.add_argument("--after", type=int, default=0, help="count only the checks after this episode")
    a = ap.parse_args()
    rows = [r for run in sorted(a.root.glob(a.runs)) if run.is_dir() and (r := row(run, a.after))]
    if not rows:
        raise SystemExit(f"no run under {a.root} matching {a.runs!r} has validation checks after episode {a.after}")
    print(
        f"| run | checks after episode {a.after} | lowest | mean | highest | at 100 | delivered episode | "
        "confirmed on 1000 |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
