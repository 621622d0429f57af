"""The `gomp` command: training on graspable sets. Exit codes: 0 done, 2 a usage error."""

from pathlib import Path

import typer

app = typer.Typer(help="Train on graspable sets built by gomp-data.", no_args_is_help=True, add_completion=False)


@app.command()
def version() -> None:
    """Print the package version."""
    from gomp_data import __version__

    typer.echo(__version__)


@app.command()
def train(
    graspsets: str = typer.Option(..., "--graspsets", help="A build folder or fsspec URL with shards."),
    task: str = typer.Option("field", "--task", help="field: the graspability-field network."),
    out: Path = typer.Option(..., "--out", help="Checkpoint file (.pt); the loss plot goes beside it (.png)."),
    epochs: int = typer.Option(30, "--epochs", min=1),
    states: int = typer.Option(200, "--states", min=2, help="States per object."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Train a network on a build's graspable sets."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from gomp.train_field import TrainConfig, train as train_field
    from gomp_data.errors import GompDataError
    from gomp_data.shards import open as open_sets

    err = Console(stderr=True)
    if task != "field":
        err.print(f"[bold red]error:[/] --task {task!r}: only 'field' is available")
        raise typer.Exit(2)
    try:
        sets = open_sets(graspsets)
    except GompDataError as e:
        err.print(f"[bold red]error:[/] {e}")
        raise typer.Exit(2)
    if len(sets) < 2:
        err.print(f"[bold red]error:[/] {graspsets} has {len(sets)} objects; training and validation need two or more")
        raise typer.Exit(2)
    out.parent.mkdir(parents=True, exist_ok=True)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=err) as progress:
        bar = progress.add_task("epochs (building samples first)", total=epochs)

        def report(epoch: int, train_loss: float, validation_loss: float) -> None:
            progress.update(bar, completed=epoch + 1, description=f"train {train_loss:.3f}  validation {validation_loss:.3f}")

        history = train_field(sets, out, TrainConfig(states=states, epochs=epochs, seed=seed), progress=report)
    Console().print(f"best validation loss {min(history['validation']):.4f}: {out} (losses: {out.with_suffix('.png')})")
