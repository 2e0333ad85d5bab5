"""`failmaker` command line: train, check-world, evaluate; the grids (tradeoff, reproduce, sweep) are in
grids.py, the commands on finished runs (replay, render, catalog, regress, report, merge, compare) in results.py. The
modules that import torch are imported inside the commands that need them, so that `failmaker
--help` stays quick."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, List, Optional

import typer

from failmaker.cli import grids as cli_grids, results as cli_results
from failmaker.cli.options import (
    App,
    config_value,
    expand_multi_values,
    parse_key_values,
    refuse_retired_flags,
    with_config_options,
)
from failmaker.envs.pettingzoo.world import PettingZooWorld
from failmaker.envs.registry import world_spec
from failmaker.errors import ConfigError
from failmaker.evaluation.check import check_world as run_checks, format_results
from failmaker.training.folders import restart_path
from failmaker.training.profile import Profile
from failmaker.training.setup import default_out, make_config, preset as get_preset

app = App(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Find natural failure scenarios of a rule-based player (FailMaker-AdvRL).",
)


def _ray_world_option(address: str, world: str) -> str:
    """--ray on train: the PettingZoo adapter's env_ray option (other worlds batch in-process)."""
    if not issubclass(world_spec(world).cls, PettingZooWorld):
        raise ConfigError(
            f"--ray runs a PettingZoo world's env copies as Ray actors; world {world!r} steps its "
            f"copies as one batch in this process (to spread runs over Ray, use sweep --ray)"
        )
    if not address.strip():
        raise ConfigError("--ray needs an address: 'local', 'auto' or 'ray://host:10001'")
    return address


@app.command()
@with_config_options
def train(
    ctx: typer.Context,
    out: Optional[Path] = typer.Option(None, help="Run folder (default: runs/<world>-<method>-n<N>-s<seed>)."),
    resume: Optional[Path] = typer.Option(
        None, help="Continue this run folder from its last checkpoint (its saved config is used)."
    ),
    preset: Optional[str] = typer.Option(
        None,
        help="Start from a named configuration ('paper': the paper's values); "
        "the training options you give override it.",
    ),
    world_opt: List[str] = typer.Option([], help="World option KEY=JSON, e.g. --world-opt horizon=30."),
    continue_after_failure: bool = typer.Option(False, help="Keep the episode running after the player fails."),
    threads: int = typer.Option(1, help="torch threads (1 is fastest for these small networks when runs share cores)."),
    workers: Optional[int] = typer.Option(
        None,
        help="Processes for the run's restarts and warm-start sources, each "
        "a run of its own trained beside this one (results do not change; "
        "default: the CPU cores this process may use, divided by --threads).",
    ),
    ray: Optional[str] = typer.Option(
        None,
        help="A PettingZoo world's env copies as Ray actors at this address "
        "('local': this machine; 'auto', 'ray://host:10001'); --world-opt "
        "env_workers=W actors (default: every CPU Ray reports).",
    ),
    quiet: bool = typer.Option(False, help="No progress bar."),
    profile: bool = typer.Option(
        False,
        help="Print where this run's time went: rollout, CI re-runs, rewards, minibatch, update, validation, "
        "checkpoints, delivery (nothing the run computes changes).",
    ),
    **options: Any,
) -> None:
    """Train adversarial NPCs against the player (Algorithm 1)."""
    import torch

    torch.set_num_threads(max(1, threads))
    wopts = parse_key_values(world_opt)
    if ray is not None:
        wopts["env_ray"] = _ray_world_option(ray, options["world"])
    if continue_after_failure:
        wopts["end_on_player_failure"] = False
    # the options given on the command line (not those left at their defaults) override the preset
    given = {
        name: config_value(name, value)
        for name, value in options.items()
        if ctx.get_parameter_source(name).name != "DEFAULT"
    }  # click's or typer's own ParameterSource
    knobs: dict[str, Any] = {}
    if preset is not None:
        knobs = get_preset(preset, options["world"])
        wopts = {**knobs.pop("world_config"), **wopts}
    cfg = make_config(**{**knobs, **given}, world_config=wopts)
    from failmaker.training.pipeline import Trainer, train_run  # (torch: a quick --help)

    if workers is None:
        workers = max(1, len(os.sched_getaffinity(0)) // max(1, threads))
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if resume is not None:
        trainer, out = Trainer.resume(resume, progress=not quiet), resume
        if (resume / "checkpoints" / "final.pt").exists() and trainer.episode >= trainer.cfg.budget.episodes:
            typer.echo(f"{resume} already finished its {trainer.cfg.budget.episodes} episodes; nothing to do")
            raise typer.Exit(0)
    else:
        out = out or default_out(cfg)
        trainer = Trainer(cfg, out, progress=not quiet)
    trainer.profile = Profile(enabled=profile)
    train_run(trainer, workers)
    p, q = trainer.recent_rates()
    typer.echo(
        f"trained {trainer.episode} episodes -> {out}  (last 100: player failure {p:.1f}%, NPC failure {q:.1f}%)"
    )
    chosen = (trainer.selected or {}).get("restart")
    if trainer.cfg.selection.restarts > 1 and chosen is not None:
        typer.echo(
            f"delivered the policy of {(restart_path(out, chosen) if chosen else out).name} (restart {chosen} of "
            f"0..{trainer.cfg.selection.restarts - 1}; validation score {trainer.selected['score']:.1f})"
        )
    if profile:
        typer.echo(trainer.profile.report(trainer.wall))
    typer.echo(f"next: failmaker evaluate {out} --episodes 1000")


@app.command("check-world")
def check_world(
    world: str = typer.Argument(..., help="A built-in world name, module:Class or path/to/world.py:Class."),
    npcs: int = typer.Option(1, help="Number of NPCs N."),
    world_opt: List[str] = typer.Option([], help="World option KEY=VALUE (JSON values), repeatable."),
    player: Optional[str] = typer.Option(None, help="Player under test (default: the world's built-in player)."),
    episodes: int = typer.Option(8, help="Episodes per check (the batch size B)."),
    seed: int = typer.Option(0, help="Seed of the initial states and random NPC actions."),
) -> None:
    """Check a world against the World contract (docs/worlds.md): loads, shapes, determinism, batch
    independence, presence mask, exact replay. Exit 0 when every point holds, 1 otherwise."""
    results = run_checks(world, npcs, parse_key_values(world_opt), player, episodes, seed)
    typer.echo(format_results(results))
    ok = all(r.ok for r in results)
    typer.echo(
        f"{world}: "
        + (
            "every point holds"
            if ok
            else "FAILS " + ", ".join(r.name for r in results if not r.ok and not r.detail.startswith("skipped:"))
        )
    )
    raise typer.Exit(0 if ok else 1)


@app.command()
def evaluate(
    run: Path = typer.Argument(..., help="Run folder written by `failmaker train`."),
    episodes: int = typer.Option(1000, help="Test episodes."),
    test_seed: int = typer.Option(2019, help="Seed of the test episodes' initial states."),
    player: Optional[str] = typer.Option(None, help="Evaluate against another player (not saved)."),
    device: Optional[str] = typer.Option(
        None, help="cpu, cuda or auto (default: the run's; cpu if it trained on a GPU and there is none)."
    ),
    precision: Optional[str] = typer.Option(
        None, help="fp32, bf16 or auto (default: the run's); another than the run's is not saved."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    scenarios: bool = typer.Option(
        True,
        "--scenarios/--no-scenarios",
        help="Write a scenario record per failed test "
        "episode under RUN/scenarios/ (what catalog, replay and regress read); "
        "--no-scenarios saves only the numbers.",
    ),
) -> None:
    """Table-1 row of a trained run: failure % of player and NPCs with 95% CIs, plus naturalness."""
    import torch

    from failmaker.evaluation.evaluate import evaluate as run_eval, format_row  # (torch: a quick --help)

    torch.set_num_threads(1)

    m = run_eval(run, episodes, test_seed, player, scenarios=scenarios, device=device, precision=precision)
    typer.echo(json.dumps(m) if as_json else format_row(m))


cli_grids.register(app)
cli_results.register(app)


def _warning_format(library_format):
    """warnings.formatwarning for the command line: ours as one line, a library's as Python prints it."""

    def one_line_for_ours(message, category, filename, lineno, line=None) -> str:
        if category.__module__.split(".")[0] == "failmaker":
            return f"warning: {message}\n"  # a user needs our message, not our source line
        return library_format(message, category, filename, lineno, line)  # a library's: say where it came from

    return one_line_for_ours


def main() -> None:
    import sys
    import warnings

    warnings.formatwarning = _warning_format(warnings.formatwarning)
    try:
        refuse_retired_flags(sys.argv[1:])
    except ConfigError as exc:
        typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
        raise SystemExit(2) from None
    app(args=expand_multi_values(sys.argv[1:]), prog_name="failmaker")


if __name__ == "__main__":  # python -m failmaker.cli (its __main__.py) or failmaker.cli.commands
    main()
