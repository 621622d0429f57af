"""What both commands (`gomp-data`, `gomp`) share: the consoles, the exit codes, one usage-error
helper and one progress bar."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

console = Console()
err_console = Console(stderr=True)

OBJECTS_HELP = "ycb, primitives, procedural:N[:SEED] (N seeded solids), or a folder of meshes."
"""What `--objects` takes (`gomp_data.datasets.open_source`)."""

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2
"""0 done; 1 some objects failed, or `validate` found problems; 2 a usage or configuration error."""


def usage_error(message: str) -> typer.Exit:
    """Print `message` (plain text, not markup: paths and package extras hold brackets) as an
    error on stderr; the caller raises the returned exit (code 2)."""
    err_console.print(f"[bold red]error:[/] {escape(message)}")
    return typer.Exit(EXIT_USAGE)


def warn(message: str) -> None:
    err_console.print(f"[yellow]warning:[/] {escape(message)}")


def progress() -> Progress:
    """A bar with a description, a count and the elapsed time, on stderr."""
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    return Progress(*columns, console=err_console)


def figures_table(title: str, columns: tuple[str, ...]) -> Table:
    """A table whose cells fold rather than end in an ellipsis, so that on an 80-character
    terminal every figure shows, and long object names and headers take two lines."""
    table = Table(title=title)
    for column in columns:
        table.add_column(column, overflow="fold", ratio=2 if column == columns[0] else 1)
    return table


def open_sets(url: str):
    """The graspable sets at `url` (a build folder or fsspec URL); a usage error when it is not one."""
    from gomp_data.errors import GompDataError
    from gomp_data.shards import open as open_build

    try:
        return open_build(url)
    except GompDataError as e:
        raise usage_error(str(e))
