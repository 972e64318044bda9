"""The command reference, docs/cli.md, generated from the Typer app of sdagger_cli.cli
(`sdagger cli-reference > docs/cli.md`). It reads the commands' signatures, docstrings and
option metadata by duck typing, so that only the cli package imports Typer."""

from __future__ import annotations

import inspect
import typing
from pathlib import Path


def _type_name(annotation) -> str:
    """A parameter's type in words: integer, number, text, path, flag; '...' for a list."""
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) is list:
        return _type_name(args[0]) + ", repeatable"
    if args and typing.get_origin(annotation) is not None:  # X | None
        return _type_name(args[0])
    return {int: "integer", float: "number", str: "text", bool: "flag", Path: "path"}.get(
        annotation, getattr(annotation, "__name__", str(annotation)))


def reference(app, program: str) -> str:
    """docs/cli.md: every command, argument and option of the Typer ``app``, read from its
    commands (their docstrings, annotations and defaults), so the page cannot drift from the
    CLI (tests/test_cli_reference.py compares the committed file)."""
    out = ["# Command reference", "",
           "Generated from the command line itself by `sdagger cli-reference > docs/cli.md`; "
           "do not edit by hand. Trailing `key=value` arguments are Hydra overrides of the "
           "config (see [protocol.md](protocol.md) and `conf/`). Every command also takes "
           "`--help`.", ""]

    def cell(text) -> str:
        return " ".join(str(text).split()).replace("|", "\\|")

    def describe(typer_app, path: str) -> None:
        for info in typer_app.registered_commands:
            if info.hidden:
                continue
            name = info.name or info.callback.__name__.replace("_", "-")
            hints = typing.get_type_hints(info.callback, include_extras=True)
            rows, needed, arguments = [], [], []
            for param in inspect.signature(info.callback).parameters.values():
                hint = hints[param.name]
                kind, meta = typing.get_args(hint)[0], typing.get_args(hint)[1]
                default = param.default
                required = default is inspect.Parameter.empty
                what = _type_name(kind)
                if getattr(meta, "min", None) is not None:
                    what += f" >= {meta.min}"
                if type(meta).__name__ == "ArgumentInfo":  # a positional argument, not an option
                    many = "repeatable" in what
                    what = what.replace(", repeatable", "")
                    label = param.name.upper() + ("..." if many else "")
                    arguments.append(label if required else f"[{label}]")
                    label = f"`{label}`"
                else:
                    decls = [d for d in (meta.default, *(meta.param_decls or ()))
                             if isinstance(d, str) and d.startswith("-")]
                    decls = decls or [f"--{param.name.replace('_', '-')}"]
                    label = ", ".join(f"`{d}`" for d in decls)
                    if required:
                        needed.append(f"{decls[0]} {what.split()[0].upper()}")
                shown = ("" if required or default is None or default is False else
                         f"`{default.value if hasattr(default, 'value') else default}`")
                rows.append(f"| {label} | {cell(what)}{' (required)' if required else ''} | "
                            f"{shown} | {cell(meta.help or '')} |")
            usage = " ".join([f"{path} {name}", *needed, "[OPTIONS]", *arguments])
            doc = inspect.getdoc(info.callback) or ""
            out.extend([f"## `{path} {name}`", "", cell(doc), "", "```", usage, "```", ""])
            if rows:
                out.extend(["| argument or option | type | default | what |",
                            "|---|---|---|---|", *rows, ""])
        for group in typer_app.registered_groups:
            describe(group.typer_instance, f"{path} {group.name}")

    describe(app, program)
    return "\n".join(out).rstrip("\n") + "\n"
