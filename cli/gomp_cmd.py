"""The `gomp` command: training on graspable sets and evaluating what it trained. Exit codes: 0 done, 2 a usage error."""

from pathlib import Path

import typer

app = typer.Typer(help="Train on graspable sets built by gomp-data.", no_args_is_help=True, add_completion=False)


def _error(message: str) -> typer.Exit:
    """Print a usage error on stderr; the caller raises the returned exit (code 2)."""
    from rich.console import Console

    Console(stderr=True).print(f"[bold red]error:[/] {message}")
    return typer.Exit(2)


def _check_task(task: str) -> None:
    if task != "field":
        raise _error(f"--task {task!r}: only 'field' is available")


def _open_sets(graspsets: str):
    from gomp_data.errors import GompDataError
    from gomp_data.shards import open as open_sets

    try:
        return open_sets(graspsets)
    except GompDataError as e:
        raise _error(str(e))


def _progress():
    """The progress bar both commands show on stderr."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    return Progress(*columns, console=Console(stderr=True))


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

    from gomp.train_field import TrainConfig, train as train_field

    _check_task(task)
    sets = _open_sets(graspsets)
    if len(sets) < 2:
        raise _error(f"{graspsets} has {len(sets)} objects; training and validation need two or more")
    out.parent.mkdir(parents=True, exist_ok=True)
    with _progress() as progress:
        bar = progress.add_task("epochs (building samples first)", total=epochs)

        def report(epoch: int, train_loss: float, validation_loss: float) -> None:
            progress.update(bar, completed=epoch + 1, description=f"train {train_loss:.3f}  validation {validation_loss:.3f}")

        history = train_field(sets, out, TrainConfig(states=states, epochs=epochs, seed=seed), progress=report)
    Console().print(f"best validation loss {min(history['validation']):.4f}: {out} (losses: {out.with_suffix('.png')})")


@app.command("eval")
def eval_(
    checkpoint: Path = typer.Option(..., "--checkpoint", exists=True, dir_okay=False, help="A checkpoint from gomp train."),
    graspsets: str = typer.Option(None, "--graspsets", help="The build to evaluate on; default: the one the checkpoint was trained on."),
    task: str = typer.Option("field", "--task", help="field: the transition-signal validation."),
    out: Path = typer.Option(None, "--out", help="Report path stem (.json, .png, .npz); default: beside the checkpoint."),
    poses: int = typer.Option(100, "--poses", min=0, help="Random orientations dropped per held-out object."),
    perturbed: int = typer.Option(50, "--perturbed", min=0, help="Perturbed references per held-out object."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Validate a trained field on its held-out objects with MuJoCo grasp trials."""
    from rich.console import Console

    from gomp.eval_field import EvalConfig, evaluate_field, write_report
    from gomp.train_field import load

    _check_task(task)
    if poses + perturbed == 0:
        raise _error("--poses and --perturbed are both 0: nothing to evaluate")
    net, meta = load(checkpoint)
    graspsets = graspsets or meta.get("graspsets")
    if not graspsets:
        raise _error(f"{checkpoint} does not name the build it was trained on: pass --graspsets")
    sets = _open_sets(graspsets)
    objects = meta["validation_objects"]
    missing = sorted(set(objects) - set(sets.object_ids))
    if missing:
        raise _error(f"{graspsets} lacks the checkpoint's held-out objects {missing}")
    if meta["shards"] != {s["path"]: s["sha256"] for s in sets.shards}:
        Console(stderr=True).print("[yellow]warning:[/] these shards differ from those the checkpoint was trained on")
    out = out or checkpoint.with_name(checkpoint.stem + "-eval")
    with _progress() as progress:
        bar = progress.add_task("held-out objects", total=len(objects))
        report, results = evaluate_field(net, sets, objects, EvalConfig(poses=poses, perturbed=perturbed, seed=seed),
                                         progress=lambda object_id: progress.update(bar, advance=1, description=object_id))
    write_report(report, results, out)
    o = report["overall"]
    Console().print(f"{o['poses']} poses of {len(objects)} held-out objects, {o['graspable']} graspable: "
                    f"AUROC {o['auroc_predicted']:.3f} (true d̄ {o['auroc_true']:.3f}); ε = {report['epsilon']:.3f}, "
                    f"success below ε {o['success_rate_below_epsilon']:.1%} ({o['below_epsilon']} poses); "
                    f"{out.with_suffix('.json')}, {out.with_suffix('.png')}")
