"""`failmaker` commands that train and evaluate grids of runs: tradeoff, reproduce, sweep. They import
the grid modules (torch) inside the command, so that `failmaker --help` stays quick."""

from __future__ import annotations

import os
from pathlib import Path
from typing import List, Optional

import typer

from failmaker.cli.options import parse_key_values
from failmaker.config.hardware import resolve_device, resolve_precision
from failmaker.config.methods import METHODS
from failmaker.envs import make_world
from failmaker.envs.registry import world_spec
from failmaker.errors import ConfigError
from failmaker.training.setup import make_config, preset as get_preset

_RAY_HELP = "Run the grid as Ray tasks: --ray alone starts a local Ray instance, --ray ADDRESS joins a cluster."


def _hardware(device: str, precision: str) -> dict[str, str]:
    """The device, resolved once for every cell of a grid; precision checked here and resolved
    by each cell's config (auto depends on the network width)."""
    dev = resolve_device(device)
    resolve_precision(precision, dev, ())  # validates the name without probing
    return {"device": dev, "precision": precision}


def tradeoff(
    world: str = typer.Option("particle"),
    npcs: int = typer.Option(1),
    alphas: List[float] = typer.Option([3.0, 10.0, 30.0, 100.0], help="e.g. --alphas 3 10 30 100"),
    seeds: List[int] = typer.Option([0, 1, 2]),
    episodes: Optional[int] = typer.Option(None, help="Override the training budget."),
    out: Optional[Path] = typer.Option(None, help="Output folder (default: results/<world>/tradeoff-n<N>)."),
    workers: int = typer.Option(os.cpu_count() or 1),
    ray: Optional[str] = typer.Option(None, help=_RAY_HELP),
    test_episodes: int = typer.Option(1000),
    test_seed: int = typer.Option(2019, help="Seed of the test episodes' initial states (2019: the tables' own)."),
    device: str = typer.Option("auto", help="cpu, cuda or auto, for every cell."),
    precision: str = typer.Option("auto", help="fp32, bf16 or auto, for every cell (see train --help)."),
    quiet: bool = typer.Option(False),
) -> None:
    """Train FailMaker at each alpha; plot player and natural failure % against the personal-reward cost."""
    from failmaker.grid.tradeoff import tradeoff as run_tradeoff  # (torch: a quick --help)

    out = out or Path("results") / world / f"tradeoff-n{npcs}"
    overrides = {"episodes": episodes} if episodes else {}
    overrides.update(_hardware(device, precision))
    make_config(world=world, npcs=npcs, **overrides)
    run_tradeoff(
        world, npcs, list(alphas), list(seeds), out, workers, overrides, not quiet, test_episodes, ray, test_seed
    )
    typer.echo((out / "tradeoff.md").read_text())
    typer.echo(f"wrote {out / 'tradeoff.png'}")


def _grid(
    world: str,
    methods: List[str],
    npcs: List[int],
    seeds: List[int],
    episodes: Optional[int],
    out: Path,
    runs: Optional[Path],
    workers: int,
    ray: Optional[str],
    test_episodes: int,
    quiet: bool,
    device: str = "auto",
    precision: str = "auto",
    world_opt: Optional[List[str]] = None,
    config: Optional[List[str]] = None,
    preset: Optional[str] = None,
    test_seed: int = 2019,
) -> None:
    from failmaker.grid.sweep import sweep  # (torch: a quick --help)

    methods = list(METHODS) if not methods or methods == ["all"] else list(methods)
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ConfigError(f"unknown method(s) {', '.join(bad)}; choose from {', '.join(METHODS)} or all")
    overrides = {} if preset is None else get_preset(preset, world)
    overrides.update(parse_key_values(config or [], "--config"))
    if episodes:
        overrides["episodes"] = episodes
    if world_opt:
        overrides["world_config"] = {**overrides.get("world_config", {}), **parse_key_values(world_opt)}
    overrides.update(_hardware(device, precision))
    for n in npcs:  # validate before spawning workers: the training config and the world's options
        make_config(world=world, npcs=n, **overrides)
        make_world(world, n, overrides.get("world_config"))
    res = sweep(
        world,
        methods,
        list(npcs),
        list(seeds),
        out,
        runs,
        workers,
        overrides,
        progress=not quiet,
        test_episodes=test_episodes,
        ray_address=ray,
        test_seed=test_seed,
    )
    typer.echo((out / "table1.md").read_text())
    typer.echo(
        f"wrote {out / 'table1.md'}, {out / 'table1.json'}"
        + (f", {out / 'figure3.png'}" if 1 in npcs else "")
        + f" in {res['meta']['wall_time_s'] / 60:.1f} min"
    )


def reproduce(
    world: str = typer.Option("particle"),
    seeds: List[int] = typer.Option([0, 1, 2], help="Seeds, e.g. --seeds 0 1 2."),
    npcs: Optional[List[int]] = typer.Option(
        None, help="NPC counts, e.g. --npcs 1 3 (default: the paper's: particle 1 3, driving 1 2)."
    ),
    episodes: Optional[int] = typer.Option(None, help="Override the training budget."),
    out: Optional[Path] = typer.Option(
        None, help="Where table1.md/json and figure3.png go (default: results/<world>)."
    ),
    runs: Optional[Path] = typer.Option(None, help="Run folders (default: runs/reproduce-<world>)."),
    workers: int = typer.Option(os.cpu_count() or 1, help="Parallel training processes."),
    ray: Optional[str] = typer.Option(None, help=_RAY_HELP),
    test_episodes: int = typer.Option(1000),
    test_seed: int = typer.Option(2019, help="Seed of the test episodes' initial states (2019: the tables' own)."),
    device: str = typer.Option("auto", help="cpu, cuda or auto, for every cell."),
    precision: str = typer.Option("auto", help="fp32, bf16 or auto, for every cell (see train --help)."),
    world_opt: List[str] = typer.Option([], help="World option KEY=JSON for every cell."),
    config: List[str] = typer.Option([], help="Training option KEY=JSON for every cell, e.g. --config lr=0.001."),
    preset: Optional[str] = typer.Option(None, help="Start every cell from a named configuration ('paper')."),
    quiet: bool = typer.Option(False),
) -> None:
    """Table 1 and Figure 3: all seven methods over seeds (a preset of `sweep`)."""
    spec = world_spec(world)
    _grid(
        world,
        list(METHODS),
        npcs or list(spec.grid_npcs),
        seeds,
        episodes,
        out or Path("results") / spec.name,
        runs or Path("runs") / f"reproduce-{spec.name}",
        workers,
        ray,
        test_episodes,
        quiet,
        device,
        precision,
        world_opt,
        config,
        preset,
        test_seed,
    )


def sweep(
    world: str = typer.Option("particle"),
    npcs: List[int] = typer.Option([1], help="NPC counts, e.g. --npcs 1 3."),
    methods: List[str] = typer.Option(["all"], help="Methods, e.g. --methods failmaker good, or all."),
    seeds: List[int] = typer.Option([0], help="Seeds, e.g. --seeds 0 1 2 3 4."),
    episodes: Optional[int] = typer.Option(None, help="Override the training budget."),
    out: Path = typer.Option(..., help="Folder for table1.md, table1.json, figure3.png and runs/."),
    runs: Optional[Path] = typer.Option(
        None,
        help="Run folders (default: OUT/runs); another grid's folder reuses "
        "its finished cells and one-NPC warm-start sources of the same configuration.",
    ),
    workers: int = typer.Option(os.cpu_count() or 1, help="Parallel training processes (or Ray CPUs)."),
    ray: Optional[str] = typer.Option(None, help=_RAY_HELP),
    test_episodes: int = typer.Option(1000),
    test_seed: int = typer.Option(2019, help="Seed of the test episodes' initial states (2019: the tables' own)."),
    device: str = typer.Option("auto", help="cpu, cuda or auto, for every cell."),
    precision: str = typer.Option("auto", help="fp32, bf16 or auto, for every cell (see train --help)."),
    world_opt: List[str] = typer.Option([], help="World option KEY=JSON for every cell."),
    config: List[str] = typer.Option([], help="Training option KEY=JSON for every cell, e.g. --config lr=0.001."),
    preset: Optional[str] = typer.Option(None, help="Start every cell from a named configuration ('paper')."),
    quiet: bool = typer.Option(False),
) -> None:
    """Train and evaluate any grid of methods x NPC counts x seeds; re-runs skip finished cells, resume broken ones."""
    _grid(
        world,
        methods,
        npcs,
        seeds,
        episodes,
        out,
        runs,
        workers,
        ray,
        test_episodes,
        quiet,
        device,
        precision,
        world_opt,
        config,
        preset,
        test_seed,
    )


def register(app: typer.Typer) -> None:
    """Add these commands to the `failmaker` app, after its training commands."""
    for command in (tradeoff, reproduce, sweep):
        app.command()(command)
