"""Shared pieces of the command line."""

from __future__ import annotations

import typer


def fail(msg: str) -> None:
    """Print a clear error (naming the input and the reason) and exit with status 2."""
    typer.secho(f"error: {msg}", fg=typer.colors.RED, err=True)
    raise typer.Exit(2)
