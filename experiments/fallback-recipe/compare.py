"""Per seed, side by side, cells of several sweeps' table1.json (LABEL=path) of the same world, seeds and
test episodes: player, worst NPC and natural failure % on the test episodes, and the personal-reward cost
(Good Agent's personal return minus the method's, on the same seed and sweep). Written for the fallback
recipe against the paper's configuration; the studies after it add columns: --scores, the NPCs' mean
personal return and the confirmation score the run was delivered on (natural % less NPC %, or r_hat
summed for Good Agent: the number a choice between the sweeps' options is made on; the test columns are
only judged); --ci, CI's share of failures that no single NPC reproduces (N >= 2)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _confirm_score(run: str) -> str:
    path = Path(run) / "train_summary.json"
    if not path.is_file():
        return ""
    s = json.loads(path.read_text())
    score = s.get("confirm_score", s.get("selected_score"))
    return "" if score is None else f"{score:.1f}"


def rows(path: Path, label: str, scores: bool = False, ci: bool = False) -> list[str]:
    t = json.loads(Path(path).read_text())
    out = []
    for n_key, by_method in t["table"].items():
        good = {e["seed"]: e for e in by_method.get("good", {}).get("per_seed", [])}
        for method, entry in by_method.items():
            for e in entry["per_seed"]:
                ret = sum(e["personal_return"]) / len(e["personal_return"])
                g = good.get(e["seed"])
                cost = "" if g is None else f"{sum(g['personal_return']) / len(g['personal_return']) - ret:.1f}"
                cells = [label, n_key, method, str(e["seed"]), str(e["test_seed"])]
                cells += [f"{e['player_failure_pct']:.1f}", f"{max(e['npc_failure_pct']):.1f}"]
                cells += [f"{e['natural_failure_pct']:.1f}"] + ([f"{ret:.1f}"] if scores else []) + [cost]
                if scores:
                    cells.append(_confirm_score(e["run"]))
                if ci:
                    c = e.get("contributors")
                    cells.append("" if c is None else f"{c['needs_several_pct']:.1f}")
                out.append("| " + " | ".join(cells) + " |")
    return out


def header(scores: bool = False, ci: bool = False) -> list[str]:
    cols = ["config", "N", "method", "seed", "test seed", "player %", "worst NPC %", "natural %"]
    cols += ["return", "cost", "confirmation score"] if scores else ["personal-reward cost"]
    cols += ["% of failures needing several NPCs (CI)"] if ci else []
    return ["| " + " | ".join(cols) + " |", "|" + "---|" * 3 + "---:|" * (len(cols) - 3)]


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tables", nargs="+", help="LABEL=path/to/table1.json")
    p.add_argument("--scores", action="store_true", help="add the personal return and the confirmation score")
    p.add_argument("--ci", action="store_true", help="add CI's share of failures needing several NPCs")
    a = p.parse_args()
    print("\n".join(header(a.scores, a.ci)))
    for spec in a.tables:
        label, _, path = spec.partition("=")
        print("\n".join(rows(Path(path), label, a.scores, a.ci)))
