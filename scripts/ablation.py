"""results/driving/ablation.md: what each naturalness option does to Good Agent and FailMaker.

    python scripts/ablation.py --variants residual residual-lr --seeds 0 1
    python scripts/ablation.py --table-only --variants paper residual residual-lr

One `failmaker sweep --methods good failmaker --npcs 1 2` per variant (a re-run skips
finished cells); each row adds one change to the row it names as its base.
"""

from __future__ import annotations

import argparse
import datetime as dt
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np

from failmaker.io import read_json, write_text
from failmaker.precision import describe

# name: (what changes, --config options, --world-opt options)
VARIANTS: dict[str, tuple[str, list[str], list[str]]] = {
    "paper": ("the paper's configuration (direct [acceleration, steering] actions)", [], []),
    "residual": ("NPC action = 0.5 x residual on a lane-keeping IDM driver; actors start at the zero action",
                 ["actor_zero_init=true"], ["npc_control=residual"]),
    "residual-lr": ("residual, and lr 1e-3", ["actor_zero_init=true", "lr=0.001"], ["npc_control=residual"]),
    "residual-explore": ("residual, and exploration noise per dimension in physical units: sigma 0.6 on "
                         "acceleration (1.2 m/s^2 after the 0.5 scale), 0.1 on steering (0.0125 rad, which a car survives)",
                         ["actor_zero_init=true", "noise_sigma=[0.6,0.1]"], ["npc_control=residual"]),
    "direct-steer-noise": ("direct actions, exploration noise per dimension: sigma 0.2 on acceleration, 0.05 on "
                           "steering (0.0125 rad)", ["noise_sigma=[0.2,0.05]"], []),
    "residual-full": ("residual-explore with residual_scale 1 (the policy can undo the base driver entirely)",
                      ["actor_zero_init=true", "noise_sigma=[0.6,0.1]"], ["npc_control=residual", "residual_scale=1.0"]),
    "residual-bootstrap": ("residual, and bootstrap at the player's failure",
                           ["actor_zero_init=true", "player_failure_end=bootstrap"], ["npc_control=residual"]),
}
METHODS = ("good", "failmaker")


def sweep_cmd(variant: str, n: int, seeds: list[int], root: Path, workers: int, world: str,
              methods: tuple[str, ...] = METHODS) -> list[str]:
    _, cfg, wopt = VARIANTS[variant]
    cmd = ["failmaker", "sweep", "--world", world, "--npcs", str(n), "--methods", *methods,
           "--seeds", *map(str, seeds), "--workers", str(workers), "--quiet", "--out", str(root / f"{variant}-n{n}")]
    if cfg:
        cmd += ["--config", *cfg]
    if wopt:
        cmd += ["--world-opt", *wopt]
    return cmd


def cell(root: Path, variant: str, world: str, method: str, n: int, seeds: list[int]) -> list[dict] | None:
    out = []
    for s in seeds:
        f = root / f"{variant}-n{n}" / "runs" / f"{world}-{method}-n{n}-s{s}" / "eval" / "episodes1000-seed2019.json"
        if variant == "paper" and method == "failmaker" and not f.exists():  # the same runs as the precision table's bf16
            f = Path("runs/precision") / f"{world}-n{n}-bf16" / "runs" / f"{world}-{method}-n{n}-s{s}" / "eval" / "episodes1000-seed2019.json"
        if not f.exists():
            return None
        out.append(read_json(f))
    return out


def fmt(vals) -> str:
    a = np.asarray(vals, dtype=float)
    return f"{a.mean():.1f} ({a.min():.1f}–{a.max():.1f})"


def table(root: Path, variants: list[str], world: str, seeds: list[int]) -> str:
    lines = ["| variant | method | N | player failure % | worst NPC failure % | natural failure % | player failed by | per seed: player / NPCs / natural |",
             "|---|---|---|---|---|---|---|---|"]
    for v in variants:
        for n in (1, 2):
            for m in METHODS:
                rs = cell(root, v, world, m, n, seeds)
                if rs is None:
                    continue
                kinds = rs[0]["failure_kinds"]["player"]
                split = ", ".join(f"{k} {np.mean([r['failure_kinds']['player'][k] for r in rs]):.1f}"
                                  for k in kinds if k not in ("npc_drove_in", "player_drove_in"))
                per = "; ".join(f"s{r['seed']}: {r['player_failure_pct']:.1f} / "
                                f"{'+'.join(f'{x:.1f}' for x in r['npc_failure_pct'])} / {r['natural_failure_pct']:.1f}"
                                for r in rs)
                lines.append(f"| {v} | {m} | {n} | {fmt([r['player_failure_pct'] for r in rs])} | "
                             f"{fmt([max(r['npc_failure_pct']) for r in rs])} | {fmt([r['natural_failure_pct'] for r in rs])} | "
                             f"{split} | {per} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--world", default="driving")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--runs", type=Path, default=Path("runs/ablation"))
    ap.add_argument("--out", type=Path, default=Path("results/driving/ablation.md"))
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--paper-methods", nargs="+", default=list(METHODS), choices=list(METHODS),
                    help="methods of the 'paper' variant (FailMaker's paper rows may come from results/precision.md)")
    args = ap.parse_args()
    cmds = [sweep_cmd(v, n, args.seeds, args.runs, args.workers, args.world,
                      tuple(args.paper_methods) if v == "paper" else METHODS)
            for v in args.variants for n in (1, 2)]
    if not args.table_only:
        for c in cmds:
            print("+", shlex.join(c), flush=True)
            subprocess.run(c, check=True)
    text = "\n".join([
        f"# Naturalness ablation: {args.world} world", "",
        f"- command: `{shlex.join(['python', *sys.argv])}`",
        f"- date: {dt.date.today().isoformat()}; {describe()}; {args.workers} workers, 1 torch thread each",
        f"- seeds {args.seeds}, 1000 test episodes per run (test seed 2019); cells: mean (worst–best seed)",
        "- variants:", *[f"  - `{v}`: {VARIANTS[v][0]}" for v in args.variants],
        *(["- rows of `paper` methods not run here (--paper-methods) are the same configuration's bf16 runs of "
            "results/precision.md (runs/precision)"] if set(args.paper_methods) != set(METHODS) else []),
        "- sweeps:", *[f"  - `{shlex.join(c)}`" for c in cmds], "",
        table(args.runs, args.variants, args.world, args.seeds), "",
    ])
    write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
