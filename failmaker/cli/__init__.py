"""The `failmaker` command line (typer): commands.py holds the commands that train and evaluate,
results.py those on finished runs, options.py how options are read."""

from failmaker.cli.commands import app, main

__all__ = ["app", "main"]
