"""Issue 9's bars against the committed results: per seed, met or missed, and whether each source
was measured with today's defaults (the sources are the tables `failmaker reproduce` / `sweep` wrote).

    python tools/bars.py                      # markdown to stdout
    python tools/bars.py -o results/bars.md
    python tools/bars.py --candidate experiments/merge-cut-in-guards/cut_in_guard_*.json -o /tmp/bars_candidate.md

A bar holds only where it holds on every seed of its source (a result must hold on every seed);
fewer than 3 seeds is marked. A source whose training or world config differs from what the same
cell gets today says how ("alpha 100 → 300"; "not recorded": a knob added after it was measured).
"Most natural" compares FailMaker with each other method that has a personal reward and an
adversarial reward, seed by seed; where FailMaker is behind, it gives the 95 % interval of the
difference (Newcombe's, from the two Wilson intervals) and whether it excludes 0. Two intervals can
overlap while that of their difference excludes 0; and the best rival is the largest of several
noisy values, so its lead is biased upward (nothing here corrects for that).
--candidate judges a would-be default before it is one: the bars of the given tables' world that
have no player of their own, each against those tables only (their lines then say how they differ
from today's defaults); the other bars are left out.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from failmaker.config.methods import METHOD_LABELS, METHODS
from failmaker.config.retired import RETIRED
from failmaker.envs import make_world
from failmaker.evaluation.metrics import difference_ci
from failmaker.grid.merge import MACHINE_RESOLVED, config_at
from failmaker.training.setup import make_config

sys.path.insert(0, str(Path(__file__).resolve().parent))  # its sibling, the list of bars
from bar_list import BARS, Bar  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RIVALS = tuple(m for m, s in METHODS.items() if s.personal and s.adversarial and m != "failmaker")


def load(path: str) -> dict | None:
    f = ROOT / path
    return json.loads(f.read_text()) if f.is_file() else None


def cells(tables: list[dict], npcs: int, method: str) -> dict[int, dict]:
    """seed -> that seed's evaluation (the first table that has it)."""
    found: dict[int, dict] = {}
    for t in tables:
        for e in t["table"].get(f"N={npcs}", {}).get(method, {}).get("per_seed", []):
            found.setdefault(int(e["seed"]), e)
    return found


def stale(have: dict, world_have: dict | None, bar: Bar) -> list[str]:
    """How a source's config of this cell (merge.config_at) differs from today's defaults of it; the
    device and precision `auto` resolves per machine are stated beside it, not compared."""
    now = {
        k: v
        for k, v in make_config(world=bar.world, npcs=bar.npcs, **bar.config).flat().items()
        if k not in ("method", "seed", "npcs", "world_config", *MACHINE_RESOLVED)
    }
    out = [f"{k} {have.get(k, '(not recorded)')} → {now[k]}" for k in sorted(now) if have.get(k, now[k]) != now[k]]
    out += [f"{k} {have[k]} (a retired study option, {RETIRED[k][1]}/)" for k in sorted(have) if k in RETIRED]
    if world_have is not None:
        world_now = make_world(bar.world, bar.npcs, {}).cfg.to_dict()
        out += [
            f"world.{k} {world_have[k]} → {world_now[k]}"
            for k in sorted(world_now)
            if k in world_have and world_have[k] != world_now[k]
        ]
    return out


def judge(bar: Bar, tables: list[dict]) -> tuple[list[str], bool]:
    """Per-seed lines and whether the bar holds on every seed."""
    own = cells(tables, bar.npcs, bar.method)
    lines, ok = [], True
    for s in bar.seeds:
        if s not in own:
            ok = False
            lines.append(f"seed {s}: not measured — MISSED")
            continue
        e, why = own[s], []
        if bar.player_min is not None and e["player_failure_pct"] < bar.player_min:
            why.append(f"player {e['player_failure_pct']:.1f} < {bar.player_min:g}")
        if bar.player_max is not None and e["player_failure_pct"] > bar.player_max:
            why.append(f"player {e['player_failure_pct']:.1f} > {bar.player_max:g}")
        if bar.npc_max is not None and max(e["npc_failure_pct"]) > bar.npc_max:
            why.append(f"worst NPC {max(e['npc_failure_pct']):.1f} > {bar.npc_max:g}")
        if bar.natural_min is not None and e["natural_failure_pct"] < bar.natural_min:
            why.append(f"natural {e['natural_failure_pct']:.1f} < {bar.natural_min:g}")
        text = (
            f"player {e['player_failure_pct']:.1f}, worst NPC {max(e['npc_failure_pct']):.1f}, "
            f"natural {e['natural_failure_pct']:.1f}"
        )
        if bar.most_natural:
            rivals = {m: cells(tables, bar.npcs, m).get(s) for m in RIVALS}
            rivals = {m: r for m, r in rivals.items() if r is not None}
            if not rivals:
                why.append("no other method with a personal reward measured on this seed")
            else:
                best = max(rivals, key=lambda m: rivals[m]["natural_failure_pct"])
                r = rivals[best]
                gap = e["natural_failure_pct"] - r["natural_failure_pct"]
                rival = f"{METHOD_LABELS[best]} {r['natural_failure_pct']:.1f}"
                text = f"natural {e['natural_failure_pct']:.1f}; best rival {rival}"
                if gap < 0:
                    lo, hi = difference_ci(
                        e["natural_failure_pct"],
                        e["ci95"]["natural_failure_pct"],
                        r["natural_failure_pct"],
                        r["ci95"]["natural_failure_pct"],
                    )
                    why.append(
                        f"behind by {-gap:.1f} (difference 95 % interval {lo:.2f} to {hi:.2f}: "
                        + ("excludes 0)" if hi < 0 else "includes 0)")
                    )
                text += f" (of {len(rivals)} measured)"
        if bar.above is not None:
            ref = cells(tables, bar.npcs, bar.above[0]).get(s)
            if ref is None:
                why.append(f"no {METHOD_LABELS[bar.above[0]]} cell on this seed")
            else:
                want = ref["natural_failure_pct"] + bar.above[1]
                text += f"; {METHOD_LABELS[bar.above[0]]} natural {ref['natural_failure_pct']:.1f}"
                if e["natural_failure_pct"] < want:
                    why.append(f"natural {e['natural_failure_pct']:.1f} < {want:.1f}")
        ok &= not why
        lines.append(f"seed {s}: {text} — {'met' if not why else 'MISSED: ' + '; '.join(why)}")
    return lines, ok


def candidate_bars(paths: list[str]) -> tuple[Bar, ...]:
    """The bars of the tables' world without a player of their own, each judged on `paths` alone."""
    worlds = set()
    for p in paths:
        t = load(p)
        world = (t or {}).get("meta", {}).get("train_config", {}).get("world")
        if world is None:
            raise SystemExit(f"--candidate {p}: not a table `failmaker sweep` or `reproduce` wrote")
        worlds.add(world)
    if len(worlds) > 1:
        raise SystemExit(f"--candidate: tables of more than one world ({', '.join(sorted(worlds))})")
    return tuple(replace(b, sources=tuple(paths)) for b in BARS if b.world in worlds and not b.config)


def report(bars=BARS, made_by="python tools/bars.py -o results/bars.md", of="the committed results") -> str:
    out = [
        f"# Issue 9's bars against {of}",
        "",
        f"Made by `{made_by}` from the tables named under each bar "
        "(their commands and dates are in them); per seed, 1000 test episodes.",
        "",
    ]
    for bar in bars:
        found = {src: load(src) for src in bar.sources}
        tables = [t for t in found.values() if t is not None]
        lines, ok = judge(bar, tables)
        verdict = "**met on every seed**" if ok else "**not met**"
        if ok and len(bar.seeds) < 3:  # issue 9 asks for 3 seeds
            verdict = f"**met on the {len(bar.seeds)} seed{'s' if len(bar.seeds) > 1 else ''} measured** (fewer than 3)"
        out += [f"## {bar.name}", "", f"{verdict} (seeds {', '.join(map(str, bar.seeds))})", ""]
        out += [f"- {line}" for line in lines]
        for src, t in found.items():
            if t is None or f"N={bar.npcs}" not in t["table"]:  # a candidate's table of other N
                continue
            have, world_have = config_at(t["meta"], bar.world, bar.npcs)
            d = stale(have, world_have, bar)
            out.append(
                f"- source `{src}` ({t['meta'].get('date', '?')[:10]}): "
                + ("today's defaults" if not d else "not today's defaults: " + "; ".join(d))
                + f" ({have['precision']} on {have['device']})"
            )
        out += [f"- source `{src}`: not measured (no such file)" for src, t in found.items() if t is None] + [""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", type=Path, help="write the markdown here (default: stdout)")
    ap.add_argument(
        "--candidate",
        nargs="+",
        metavar="JSON",
        help="judge these tables' world's bars against them alone (a would-be default)",
    )
    args = ap.parse_args(argv)
    if args.candidate:
        made_by = "python tools/bars.py --candidate " + " ".join(args.candidate)
        text = report(
            candidate_bars(args.candidate),
            made_by + (f" -o {args.out}" if args.out else ""),
            "a candidate default (the tables named, alone)",
        )
    else:
        text = report()
    if args.out is None:
        sys.stdout.write(text + "\n")
    else:
        tmp = args.out.with_suffix(args.out.suffix + ".tmp")
        tmp.write_text(text + "\n")
        tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
