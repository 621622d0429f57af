"""The `gomp-data` command. Exit codes: 0 every object built or rejected with a reason (no
graspable resting pose, say), 1 some object failed with an error (the rest are complete and
valid), 2 a usage or configuration error (nothing was built)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.progress import BarColumn, DownloadColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from gomp_data import __version__
from gomp_data.cli.console import OBJECTS_HELP, EXIT_FAILED, EXIT_OK, console, err_console, usage_error
from gomp_data.cli.inspection import inspect, validate
from gomp_data.cli.sampler import sampler_app
from gomp_data.errors import GompDataError
from gomp_data.grasps.se3dif.checkpoints import DEFAULT, MAX_OVERSAMPLE

app = typer.Typer(help="Build graspable sets from object meshes.", no_args_is_help=True, add_completion=False)
objects_app = typer.Typer(help="Object catalogues.", no_args_is_help=True)
app.add_typer(objects_app, name="objects")
grasps_app = typer.Typer(help="Grasp labels.", no_args_is_help=True)
app.add_typer(grasps_app, name="grasps")
app.add_typer(sampler_app, name="sampler")


def _split(text: Optional[str]) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()] if text else []


@app.command()
def version() -> None:
    """Print the package version."""
    typer.echo(__version__)


@objects_app.command("list")
def objects_list(
    objects: str = typer.Option("ycb", "--objects", help=OBJECTS_HELP),
    as_json: bool = typer.Option(False, "--json", help="Machine-readable output."),
) -> None:
    """Print a source's catalogue, with the objects that cannot be fetched and why."""
    from gomp_data.datasets import open_source

    try:
        entries = open_source(objects).entries()
    except GompDataError as e:
        raise usage_error(str(e))
    if as_json:
        typer.echo(json.dumps([vars(e) for e in entries], indent=2))
        return
    table = Table(title=f"{objects}: {sum(e.available for e in entries)} of {len(entries)} available")
    for col in ("object", "mass (kg)", "status"):
        table.add_column(col)
    for e in entries:
        table.add_row(e.object_id, "" if e.mass is None else f"{e.mass:.3f}", "available" if e.available else f"[yellow]{e.reason}")
    console.print(table)


@app.command()
def build(
    objects: str = typer.Option("primitives", "--objects", help=OBJECTS_HELP),
    out: Path = typer.Option(..., "--out", help="Output folder (created; reused builds resume)."),
    only: Optional[str] = typer.Option(None, "--only", help="Comma-separated object ids."),
    stages: str = typer.Option("shards", "--stages", help="Comma-separated stages (their requirements run too); "
                               "assets, grasps, references, shards (default: all, ending with the shards)."),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="Worker processes (default: cores)."),
    executor: str = typer.Option("local", "--executor", help="local (process pool) or ray."),
    ray_address: Optional[str] = typer.Option(None, "--ray-address", help="Ray cluster address (default: a local Ray instance)."),
    objects_per_shard: int = typer.Option(64, "--objects-per-shard", min=1, help="Rows per Parquet shard."),
    seed: int = typer.Option(0, "--seed", help="Build seed; every random choice derives from it."),
    ycb_mirror: Optional[str] = typer.Option(None, "--ycb-mirror", help="YCB mirror: http(s)/file URL or folder."),
    units: str = typer.Option("auto", "--units", help="Mesh units: auto (mm if larger than 3 m), m, cm, mm."),
    density: float = typer.Option(500.0, "--density", min=1e-6, help="kg/m³ for objects without a known mass."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Rerun stages that failed with the same inputs."),
    grasp_sampler: str = typer.Option("se3dif", "--grasp-sampler", help="se3dif: the SE(3)-diffusion sampler (default); "
                                      "analytic: antipodal candidates (labels, baselines, sampler training)."),
    grasp_checkpoint: Optional[str] = typer.Option(None, "--grasp-checkpoint", help="Sampler checkpoint for se3dif: a file, "
                                                   "or the shipped se3dif-compact (the default; models/README.md)."),
    grasp_discriminator: Optional[str] = typer.Option(None, "--grasp-discriminator", help="Rank se3dif's oversampled "
                                                      "grasps by this discriminator (sampler train-discriminator) "
                                                      "instead of the energy."),
    grasp_max_oversample: Optional[int] = typer.Option(None, "--grasp-max-oversample", min=1, help="se3dif: draws per "
                                                       "grasp at most, more drawn where few are clear of the object's "
                                                       f"hulls (default {MAX_OVERSAMPLE})."),
    grasp_candidates: int = typer.Option(2000, "--grasp-candidates", min=1, help="Collision-free grasp candidates per "
                                         "object (analytic), or grasps sampled per object (se3dif)."),
    num_references: int = typer.Option(10, "--num-references", min=1, help="References (G) kept per object."),
    table_friction: float = typer.Option(0.5, "--table-friction", min=0.0, help="Table friction for settling."),
) -> None:
    """Run the pipeline's stages for every object of a source."""
    from gomp_data.datasets import open_source
    from gomp_data.pipelines.executors import make_executor
    from gomp_data.pipelines.runner import BuildConfig, build as run_build, resolve_stages
    from gomp_data.pipelines.stages import default_params

    if units not in ("auto", "m", "cm", "mm"):
        raise usage_error(f"--units {units!r}: expected auto, m, cm or mm")
    for flag, value in (("--grasp-checkpoint", grasp_checkpoint), ("--grasp-discriminator", grasp_discriminator),
                        ("--grasp-max-oversample", grasp_max_oversample)):
        if value is not None and grasp_sampler != "se3dif":
            raise usage_error(f"{flag} is read by --grasp-sampler se3dif only, not {grasp_sampler}")
    try:
        params = default_params(grasp_sampler, grasp_candidates, grasp_checkpoint or DEFAULT, check=True,
                                discriminator=grasp_discriminator, max_oversample=grasp_max_oversample or MAX_OVERSAMPLE)
        params["assets"].update(units=units, density=density)
        source = open_source(objects, ycb_mirror=ycb_mirror)
        params["references"].update(num_references=num_references)
        params["references"]["settle"].update(table_friction=table_friction)
        config = BuildConfig(out=out, stages=resolve_stages(_split(stages)), params=params, seed=seed,
                             retry_failed=retry_failed, objects_per_shard=objects_per_shard)
        pool = make_executor(executor, workers, ray_address)
        with _BuildProgress() as progress:
            outcomes = run_build(source, config, pool, only=_split(only) or None, on_event=progress.event)
    except GompDataError as e:  # configuration problems (a bad checkpoint among them) and a held build lock
        raise usage_error(str(e))
    _print_summary(outcomes, config.stages)
    if "shards" in config.stages:
        manifest = json.loads((out / "manifest.json").read_text())
        console.print(f"{manifest['totals']['in_shards']} objects in {len(manifest['shards'])} shards: {out / 'manifest.json'}")
    raise typer.Exit(EXIT_FAILED if any(o.failed for o in outcomes) else EXIT_OK)


@grasps_app.command("export")
def grasps_export(
    out: Path = typer.Argument(..., help="A build's output folder."),
    dest: Path = typer.Option(..., "--dest", help="Folder for <object_id>.h5."),
    fmt: str = typer.Option("acronym", "--format", help="acronym (HDF5, ACRONYM's keys)."),
) -> None:
    """Write every object's simulated grasps in ACRONYM's HDF5 layout."""
    from gomp_data.grasps.acronym import export_build

    if fmt != "acronym":
        raise usage_error(f"--format {fmt!r}: only 'acronym' is supported")
    try:
        written = export_build(out, dest)
    except GompDataError as e:
        raise usage_error(str(e))
    for path in written:
        console.print(f"{path.stem}: {path}")


app.command()(inspect)
app.command()(validate)


class _BuildProgress:
    """Rich progress for a build: one bar for objects, one transient bar per download."""

    def __init__(self) -> None:
        self.progress = Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=err_console
        )
        self.downloads = Progress(TextColumn("  {task.description}"), BarColumn(), DownloadColumn(), console=err_console, transient=True)
        self._objects = None
        self._download_tasks: dict[str, int] = {}

    def __enter__(self) -> "_BuildProgress":
        self.progress.start()
        self.downloads.start()
        return self

    def __exit__(self, *exc) -> None:
        self.downloads.stop()
        self.progress.stop()

    def event(self, kind: str, **data) -> None:
        if kind == "start":
            self._objects = self.progress.add_task("objects", total=data["total"])
            for entry in data["unavailable"]:
                err_console.print(f"[yellow]unavailable[/] {entry.object_id}: {escape(entry.reason)}")
        elif kind == "unavailable":
            self.progress.advance(self._objects)
            err_console.print(f"[yellow]unavailable[/] {escape(data['reason'])}")
        elif kind == "download":
            task = self._download_tasks.get(data["object_id"])
            if task is None:
                task = self._download_tasks[data["object_id"]] = self.downloads.add_task(data["object_id"], total=data["total"])
            self.downloads.update(task, completed=data["done"], total=data["total"])
        elif kind == "object":
            outcome = data["outcome"]
            if outcome.object_id in self._download_tasks:
                self.downloads.remove_task(self._download_tasks.pop(outcome.object_id))
            self.progress.advance(self._objects)
            stopped = outcome.stopped_at
            if stopped is not None:
                colour = "red" if stopped.status == "failed" else "yellow"
                err_console.print(f"[{colour}]{stopped.status}[/] {outcome.object_id} in {stopped.stage}: {escape(stopped.error['message'])}")


def _print_summary(outcomes, stages: tuple[str, ...]) -> None:
    table = Table(title=f"{sum(o.ok for o in outcomes)} of {len(outcomes)} objects built")
    for col in ("object", "stages done", "time (s)", "error"):
        table.add_column(col)
    for o in outcomes:
        done = [s.stage + (" (cached)" if s.status == "cached" else "") for s in o.stages if s.status in ("done", "cached")]
        stopped = o.stopped_at
        colour = "red" if o.failed else "yellow"
        error = f"[{colour}]{stopped.stage}: {stopped.error['type']}: {escape(stopped.error['message'])}" if stopped else ""
        table.add_row(o.object_id, ", ".join(done) or "-", f"{o.seconds:.1f}", error)
    console.print(table)
