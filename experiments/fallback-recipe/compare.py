"""Per seed, side by side: the fallback recipe (today's default for a world without train_defaults)
and the paper's configuration (`--preset paper`, the fallback before 2026-12-25), from two sweeps'
table1.json of the same world, seeds and test episodes. Cost: Good Agent's personal return minus the
method's, on the same seed and configuration."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def rows(path: Path, label: str) -> list[str]:
    t = json.loads(Path(path).read_text())
    out = []
    for n_key, by_method in t["table"].items():
        good = {e["seed"]: e for e in by_method.get("good", {}).get("per_seed", [])}
        for method, entry in by_method.items():
            for e in entry["per_seed"]:
                ret = sum(e["personal_return"]) / len(e["personal_return"])
                g = good.get(e["seed"])
                cost = "" if g is None else f"{sum(g['personal_return']) / len(g['personal_return']) - ret:.1f}"
                out.append(
                    f"| {label} | {n_key} | {method} | {e['seed']} | {e['test_seed']} | "
                    f"{e['player_failure_pct']:.1f} | {max(e['npc_failure_pct']):.1f} | "
                    f"{e['natural_failure_pct']:.1f} | {cost} |"
                )
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tables", nargs="+", help="LABEL=path/to/table1.json")
    a = p.parse_args()
    print("| config | N | method | seed | test seed | player % | worst NPC % | natural % | personal-reward cost |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|")
    for spec in a.tables:
        label, _, path = spec.partition("=")
        print("\n".join(rows(Path(path), label)))
