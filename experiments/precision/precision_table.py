"""experiments/precision/precision.md: FailMaker trained in fp32 and in bf16, side by side, on 3 seeds.

    python experiments/precision/precision_table.py                    # particle N=1, driving N=1 and N=2
    python experiments/precision/precision_table.py --workers 2 --seeds 0 1 2

Each (world, N, precision) is one `failmaker sweep --methods failmaker` (a re-run skips the
cells already finished); the table reads their eval JSONs and train_summary.json wall times.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

from failmaker.config.hardware import describe
from failmaker.evaluation.evaluate import saved_evaluation
from failmaker.io import read_json, write_text

CASES = [("particle", 1), ("driving", 1), ("driving", 2)]
# control: the same fp32 training with 2 torch threads (another summation order in the matmuls,
# nothing else changed) shows how far numerics alone move a run
CONTROL = ("driving", 1, "fp32-2threads")


def sweep_cmd(world: str, n: int, precision: str, seeds: list[int], root: Path, workers: int) -> list[str]:
    return [
        "failmaker",
        "sweep",
        "--world",
        world,
        "--npcs",
        str(n),
        "--methods",
        "failmaker",
        "--seeds",
        *map(str, seeds),
        "--precision",
        precision,
        "--workers",
        str(workers),
        "--quiet",
        "--out",
        str(root / f"{world}-n{n}-{precision}"),
    ]


def control_cmds(seeds: list[int], root: Path) -> list[list[str]]:
    world, n, tag = CONTROL
    out = []
    for s in seeds:
        run = root / f"{world}-n{n}-{tag}" / "runs" / f"{world}-failmaker-n{n}-s{s}"
        out.append(
            [
                "failmaker",
                "train",
                "--world",
                world,
                "--npcs",
                str(n),
                "--seed",
                str(s),
                "--precision",
                "fp32",
                "--threads",
                "2",
                "--quiet",
                "--out",
                str(run),
            ]
        )
        out.append(["failmaker", "evaluate", str(run), "--episodes", "1000", "--json"])
    return out


def rows(world: str, n: int, precision: str, seeds: list[int], root: Path) -> dict:
    out = root / f"{world}-n{n}-{precision}"
    per = []
    for s in seeds:
        run = out / "runs" / f"{world}-failmaker-n{n}-s{s}"
        ev = saved_evaluation(run, 1000)
        if ev is None:
            sys.exit(f"{run}: no evaluation of the finished run (failmaker evaluate {run} --episodes 1000)")
        wall = read_json(run / "train_summary.json", "train summary")["wall_time_s"]
        per.append(
            {
                "seed": s,
                "player": ev["player_failure_pct"],
                "npc": ev["npc_failure_pct"],
                "natural": ev["natural_failure_pct"],
                "wall": wall,
                "precision": ev.get("precision"),
            }
        )
    return {"world": world, "n": n, "precision": precision, "per_seed": per}


def fmt(vals: list[float]) -> str:
    a = np.asarray(vals, dtype=float)
    return f"{a.mean():.1f} ± {a.std(ddof=1) if len(a) > 1 else 0.0:.1f} ({a.min():.1f}–{a.max():.1f})"


def table(results: list[dict]) -> str:
    lines = [
        "| world | N | precision | player failure % | each NPC failure % | natural failure % | training wall s | per "
        "seed (player / NPC / natural %) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        p = r["per_seed"]
        npcs = "; ".join(fmt([x["npc"][i] for x in p]) for i in range(r["n"]))
        seeds = "; ".join(
            f"s{x['seed']}: {x['player']:.1f} / {'+'.join(f'{v:.1f}' for v in x['npc'])} / {x['natural']:.1f}"
            for x in p
        )
        lines.append(
            f"| {r['world']} | {r['n']} | {r['precision']} | {fmt([x['player'] for x in p])} | {npcs} | "
            f"{fmt([x['natural'] for x in p])} | {fmt([x['wall'] for x in p])} | {seeds} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--runs", type=Path, default=Path("runs/precision"))
    ap.add_argument("--out", type=Path, default=Path("experiments/precision/precision.md"))
    ap.add_argument("--table-only", action="store_true", help="only rebuild the table from finished sweeps")
    args = ap.parse_args()
    cmds = [sweep_cmd(w, n, p, args.seeds, args.runs, args.workers) for w, n in CASES for p in ("fp32", "bf16")]
    cmds += control_cmds(args.seeds, args.runs)
    for c in cmds if not args.table_only else []:
        if c[1] == "train" and (Path(c[-1]) / "checkpoints" / "final.pt").exists():
            continue  # finished earlier
        print("+", shlex.join(c), flush=True)
        subprocess.run(c, check=True, stdout=subprocess.DEVNULL if c[1] == "evaluate" else None)
    results = [rows(w, n, p, args.seeds, args.runs) for w, n in CASES for p in ("fp32", "bf16")]
    results.insert(3, rows(*CONTROL, args.seeds, args.runs))
    me = shlex.join(["python", *sys.argv])
    text = "\n".join(
        [
            "# FailMaker in fp32 and in bf16 (mixed precision)",
            "",
            f"- command: `{me}` "
            + (
                "(the table, from the finished runs below; without --table-only it runs them first)"
                if args.table_only
                else "(it runs the sweeps below, then reads their eval JSONs)"
            ),
            f"- date: {dt.date.today().isoformat()}; {platform.machine()}, {os.cpu_count()} cores; {describe()}",
            f"- {args.workers} worker(s), 1 torch thread each; 1000 test episodes per run (test seed 2019); "
            "mean ± std over seeds (min–max); wall time is the training's, from train_summary.json",
            "- sweeps and the control runs (fp32, 2 torch threads: wall time not comparable):",
            *[f"  - `{shlex.join(c)}`" for c in cmds],
            "",
            table(results),
            "",
        ]
    )
    write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
