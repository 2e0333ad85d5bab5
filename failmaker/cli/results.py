"""`failmaker` commands on finished runs and their results: replay, render, catalog, regress, report,
merge, compare. Those that import torch import it inside the command (`failmaker --help` stays quick)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import numpy as np
import typer

from failmaker.analysis.render import write_animation
from failmaker.errors import ConfigError
from failmaker.evaluation.scenarios import DivergenceError, build_records, load_scenario, replay as run_replay


def replay(
    scenario: Path = typer.Argument(..., help="A scenario file (RUN/scenarios/<id>.json)."),
    player: Optional[str] = typer.Option(None, help="Replay against another player (module:Class)."),
) -> None:
    """Re-simulate a scenario and check that the same failure happens at the same step (exit 1 if
    not; a replay that leaves the recorded trajectory names the first state where it did)."""
    try:
        record = load_scenario(scenario)
        res = run_replay(record, player)
    except DivergenceError as exc:
        typer.secho(f"divergence: {exc}", fg=typer.colors.RED, err=True)
        raise typer.Exit(1)
    want = record["failure"]
    got = f"player fails ({res.kind}) at step {res.step}" if res.player_failed else "player does not fail"
    typer.echo(f"{record['id']}: recorded: player fails ({want['kind']}) at step {want['step']}; replayed: {got}")
    if player is None:
        typer.echo("trajectory identical" if res.positions_equal else "trajectory differs")
    if not (res.same and (player is not None or res.positions_equal)):
        raise typer.Exit(1)


def render(
    target: Path = typer.Argument(..., help="A scenario file, or a run folder with --episode."),
    out: Path = typer.Option(..., "-o", "--out", help="failure.gif or failure.mp4"),
    episode: Optional[int] = typer.Option(None, help="Test episode K of the run (the episodes `evaluate` runs)."),
    test_seed: int = typer.Option(2019),
) -> None:
    """Draw a scenario: player blue, NPCs red with their contributor class, the failure marked."""
    if target.is_dir():
        if episode is None:
            raise ConfigError("render RUN needs --episode K (or pass a scenario file)")
        from failmaker.evaluation.evaluate import Run, run_test_episodes  # (torch: a quick --help)

        run = Run.load(target)
        ep = run_test_episodes(run, 1, test_seed, start=episode)
        record = build_records(run, ep, np.array([episode]), test_seed, include_successes=True)[0]
    else:
        record = load_scenario(target)
    path = write_animation(record, out)
    typer.echo(f"wrote {path} ({record['id']}, {record['steps']} steps)")


def catalog(
    target: Path = typer.Argument(..., help="A run folder (its scenarios/) or a scenarios folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the modes as JSON."),
) -> None:
    """Group the scenario records into failure modes and print a table (also writes catalog.json)."""
    from failmaker.analysis.catalog import catalog as run_catalog, format_catalog  # (torch: a quick --help)

    modes = run_catalog(target)
    typer.echo(json.dumps(modes) if as_json else format_catalog(modes))


def regress(
    target: Path = typer.Argument(..., help="A run folder, its scenarios/ folder, or one scenario file."),
    player: str = typer.Option(..., help="The new player version: module:Class or file.py:Class."),
    junit: Optional[Path] = typer.Option(None, help="Write a JUnit XML report here."),
    closed_loop: Optional[Path] = typer.Option(None, help="Re-attack with this run's trained NPC policies instead."),
) -> None:
    """Replay every saved failure against another player; exit 1 if any still fails."""
    from failmaker.analysis.catalog import regress as run_regress, write_junit  # (torch: a quick --help)

    verdicts = run_regress(target, player, closed_loop)
    if junit is not None:
        write_junit(junit, verdicts, player)
    for v in verdicts:
        typer.echo(f"{'FAIL' if v.still_fails else 'pass'}  {v.id}: {v.outcome} ({v.detail})")
    n_fail = sum(v.still_fails for v in verdicts)
    typer.echo(f"{len(verdicts) - n_fail} now pass, {n_fail} still fail" + (f"; JUnit: {junit}" if junit else ""))
    if n_fail:
        raise typer.Exit(1)


def report(
    runs: List[Path] = typer.Argument(..., help="One or more run folders."),
    out: Path = typer.Option(Path("report.html"), "-o", "--out", help="The HTML file to write."),
    tradeoff: Optional[Path] = typer.Option(None, help="A `failmaker tradeoff` output folder to include."),
    episodes: int = typer.Option(1000, help="Test episodes for runs not evaluated yet."),
) -> None:
    """One self-contained HTML report: rates with CIs, naturalness, curves, failure modes, gallery, contributors."""
    import torch

    from failmaker.analysis.report import report as make_report  # (torch: a quick --help)

    torch.set_num_threads(1)
    path = make_report(list(runs), out, tradeoff, episodes)
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")


def merge(
    tables: List[str] = typer.Argument(
        ...,
        help="Two or more table1.json files of reproduce / sweep; FILE:N "
        "(or FILE:1,2) takes only that file's cells of those NPC counts.",
    ),
    out: Path = typer.Option(..., help="Where the merged table1.md and table1.json go."),
) -> None:
    """One Table 1 from several grids of the same configuration (run on other machines or days)."""
    from failmaker.grid.merge import merge as merge_tables  # (torch: a quick --help)

    made = merge_tables(list(tables), out)
    typer.echo(f"{made['meta']['cells']} cells from {len(tables)} tables: {out / 'table1.md'}")


def compare(
    roots: List[str] = typer.Argument(
        ...,
        help="LABEL=ROOT: a folder of <world>-<method>-n<N>-s<seed> runs, or a "
        "table1.json of reproduce / sweep; a label given twice takes each seed from "
        "the first root that has it.",
    ),
    world: str = typer.Option("driving", help="The runs' world."),
    method: List[str] = typer.Option(["failmaker"], help="Methods, e.g. --method p-adv failmaker: a row each."),
    npcs: List[int] = typer.Option([1, 2], help="NPC counts, e.g. --npcs 1 2."),
    seeds: List[int] = typer.Option([0, 1, 2], help="Seeds, e.g. --seeds 0 1 2."),
    npc_contacts: bool = typer.Option(False, help="Add a column: the worst NPC's contacts with other NPCs."),
    natural_mean: bool = typer.Option(False, help="Add a column: natural failure % over the row's seeds."),
    restarts: int = typer.Option(
        1,
        help="Each seed: what restarts=R delivers from the run and its restarts (all "
        "evaluated), with a column of their validation scores.",
    ),
    selection: bool = typer.Option(False, help="Add a column: the run's first and delivered validation score."),
    episodes: int = typer.Option(1000, help="Read each run folder's evaluation on this many test episodes."),
    natural_ci: bool = typer.Option(False, help="Add a column: each seed's 95 % interval of the natural failure %."),
) -> None:
    """Per-seed side-by-side of run folders' (or tables') evaluations, as a markdown table."""
    from failmaker.analysis.compare import compare as compare_table  # (torch: a quick --help)

    typer.echo(
        compare_table(
            list(roots),
            world,
            list(method),
            list(npcs),
            list(seeds),
            npc_contacts,
            natural_mean,
            restarts,
            selection,
            episodes,
            natural_ci,
        )
    )


def register(app: typer.Typer) -> None:
    """Add these commands to the `failmaker` app, after its training commands."""
    for command in (replay, render, catalog, regress, report, merge, compare):
        app.command()(command)
