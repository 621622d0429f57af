"""The `gomp-data` command."""

import typer

app = typer.Typer(help="Build graspable sets from object meshes.", no_args_is_help=True)


@app.command()
def version() -> None:
    """Print the package version."""
    from gomp_data import __version__

    typer.echo(__version__)
