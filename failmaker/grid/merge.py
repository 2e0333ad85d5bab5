"""One Table 1 from several sweeps' table1.json (`failmaker merge`): a grid too long for one
machine or one day is run as several sweeps, on several machines, and put together here.

Cells are merged only where they were trained and tested alike: for each N, every source that has
cells at N must hold the same training config (its train_config with train_config_by_n[N]) and
the same world config, and every source the same test episodes and test seed; otherwise a
ConfigError names the first options that differ. A cell (method, N, seed) found in several
sources is taken from the first one given (the header lists such overlaps). Figure 3 is not
drawn: its learning curves live in the run folders, not in table1.json.
"""

from __future__ import annotations

import datetime as dt
import shlex
import sys
from pathlib import Path
from typing import Any

from failmaker.config.methods import METHODS
from failmaker.config.presets import saved_train
from failmaker.config.retired import split_retired
from failmaker.envs import make_world
from failmaker.envs.registry import world_spec
from failmaker.errors import ConfigError
from failmaker.grid.jobs import Cell, _short
from failmaker.grid.sweep import _compact, aggregate, markdown
from failmaker.io import read_json, write_json, write_text

_NEEDED = (
    "seed",
    "player_failure_pct",
    "npc_failure_pct",
    "natural_failure_pct",
    "personal_return",
    "goal_distance",
    "failure_kinds",
)  # what aggregate reads of each per-seed evaluation


MACHINE_RESOLVED = ("device", "precision")  # `auto` resolves them per machine (bf16 with AMX, cuda with a GPU)


def _source(path: Path) -> dict:
    t = read_json(path, "table")
    if not isinstance(t, dict) or not isinstance(t.get("meta"), dict) or not isinstance(t.get("table"), dict):
        raise ConfigError(f"{path}: not a table1.json of `failmaker reproduce` or `sweep` (no meta and table)")
    for key, by_method in t["table"].items():
        if not (key.startswith("N=") and key[2:].isdigit()) or not isinstance(by_method, dict):
            raise ConfigError(f"{path}: table entry {key!r} is not 'N=<NPC count>' with methods under it")
        for method, entry in by_method.items():
            for e in entry.get("per_seed", []) if isinstance(entry, dict) else [None]:
                lacks = [k for k in _NEEDED if not isinstance(e, dict) or k not in e]
                if lacks or not isinstance(e.get("seed"), int):
                    raise ConfigError(
                        f"{path}: a {key} {method} evaluation lacks {', '.join(lacks) or 'an integer seed'}"
                    )
    return t


def config_at(meta: dict, world: str, n: int) -> tuple[dict, dict | None]:
    """A table's training config of its cells at N and their world config (None: not recorded),
    with options added after it was made at the value its runs had (as training/setup.load_config reads a
    run: a training knob at the paper's value, a world option at its saved_before value or default)."""
    train = saved_train({**meta.get("train_config", {}), **meta.get("train_config_by_n", {}).get(f"N={n}", {})})
    kept, retired = split_retired(train)  # a study option at its off value: as today's runs train
    train = {**kept, **retired}
    saved = meta.get("world_config", {}).get(f"N={n}")
    if saved is None:
        return train, None
    options = world_spec(world).saved_options({k: v for k, v in saved.items() if k != "npcs"})
    return train, make_world(world, n, options).cfg.to_dict()


def _world_of(path: Path, meta: dict) -> str:
    """The world a table was made in: its command's --world (reproduce and sweep default: particle)."""
    try:
        args = shlex.split(meta.get("command", ""))
    except ValueError:
        args = []
    for i, a in enumerate(args):
        if a == "--world" and i + 1 < len(args):
            return args[i + 1]
        if a.startswith("--world="):
            return a.split("=", 1)[1]
    if len(args) >= 2 and args[1] in ("reproduce", "sweep"):
        return "particle"
    raise ConfigError(f"{path}: its meta.command names no failmaker reproduce / sweep with a world")


def _differences(a: dict, b: dict, prefix: str = "") -> list[tuple[str, Any, Any]]:
    return [(prefix + k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def parse_source(arg: str) -> tuple[Path, set[int] | None]:
    """ "FILE" (all its cells) or "FILE:N[,N...]" (its cells of those NPC counts only)."""
    head, sep, tail = str(arg).rpartition(":")
    if sep and head and tail.replace(",", "").isdigit():
        return Path(head), {int(n) for n in tail.split(",") if n}
    return Path(arg), None


def merge(args: list[str], out: Path) -> dict:
    """Write out/table1.md and out/table1.json from the cells of the tables `args` name (parse_source)."""
    if len(args) < 2:
        raise ConfigError("merge needs two or more table1.json files")
    sources = []
    for a in args:
        path, only = parse_source(a)
        t = _source(path)
        if only is not None:
            have = {int(k.removeprefix("N=")) for k in t["table"]}
            if only - have:
                raise ConfigError(
                    f"{path} has no cells at N={', N='.join(map(str, sorted(only - have)))} "
                    f"(it has N={', N='.join(map(str, sorted(have)))})"
                )
            t = {**t, "table": {k: v for k, v in t["table"].items() if int(k.removeprefix("N=")) in only}}
        sources.append((path, t))
    out = Path(out)
    for name in ("table1.json", "table1.md"):
        if any((out / name).resolve() == p.resolve() for p, _ in sources):
            raise ConfigError(
                f"{out / name} is one of the tables being merged; pass another --out (nothing was written)"
            )
    worlds = {_world_of(p, t["meta"]) for p, t in sources}
    if len(worlds) != 1:
        raise ConfigError(f"the tables are of different worlds: {', '.join(sorted(worlds))}")
    world = worlds.pop()
    tests = {
        (
            t["meta"].get("test_episodes"),
            tuple(
                sorted(
                    {e.get("test_seed") for n in t["table"].values() for m in n.values() for e in m.get("per_seed", [])}
                )
            ),
        )
        for _, t in sources
    }
    if len(tests) != 1:
        raise ConfigError(f"the tables were tested on different episodes (test episodes, test seeds): {sorted(tests)}")
    results: dict[Cell, dict] = {}
    origin: dict[Cell, Path] = {}
    overlaps: list[str] = []
    configs: dict[int, tuple[Path, dict, dict | None]] = {}
    for path, t in sources:
        for key, by_method in t["table"].items():
            n = int(key.removeprefix("N="))
            train, world_cfg = config_at(t["meta"], world, n)
            ref_path, ref_train, ref_world = configs.setdefault(n, (path, train, world_cfg))
            diff = _differences(ref_train, train)
            if ref_world is not None and world_cfg is not None:
                diff += _differences(ref_world, world_cfg, "world.")
            if diff:
                named = ", ".join(
                    f"{k} {a!r} against {b!r}{' (resolved per machine)' if k in MACHINE_RESOLVED else ''}"
                    for k, a, b in diff[:4]
                )
                raise ConfigError(
                    f"N={n}: {path} was trained with another configuration than {ref_path}: {named}"
                    f"{', ...' if len(diff) > 4 else ''}; only alike cells can share a table"
                )
            if ref_world is None:
                configs[n] = (ref_path, ref_train, world_cfg)
            for method, entry in by_method.items():
                if method not in METHODS:
                    raise ConfigError(f"{path}: unknown method {method!r} in its table")
                for e in entry.get("per_seed", []):
                    cell = Cell(method, n, int(e["seed"]))
                    if cell in results:
                        overlaps.append(f"{method} N={n} seed {cell.seed}: from {origin[cell]} (also in {path})")
                        continue
                    results[cell], origin[cell] = e, path
    npcs = sorted(configs)
    methods = [m for m in METHODS if any(c.method == m for c in results)]
    seeds = sorted({c.seed for c in results})
    table = aggregate(results, methods, npcs)
    base = configs[npcs[0]][1]
    meta: dict[str, Any] = {
        "command": " ".join(shlex.quote(a) for a in ["failmaker", *sys.argv[1:]]) if sys.argv else "",
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "merged_from": [
            {
                "path": str(p),
                "command": t["meta"].get("command", ""),
                "date": t["meta"].get("date", ""),
                "cells": sum(o == p for o in origin.values()),
            }
            for p, t in sources
        ],
        "overlaps": overlaps,
        "cells": len(results),
        "seeds": seeds,
        "test_episodes": sources[0][1]["meta"].get("test_episodes"),
        "train_config": base,
        "world_config": {f"N={n}": w for n, (_, _, w) in configs.items() if w is not None},
    }
    for n in npcs[1:]:
        meta.setdefault("train_config_by_n", {})[f"N={n}"] = {
            k: v for k, v in configs[n][1].items() if base.get(k) != v
        }
    missing = []
    for n in npcs:
        for m in methods:
            lack = [str(s) for s in seeds if Cell(m, n, s) not in results]
            if lack:
                missing.append(f"{m} N={n} (seed{'s' if len(lack) > 1 else ''} {', '.join(lack)})")
    header = "\n".join(
        [
            f"# Table 1: {_short(world)} world (merged)",
            "",
            f"- command: `{meta['command']}`; date: {meta['date']}",
            *[
                f"- {src['cells']} cells from `{src['path']}`: `{src['command']}` ({src['date']})"
                for src in meta["merged_from"]
            ],
            *([f"- cells in more than one table, taken from the first: {'; '.join(overlaps)}"] if overlaps else []),
            f"- not measured (a dash, or a row over fewer seeds): {'; '.join(missing)}"
            if missing
            else "- every cell measured",
            *(
                [f"- methods in none of the tables (no row): {', '.join(m for m in METHODS if m not in methods)}"]
                if len(methods) < len(METHODS)
                else []
            ),
            f"- seeds: {seeds}; {meta['test_episodes']} test episodes per run",
            f"- training config (all methods{f', N={npcs[0]}' if len(npcs) > 1 else ''}): `{_compact(base)}`",
            *[
                f"- training config {k}: as N={npcs[0]} but `{_compact(v)}`"
                for k, v in meta.get("train_config_by_n", {}).items()
            ],
            *[f"- world {k}: `{_compact(v)}`" for k, v in meta["world_config"].items()],
            "- Figure 3 is not drawn for a merged table (the learning curves are in the sources' run folders)",
        ]
    )
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "table1.json", {"meta": meta, "table": table})
    write_text(out / "table1.md", markdown(table, methods, npcs, header))
    return {"meta": meta, "table": table}
