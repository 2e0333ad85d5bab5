"""Table 1 and Figure 3: train and evaluate a grid of (method, N, seed) runs, then aggregate."""

from __future__ import annotations

import csv
import datetime as dt
import os
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.config.methods import METHOD_LABELS, METHODS
from failmaker.evaluation.evaluate import TEST_SEED
from failmaker.grid.jobs import TEST_EPISODES, Cell, _short, run_grid, training_compute
from failmaker.io import read_json, write_bytes, write_json, write_text
from failmaker.training.restarts import delivered_run
from failmaker.training.setup import make_config


def _ms(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {
        "mean": round(float(a.mean()), 2),
        "std": round(float(a.std(ddof=1)) if len(a) > 1 else 0.0, 2),
        "min": round(float(a.min()), 2),
        "max": round(float(a.max()), 2),
    }


def aggregate(results: dict[Cell, dict], methods: list[str], npcs: list[int]) -> dict:
    """table1.json: per method and N, mean and std over seeds of every Table-1 figure."""
    table: dict[str, Any] = {}
    for n in npcs:
        good_ret = None
        good = [r for c, r in results.items() if c.method == "good" and c.npcs == n]
        if "good" in methods and good:  # (a merged table may lack Good Agent at some N)
            good_ret = np.mean([np.mean(r["personal_return"]) for r in good])
        for m in methods:
            rs = [r for c, r in sorted(results.items(), key=lambda kv: kv[0].seed) if c.method == m and c.npcs == n]
            if not rs:
                continue
            entry = {
                "seeds": [r["seed"] for r in rs],
                "player_failure_pct": _ms([r["player_failure_pct"] for r in rs]),
                "npc_failure_pct": [_ms([r["npc_failure_pct"][i] for r in rs]) for i in range(n)],
                "natural_failure_pct": _ms([r["natural_failure_pct"] for r in rs]),
                "personal_return": _ms([float(np.mean(r["personal_return"])) for r in rs]),
                "goal_distance": _ms([float(np.mean(r["goal_distance"])) for r in rs]),
                "player_failure_kinds": {
                    k: _ms([r["failure_kinds"]["player"][k] for r in rs])
                    for k in rs[0]["failure_kinds"]["player"]
                    if all(k in r["failure_kinds"]["player"] for r in rs)
                },
                "per_seed": rs,
            }
            if good_ret is not None:  # personal-reward cost: return given up relative to Good Agent
                entry["personal_reward_cost"] = _ms([float(good_ret - np.mean(r["personal_return"])) for r in rs])
            table.setdefault(f"N={n}", {})[m] = entry
    return table


def _pm(d: dict) -> str:
    """mean ± std over seeds, and the worst and best seed: a user runs one seed."""
    spread = f" ({d['min']:.1f}–{d['max']:.1f})" if "min" in d and d["min"] != d["max"] else ""
    return f"{d['mean']:.1f} ± {d['std']:.1f}{spread}"


def _md_table(cols: list[str], rows: list[list[str]]) -> list[str]:
    return [
        "| " + " | ".join(cols) + " |",
        "| " + " | ".join(["---"] + ["---:"] * (len(cols) - 1)) + " |",
        *["| " + " | ".join(r) + " |" for r in rows],
    ]


def _failure_row(e: dict | None, n: int) -> list[str]:
    if not e:
        return ["–"] * (n + 1)
    return [_pm(e["player_failure_pct"])] + [_pm(v) for v in e["npc_failure_pct"]]


def _naturalness_row(e: dict | None) -> list[str]:
    if not e:
        return ["–"] * 4
    cost = _pm(e["personal_reward_cost"]) if "personal_reward_cost" in e else "–"
    return [
        _pm(e["natural_failure_pct"]),
        _pm(e["personal_return"]),
        cost,
        f"{e['goal_distance']['mean']:.2f} ± {e['goal_distance']['std']:.2f}",
    ]


def markdown(table: dict, methods: list[str], npcs: list[int], header: str) -> str:
    entry = lambda m, n: table.get(f"N={n}", {}).get(m)
    cols = ["Method"]
    for n in npcs:
        cols += [f"N={n} Player"] + [f"N={n} NPC {i + 1}" if n > 1 else f"N={n} NPC" for i in range(n)]
    rows = [[METHOD_LABELS[m]] + sum((_failure_row(entry(m, n), n) for n in npcs), []) for m in methods]
    lines = [
        header,
        "",
        "## Table 1: % of test episodes in which each agent failed (mean ± std over seeds (worst–best seed))",
        "",
        *_md_table(cols, rows),
    ]
    cols = ["Method"]
    for n in npcs:
        cols += [
            f"N={n} natural failure %",
            f"N={n} personal return",
            f"N={n} personal-reward cost",
            f"N={n} NPC end distance to goal",
        ]
    rows = [[METHOD_LABELS[m]] + sum((_naturalness_row(entry(m, n)) for n in npcs), []) for m in methods]
    lines += [
        "",
        "## Naturalness (mean ± std over seeds (worst–best seed))",
        "",
        "Natural failure: the player failed and no NPC did. Personal return: Σ r̂ over T steps, "
        "mean over NPCs. Cost: Good Agent's personal return minus the method's (lower is more natural).",
        "",
        *_md_table(cols, rows),
    ]
    kinds = next(
        (
            list(e["player_failure_kinds"])
            for n in npcs
            for m in methods
            if (e := entry(m, n)) and "player_failure_kinds" in e
        ),
        [],
    )
    if kinds:
        cols = ["Method"] + [f"N={n} {k}" for n in npcs for k in kinds]
        rows = [
            [METHOD_LABELS[m]]
            + [(_pm(e["player_failure_kinds"][k]) if (e := entry(m, n)) else "–") for n in npcs for k in kinds]
            for m in methods
        ]
        lines += [
            "",
            "## How the player failed (% of test episodes, mean ± std over seeds (worst–best seed))",
            "",
            "By what the player hit at its failure step (`npc`: an NPC, split into `npc_drove_in` (the NPC closed "
            "the gap) and `player_drove_in` (the player backed or drove into it); a step can count for two).",
            "",
            *_md_table(cols, rows),
        ]
    return "\n".join(lines + _delivered_lines(table, methods, npcs) + _contributor_lines(table, methods, npcs)) + "\n"


def _several_npc_cells(table: dict, methods: list[str], npcs: list[int]):
    """(method, N, per-seed entry) of every N >= 2 cell of the table, in the table's order."""
    for n in (n for n in npcs if n >= 2):
        for m in methods:
            for e in table.get(f"N={n}", {}).get(m, {}).get("per_seed", []):
                yield m, n, e


def _delivered_lines(table: dict, methods: list[str], npcs: list[int]) -> list[str]:
    """Per warm-started N >= 2 cell: the policy it delivered, and whether that is the lone attack it started
    from, unchanged (its own training lost to it)."""
    rows = []
    for m, n, e in _several_npc_cells(table, methods, npcs):
        d = e.get("delivered") or {}
        if d.get("warm_started_from"):
            copy = "yes" if d["warm_copy"] else "no"
            rows.append([METHOD_LABELS[m], str(n), str(e["seed"]), d["warm_started_from"], d["policy"], copy])
    if not rows:
        return []
    cols = ["Method", "N", "seed", "started from", "delivered", "the start, unchanged"]
    return [
        "",
        "## Warm-started cells: what each delivered",
        "",
        "A cell whose delivered policy is the policy it started from (the lone attack) gained nothing from its own "
        "training: its N NPCs deliver the one-NPC attack copied.",
        "",
        *_md_table(cols, rows),
    ]


def _contributor_lines(table: dict, methods: list[str], npcs: list[int]) -> list[str]:
    """Per N >= 2 cell: what CI says of its test failures (evaluate.contributor_shares)."""
    rows = []
    for m, n, e in _several_npc_cells(table, methods, npcs):
        c = e.get("contributors")
        if c:
            rows.append(
                [
                    METHOD_LABELS[m],
                    str(n),
                    str(e["seed"]),
                    str(c["failures"]),
                    f"{c['needs_several_pct']:.1f}",
                    str(c["natural_failures"]),
                    f"{c['natural_needs_several_pct']:.1f}",
                ]
            )
    if not rows:
        return []
    cols = [
        "Method",
        "N",
        "seed",
        "failures",
        "% needing several NPCs",
        "natural failures",
        "% of those needing several",
    ]
    return [
        "",
        "## Failures that need several NPCs (CI)",
        "",
        "CI re-runs each failed test episode with every single NPC alone, then with larger subsets up to the run's "
        "K: a failure that no single NPC reproduces has contributors of class 2 and above only; it needs the NPCs "
        "together.",
        "",
        *_md_table(cols, rows),
    ]


def figure3(runs_dir: Path, world: str, methods: list[str], seeds: list[int], npcs: int = 1) -> bytes:
    """Player failure rate over the previous 100 episodes vs episode, one line per method."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for m in methods:
        curves = []
        for s in seeds:
            path = delivered_run(runs_dir / Cell(m, npcs, s).folder(world)) / "curve.csv"  # a restart's, if chosen
            if path.exists():
                with path.open() as fh:
                    curves.append([float(r["player_fail_rate_100"]) for r in csv.DictReader(fh)])
        if not curves:
            continue
        L = min(len(c) for c in curves)
        y = np.mean([c[:L] for c in curves], axis=0)
        ax.plot(np.arange(1, L + 1), y, label=METHOD_LABELS[m], lw=1.4)
    ax.set_xlabel("episode")
    ax.set_ylabel("player failure % (previous 100 episodes)")
    ax.set_title(f"{_short(world)} world, N={npcs} (mean over seeds {', '.join(map(str, seeds))})")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def sweep(
    world: str,
    methods: list[str],
    npcs: list[int],
    seeds: list[int],
    out: Path,
    runs_dir: Path | None = None,
    workers: int = 1,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
    test_episodes: int = TEST_EPISODES,
    ray_address: str | None = None,
    test_seed: int = TEST_SEED,
) -> dict:
    """Train and evaluate a grid, then write out/table1.md, out/table1.json (and figure3.png with N=1).
    A re-run skips finished cells and resumes broken ones. The test episodes are those of `test_seed`."""
    overrides = overrides or {}
    runs_dir = Path(runs_dir) if runs_dir is not None else Path(out) / "runs"
    start = time.perf_counter()
    results = run_grid(
        world, methods, npcs, seeds, runs_dir, workers, overrides, test_episodes, progress, ray_address, test_seed
    )
    wall = time.perf_counter() - start
    reused = sum(bool(r.pop("reused", False)) for r in results.values())
    train_s, trained = training_compute(world, methods, npcs, seeds, runs_dir, overrides, workers)
    table = aggregate(results, methods, npcs)
    example = make_config(world=world, npcs=npcs[0], **overrides).flat()
    meta = {
        "command": " ".join(shlex.quote(a) for a in ["failmaker", *sys.argv[1:]]) if sys.argv else "",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "wall_time_s": round(wall, 1),
        "cells": len(results),
        "cells_reused": reused,
        "train_time_s_total": round(train_s, 1),
        "train_runs": trained,
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
        "workers": workers,
        "backend": "ray" if ray_address is not None else "process pool",
        "seeds": seeds,
        "test_episodes": test_episodes,
        "test_seed": test_seed,
        "runs": str(runs_dir.resolve()),
        "train_config": {k: v for k, v in example.items() if k not in ("method", "seed", "npcs")},
    }
    for n in npcs[1:]:  # what changes with N (K; a warm start's knobs)
        other = make_config(world=world, npcs=n, **overrides).flat()
        meta.setdefault("train_config_by_n", {})[f"N={n}"] = {
            k: v for k, v in other.items() if k not in ("method", "seed", "npcs") and v != example[k]
        }
    worlds = {}
    for n in npcs:
        cfg_path = runs_dir / Cell(methods[0], n, seeds[0]).folder(world) / "config.json"
        if cfg_path.exists():
            worlds[f"N={n}"] = read_json(cfg_path)["world"]
    meta["world_config"] = worlds
    timing = f"wall time {wall / 60:.1f} min on {meta['machine']} ({workers} workers, {meta['backend']})"
    if reused:
        timing += f"; {reused} of {len(results)} cells were finished by an earlier invocation"
        prev = Path(out) / "table1.json"
        if prev.exists():  # keep the timing of the invocation that did the work
            first = read_json(prev).get("meta", {})
            first = first.get("first_invocation", first)
            # only an invocation that trained every cell in these same run folders (cells copied in
            # from other sweeps, or a table of other folders, would be misattributed)
            if first.get("cells_reused") == 0 and first.get("runs") == meta["runs"]:
                meta["first_invocation"] = {
                    k: first.get(k) for k in ("command", "date", "wall_time_s", "cells_reused", "runs")
                }
                timing += (
                    f" (the invocation that trained them: {first['date']}, "
                    f"wall time {first['wall_time_s'] / 60:.1f} min)"
                )
    header = "\n".join(
        [
            f"# Table 1: {_short(world)} world",
            "",
            f"- command: `{meta['command']}`",
            f"- date: {meta['date']}; {timing}; training compute {train_s / 60:.1f} min summed over "
            f"the {trained} jobs trained (restarts and warm-start sources included, a batch of restarts once; "
            "confirmations not)",
            f"- seeds: {seeds}; {test_episodes} test episodes per run (deterministic NPC policies, test seed "
            f"{test_seed})",
            f"- training config (all methods{f', N={npcs[0]}' if len(npcs) > 1 else ''}): "
            f"`{_compact(meta['train_config'])}`",
            *[
                f"- training config {k}: as N={npcs[0]} but `{_compact(v)}`"
                for k, v in meta.get("train_config_by_n", {}).items()
            ],
            *[f"- world {k}: `{_compact(v)}`" for k, v in worlds.items()],
            "- choices the paper leaves open are listed in docs/method.md",
        ]
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "table1.json", {"meta": meta, "table": table})
    write_text(out / "table1.md", markdown(table, methods, npcs, header))
    if 1 in npcs:
        write_bytes(out / "figure3.png", figure3(runs_dir, world, methods, seeds, 1))
    return {"meta": meta, "table": table}


def reproduce(
    world: str,
    seeds: list[int],
    npcs: list[int],
    methods: list[str] | None,
    out: Path,
    runs_dir: Path,
    workers: int,
    overrides: dict[str, Any],
    progress: bool = True,
    test_episodes: int = TEST_EPISODES,
    ray_address: str | None = None,
    test_seed: int = TEST_SEED,
) -> dict:
    """The paper's Table 1 and Figure 3: a sweep over all seven methods."""
    return sweep(
        world,
        methods or list(METHODS),
        npcs,
        seeds,
        out,
        runs_dir,
        workers,
        overrides,
        progress,
        test_episodes,
        ray_address,
        test_seed,
    )


def _compact(d: dict) -> str:
    import json

    return json.dumps(d, sort_keys=True, separators=(", ", ": "))
