"""How the command line reads its options: KEY=JSON lists, comma-separated lists, one option per
training option (config/options.py: its flat name, help, range), and several values after one list
flag (`--seeds 0 1 2`)."""

from __future__ import annotations

import functools
import inspect
import json
from typing import Any, List, Optional

import typer

from failmaker.config.options import IDENTITY, OPTIONS, knob_type, option_field
from failmaker.config.retired import RETIRED, check_not_retired
from failmaker.errors import ConfigError, FailMakerError


def fail(exc: FailMakerError) -> None:
    """A user's error: its message in red, exit code 2, no traceback."""
    typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)


def user_errors(command):
    """The command with a FailMakerError raised anywhere in it ending in fail()."""

    @functools.wraps(command)
    def run(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except FailMakerError as exc:
            fail(exc)

    return run


class App(typer.Typer):
    """typer.Typer whose every command reports a user's error by fail(): one place, not one
    try/except per command."""

    def command(self, *args, **kwargs):
        register = super().command(*args, **kwargs)
        return lambda command: register(user_errors(command))


def parse_key_values(opts: List[str], flag: str = "--world-opt") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for o in opts:
        if "=" not in o:
            raise ConfigError(f"{flag} expects KEY=VALUE, got {o!r}")
        k, v = o.split("=", 1)
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            if v.isidentifier():  # a bare word: a string option (npc_control=residual)
                out[k] = v
                continue
            raise ConfigError(f"{flag} {k}: value {v!r} is not JSON (e.g. 1.5, true, [0, 0.7])") from None
    if flag == "--config":
        check_not_retired(out, "--config")
        known = set(OPTIONS) - set(IDENTITY)
        bad = sorted(set(out) - known)
        if bad:
            raise ConfigError(
                f"--config: unknown training option(s) {', '.join(bad)}; known: {', '.join(sorted(known))}"
            )
    return out


def parse_sigma(text: str, flag: str = "--noise-sigma") -> float | list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"{flag} expects a number or comma-separated numbers, got {text!r}") from None
    return vals[0] if len(vals) == 1 else vals


def parse_ints(text: str, flag: str) -> tuple[int, ...]:
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(
            f"{flag} expects an integer or comma-separated integers (e.g. 256,256,256), got {text!r}"
        ) from None


def option_flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def config_option(name: str) -> inspect.Parameter:
    """The `train` option of a training option: --flat-name, its field's help and default. A list
    option takes comma-separated values (--hidden 256,256,256, --noise-sigma 0.2,0.05)."""
    f = option_field(name)
    kind, shape = knob_type(name)
    decls, annotation, metavar = [option_flag(name)], Optional[kind], None
    default = None if f.default in (None, (), "") else f.default  # None / (): the world's, as the help says
    if kind is bool:
        decls = [f"{option_flag(name)}/--no-{option_flag(name)[2:]}"]
    elif shape != "one":
        annotation, metavar = Optional[str], f"<{kind.__name__},...>"
        default = None if default is None else str(default)
    option = typer.Option(
        default,
        *decls,
        help=f.metadata.get("help"),
        metavar=metavar,
        rich_help_panel="Training configuration (each option overrides --preset)",
    )
    return inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=annotation)


def config_value(name: str, value: Any) -> Any:
    """A TrainConfig value from its option's: comma-separated text split for a list field."""
    kind, shape = knob_type(name)
    if shape == "one" or value is None:
        return value
    return parse_ints(value, option_flag(name)) if kind is int else parse_sigma(value, option_flag(name))


def with_config_options(command):
    """Replace the command's **options by one option per training option (world_config is
    --world-opt): the option groups are the one place that declares them, with their help texts."""
    sig = inspect.signature(command, eval_str=True)
    own = [p for p in sig.parameters.values() if p.kind is not inspect.Parameter.VAR_KEYWORD]
    generated = [config_option(name) for name in OPTIONS]
    command.__signature__ = sig.replace(parameters=own + generated)
    return command


MULTI_VALUE_OPTIONS = {"--seeds", "--npcs", "--methods", "--method", "--alphas", "--world-opt", "--config"}


def refuse_retired_flags(argv: list[str]) -> None:
    """A flag of a retired study option (--twin-critics, --no-share-actor, --revert-below=5): a
    ConfigError naming the option and its study, not click's bare "No such option"."""
    flags = {}
    for name in RETIRED:
        flags[option_flag(name)] = name
        flags["--no-" + option_flag(name)[2:]] = name
    check_not_retired({flags[t.split("=", 1)[0]] for t in argv if t.split("=", 1)[0] in flags}, "the command line")


def expand_multi_values(argv: list[str]) -> list[str]:
    """Let list options take several values (`--seeds 0 1 2`): click wants `--seeds 0 --seeds 1 ...`.
    A bare `--ray` (no address after it) becomes `--ray local`."""
    argv = list(argv)
    for i, tok in enumerate(argv):
        if tok == "--ray" and (i + 1 == len(argv) or argv[i + 1].startswith("-")):
            argv[i] = "--ray=local"
    out: list[str] = []
    current = None
    for tok in argv:
        if tok.startswith("-"):
            current = tok if tok in MULTI_VALUE_OPTIONS else None
            out.append(tok)
        elif current is not None and out[-1] != current:
            out += [current, tok]
        else:
            out.append(tok)
    return out
