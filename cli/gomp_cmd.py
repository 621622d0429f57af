"""The `gomp` command: training on graspable sets."""

import typer

app = typer.Typer(help="Train on graspable sets built by gomp-data.", no_args_is_help=True)


@app.command()
def version() -> None:
    """Print the package version."""
    from gomp_data import __version__

    typer.echo(__version__)
