"""What every ``modularhil`` command shares: the root Typer app, the one-line error
and exit helpers, the consoles, output files and folders, and the progress bar.

Every command module imports from here (and from :mod:`modularhil.cli.options`);
this module imports no command module, so the command line has no import cycle.
"""

from __future__ import annotations

import inspect
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.markup import escape
from typer.core import TyperGroup

from modularhil.events import JsonlEventWriter
from modularhil.graph import GraphError, ModuleGraph
from modularhil.graphfile import load_graph

_CLICK_ERROR: type[Exception] = next(
    c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"
)
"""Click's base class of the errors it shows to the user (bad options, usage)."""


class OneLineErrors(TyperGroup):
    """The root command group: a command-line usage error (an unknown option, a value
    out of range) is one line ``error: ...`` on stderr, exit code 2, like every other
    error of the command line (which exit with 1)."""

    def main(
        self,
        args: Sequence[str] | None = None,
        prog_name: str | None = None,
        complete_var: str | None = None,
        standalone_mode: bool = True,
        windows_expand_args: bool = True,
        **extra: Any,
    ) -> Any:
        _whole_first_paragraphs(self)
        inner = (args, prog_name, complete_var, False, windows_expand_args)
        if not standalone_mode:
            return super().main(*inner, **extra)
        try:
            code = super().main(*inner, **extra)
        except _CLICK_ERROR as e:
            code = getattr(e, "exit_code", 2)
            if type(e).__name__ == "NoArgsIsHelpError":  # no arguments: the help page
                e.show()  # type: ignore[attr-defined]
                sys.exit(code)
            message = e.format_message()  # type: ignore[attr-defined]
            ctx = getattr(e, "ctx", None)
            if ctx is not None:
                message += f" (see '{ctx.command_path} --help')"
            fail(message)
            sys.exit(code)
        except typer.Abort:
            fail("aborted")
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


def _whole_first_paragraphs(group: Any) -> None:
    """Command lists show each command's whole first paragraph, wrapped (not cut
    off at the terminal width with "...")."""
    for cmd in getattr(group, "commands", {}).values():
        if not cmd.short_help and cmd.help:
            first = inspect.cleandoc(cmd.help).split("\n\n")[0]
            cmd.short_help = " ".join(first.split())
        _whole_first_paragraphs(cmd)


def _wrap_whole_names() -> None:
    """Help text never breaks inside a hyphenated name ("quc-wa", "brute-force"):
    those are values to type, and "quc-" / "wa" on two lines reads as two words.
    Click (and the copy typer vendors) import their wrapper class at every call."""
    import importlib

    for name in ("click._textwrap", "typer._click._textwrap"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        base = getattr(module, "TextWrapper")  # noqa: B009
        if getattr(base, "whole_names", False):
            continue

        class WholeNames(base):  # type: ignore[misc, valid-type]
            whole_names = True

            def __init__(self, *args: Any, **kwargs: Any) -> None:
                kwargs.setdefault("break_on_hyphens", False)
                super().__init__(*args, **kwargs)

        setattr(module, "TextWrapper", WholeNames)  # noqa: B010


_wrap_whole_names()


app = typer.Typer(
    cls=OneLineErrors,
    help="Human-in-the-loop failure recovery for modular robot policies.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    # Plain help pages: boolean flags show as flags (no "<bool>"), and help text is
    # wrapped to the terminal as paragraphs. Every sub-command and sub-app inherits it.
    rich_markup_mode=None,
)
out = Console(soft_wrap=True)
err = Console(stderr=True)


def fail(message: str) -> typer.Exit:
    """Print ``error: message`` (one line, taken literally) and return the exit to raise."""
    message = " ".join(str(message).split())
    err.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    return typer.Exit(code=1)


def load_or_fail(path: Path) -> ModuleGraph:
    """Load a graph file, or exit with one error line."""
    try:
        return load_graph(path)
    except GraphError as e:
        raise fail(str(e)) from None


def output_file(path: Path, option: str) -> Path:
    """Make ``path`` ready to be written: missing parent folders are created; an
    existing folder in its place, or a parent that cannot be made, is one error line."""
    if path.is_dir():
        raise fail(f"{option} {path}: is a folder, not a file")
    blocking = next((p for p in path.parents if p.exists()), None)
    if blocking is not None and not blocking.is_dir():
        raise fail(f"{option} {path}: {blocking} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fail(f"{option} {path}: cannot create its folder ({e.strerror or e})") from None
    if not path.parent.is_dir():
        raise fail(f"{option} {path}: {path.parent} is not a folder")
    return path


def output_folder(path: Path, option: str) -> Path:
    """Make the folder ``path`` (and missing parents), or fail with one line."""
    if path.exists() and not path.is_dir():
        raise fail(f"{option} {path}: exists and is not a folder")
    blocking = next((p for p in path.parents if p.exists()), None)
    if blocking is not None and not blocking.is_dir():
        raise fail(f"{option} {path}: {blocking} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fail(f"{option} {path}: cannot create the folder ({e.strerror or e})") from None
    return path


def open_events(path: Path) -> JsonlEventWriter:
    """A JSON Lines event writer on ``path`` (parent folders created), or one error line."""
    output_file(path, "--events")
    try:
        return JsonlEventWriter(path)
    except OSError as e:
        raise fail(f"--events {path}: cannot write ({e.strerror or e})") from None


def progress_bar() -> Any:
    """A progress bar on stderr (never on stdout, which may carry --json), removed
    when done; nothing at all when stderr is not a terminal (a log file stays clean)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    return Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=True,
        disable=not err.is_terminal,
    )
