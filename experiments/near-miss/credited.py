"""How many training episodes of each run folder were credited as failures and as near misses: a near
miss is a survived episode (player_failed 0) whose contributor classes are not all 0 (curve.csv).

    python experiments/near-miss/credited.py RUN_FOLDER [RUN_FOLDER ...]
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

if __name__ == "__main__":
    print("| run | training episodes | player failed | near misses credited |")
    print("|---|---:|---:|---:|")
    for run in sys.argv[1:]:
        rows = list(csv.DictReader((Path(run) / "curve.csv").open()))
        failed = sum(int(r["player_failed"]) for r in rows)
        near = sum(1 for r in rows if r["player_failed"] == "0" and set(r["contributor_classes"].split()) != {"0"})
        print(f"| {Path(run).name} ({Path(run).parent.name}) | {len(rows)} | {failed} | {near} |")
