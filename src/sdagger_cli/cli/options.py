"""What the commands share: the option types several take, and the checks and helpers behind
them (a config from the overrides, an override a command refuses, a JSON line on stdout)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from sdagger_cli.config.schema import MAX_SEED
from sdagger_cli.errors import RunFailed, UserInputError

MAX_WORKERS = 256
"""compare and demo --workers."""


def finite(value: float | None) -> float | None:
    """A float option's callback: NaN passes Click's range check, so refuse it here."""
    if value is not None and not math.isfinite(value):
        raise typer.BadParameter(f"must be a finite number, got {value}")
    return value


Seed = Annotated[int, typer.Option("--seed", min=0, max=MAX_SEED)]
AsJson = Annotated[bool, typer.Option("--json", help="One JSON line on stdout.")]
Executor = Annotated[str, typer.Option("--executor", help="local or ray.")]
Address = Annotated[str | None, typer.Option("--address", help="Ray cluster address.")]
Workers = Annotated[int, typer.Option("--workers", min=1, max=MAX_WORKERS)]
Results = Annotated[Path | None, typer.Option("--results", help="Base folder (results/).")]
PlanOnly = Annotated[bool, typer.Option(
    "--plan", help="List the jobs and which are finished; run nothing, write nothing.")]
Overrides = Annotated[
    list[str] | None, typer.Argument(help="Hydra overrides, key=value (e.g. expert.v_cruise=12).")
]


def config_of(overrides: list[str] | None):
    """The config of the default preset with the command's Hydra overrides."""
    from sdagger_cli.api import load_config

    return load_config(overrides or [])


def not_with(overrides: list[str] | None, key: str, why: str) -> None:
    """Refuse an override of ``key`` where the command sets or ignores it (``why``): it
    would be silently overwritten."""
    for item in overrides or []:
        if item.split("=", 1)[0].lstrip("+~") == key:
            raise UserInputError(f"override {item!r}: {why}; drop the override")


def json_line(payload, where: str, error: type[Exception] = RunFailed) -> str:
    """One line of standard JSON (no NaN or Infinity): io.strict_json."""
    from sdagger_cli.io import strict_json

    return strict_json(payload, where, error)
