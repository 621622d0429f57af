"""`gomp-data sampler`: train, sample from and evaluate the SE(3)-diffusion grasp sampler.
Exit codes: 0 done, 2 a usage or configuration error."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from gomp_data.cli.console import OBJECTS_HELP, console, err_console, progress, usage_error
from gomp_data.grasps.se3dif.checkpoints import MAX_OVERSAMPLE

sampler_app = typer.Typer(help="The SE(3)-diffusion grasp sampler.", no_args_is_help=True)
MAX_OVERSAMPLE_OPTION = typer.Option(MAX_OVERSAMPLE, "--max-oversample", min=1, help="Draws per grasp at most: where few "
                                     "draws are clear of the object, more are drawn, up to this many a grasp.")


def _load(checkpoint: str):
    from gomp_data.errors import GompDataError
    from gomp_data.grasps.se3dif.checkpoints import resolve
    from gomp_data.grasps.se3dif.train import load

    try:
        return load(resolve(checkpoint))
    except GompDataError as e:
        raise usage_error(f"--checkpoint {e}")


def _with_progress(steps: int, validated: str, run):
    """run(report) under a progress bar of `steps` training steps; a GompDataError is a usage error."""
    from gomp_data.errors import GompDataError

    with progress() as bar:
        task = bar.add_task("loading objects", total=steps)

        def report(step: int, loss: float, validation: float | None) -> None:
            text = f"step loss {loss:.3f}" + (f", {validated} {validation:.3f}" if validation is not None else "")
            bar.update(task, completed=step, description=text)

        try:
            return run(report)
        except GompDataError as e:
            raise usage_error(str(e))


@sampler_app.command("train")
def train(
    grasps: Path = typer.Option(..., "--grasps", help="A build folder with the grasps stage done (its labels are the data)."),
    out: Path = typer.Option(..., "--out", help="Checkpoint file (.pt); the loss plot goes beside it (.png)."),
    config: str = typer.Option("compact", "--config", help="compact (2-core CPU), narrow (compact, its decoder half "
                               "as wide: 1.4-1.5× the sampling speed) or paper (SE(3)-DiF's size, for a GPU)."),
    steps: int = typer.Option(6000, "--steps", min=1),
    seed: int = typer.Option(0, "--seed"),
    resume: bool = typer.Option(False, "--resume", help="Continue from --out when it exists."),
) -> None:
    """Train on the analytic annotator's successful grasps of a build's training split, validating on its
    validation split (the build's split.json)."""
    from dataclasses import replace

    from gomp_data.grasps.se3dif.model import CONFIGS
    from gomp_data.grasps.se3dif.train import TrainConfig, train as run

    if config not in CONFIGS:
        raise usage_error(f"--config {config!r}: expected one of {', '.join(CONFIGS)}")
    settings = replace(TrainConfig(), steps=steps, seed=seed)
    history = _with_progress(steps, "held-out", lambda report: run(grasps, out, settings, CONFIGS[config], resume=resume,
                                                                  progress=report))
    console.print(f"held-out loss {history['validation'][0]:.3f} → {history['validation'][-1]:.3f} after "
                  f"{history['step'][-1]} steps ({history['seconds'][-1]:.0f} s): {out}, {out.with_suffix('.png')}")


def _load_discriminator(path: Path):
    from gomp_data.errors import GompDataError
    from gomp_data.grasps.se3dif.discriminator import load_discriminator

    try:
        return load_discriminator(path)[0]
    except GompDataError as e:
        raise usage_error(f"--discriminator {e}")


@sampler_app.command("train-discriminator")
def train_discriminator(
    samples: Path = typer.Option(..., "--samples", help="A build whose grasps the sampler proposed (--grasp-sampler "
                                 "se3dif): its labelled samples are the data."),
    out: Path = typer.Option(..., "--out", help="Checkpoint file (.pt); the curve goes beside it (.png)."),
    steps: int = typer.Option(3000, "--steps", min=1),
    seed: int = typer.Option(0, "--seed"),
    resume: bool = typer.Option(False, "--resume", help="Continue from --out when it exists."),
) -> None:
    """Train a discriminator on the sampler's own successes and failures of a build's training split,
    validating its ranking (AUC) on the validation split."""
    from dataclasses import replace

    from gomp_data.grasps.se3dif.discriminator import DiscriminatorTraining, train_discriminator as run

    settings = replace(DiscriminatorTraining(), steps=steps, seed=seed)
    history = _with_progress(steps, "held-out AUC", lambda report: run(samples, out, settings, resume=resume, progress=report))
    console.print(f"held-out AUC {history['validation_auc'][0]:.3f} → {history['validation_auc'][-1]:.3f} (best "
                  f"{max(history['validation_auc']):.3f}) after {history['step'][-1]} steps: {out}, {out.with_suffix('.png')}")


@sampler_app.command("sample")
def sample(
    checkpoint: str = typer.Option("se3dif-compact", "--checkpoint", help="A file, or the shipped se3dif-compact."),
    mesh: Path = typer.Option(..., "--mesh", help="A mesh in metres; grasps come in its frame."),
    n: int = typer.Option(100, "-n", min=1),
    out: Optional[Path] = typer.Option(None, "--out", help="Write the grasps as (n, 4, 4) .npy."),
    seed: int = typer.Option(0, "--seed"),
    max_oversample: int = MAX_OVERSAMPLE_OPTION,
) -> None:
    """Sample grasps for one mesh."""
    import time

    import numpy as np
    import trimesh

    from gomp_data.grasps.se3dif.data import surface_cloud
    from gomp_data.grasps.se3dif.sample import sample_grasps

    net, _ = _load(checkpoint)
    try:
        shape = trimesh.load(mesh, force="mesh")
    except (OSError, ValueError) as e:
        raise usage_error(f"--mesh {mesh}: cannot be read ({e})")
    if not len(shape.faces):
        raise usage_error(f"--mesh {mesh}: no faces")
    start = time.perf_counter()
    grasps = sample_grasps(net, surface_cloud(shape, np.random.default_rng(seed)), n, seed, max_oversample=max_oversample)
    seconds = time.perf_counter() - start
    if out is not None:
        np.save(out, grasps)
    console.print(f"{n} grasps in {seconds:.2f} s ({n / seconds:.0f}/s)" + (f": {out}" if out else ""))


@sampler_app.command("eval")
def evaluate(
    checkpoint: str = typer.Option("se3dif-compact", "--checkpoint", help="A file, or the shipped se3dif-compact."),
    objects: str = typer.Option("ycb", "--objects", help=OBJECTS_HELP),
    out: Path = typer.Option(..., "--out", help="Build folder for the objects' assets and annotator labels (reused when built)."),
    split: str = typer.Option("validation", "--split", help="validation or training (the objects the checkpoint held out "
                              "or trained on), test (its split's test side), held-out (validation and test), or all."),
    only: Optional[str] = typer.Option(None, "--only", help="Comma-separated object ids (instead of --split)."),
    n: int = typer.Option(100, "-n", min=1, help="Grasps sampled per object."),
    ycb_mirror: Optional[str] = typer.Option(None, "--ycb-mirror"),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="Worker processes for the build."),
    seed: int = typer.Option(0, "--seed", help="The build's seed (the labels' cache key includes it)."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Write the figures as JSON."),
    discriminator: Optional[Path] = typer.Option(None, "--discriminator", help="Rank the oversampled grasps by this "
                                                 "discriminator (sampler train-discriminator) instead of the energy."),
    max_oversample: int = MAX_OVERSAMPLE_OPTION,
    sample_seed: Optional[int] = typer.Option(None, "--sample-seed", help="Seed of the sampling, the object's "
                                              "cloud and the random poses (default: --seed), to measure the figures' spread."),
) -> None:
    """Sample for each object, score every grasp with the annotator's collision check and
    MuJoCo trial, and compare with the analytic candidates and random poses."""
    from gomp_data.datasets import open_source
    from gomp_data.errors import GompDataError
    from gomp_data.grasps.se3dif.evaluate import evaluate_object, summarise
    from gomp_data.pipelines.executors import make_executor
    from gomp_data.pipelines.runner import BuildConfig, build, resolve_stages
    from gomp_data.pipelines.stages import default_params

    net, meta = _load(checkpoint)
    ranker = _load_discriminator(discriminator) if discriminator is not None else None
    if ranker is not None and net.config.oversample < 2:
        raise usage_error(f"--discriminator: {checkpoint} draws one sample per grasp (oversample 1); there is nothing to rank")
    test = meta.get("split", {}).get("test", [])  # a checkpoint trained on a build's split knows its test side
    splits = {"validation": meta["validation_objects"], "training": meta["training_objects"], "test": test,
              "held-out": meta["validation_objects"] + test, "all": meta["training_objects"] + meta["validation_objects"] + test}
    if not only and split not in splits:
        raise usage_error(f"--split {split!r}: expected one of {', '.join(splits)}")
    ids = [i.strip() for i in only.split(",") if i.strip()] if only else sorted(splits[split])
    if not ids:
        raise usage_error(f"--split {split}: {checkpoint} records no such objects")
    try:
        source = open_source(objects, ycb_mirror=ycb_mirror)
        params = default_params("analytic")  # the labels the sampler is measured against
        config = BuildConfig(out=out, stages=resolve_stages(["grasps"]), params=params, seed=seed)
        outcomes = build(source, config, make_executor("local", workers, None), only=ids)
    except GompDataError as e:
        raise usage_error(str(e))
    ready = [o.object_id for o in outcomes if o.ok]
    for o in outcomes:
        if not o.ok:
            reason = o.stopped_at.error["message"] if o.stopped_at else "not built"
            err_console.print(f"[yellow]skipped[/] {o.object_id}: {escape(reason)}")
    sampling_seed = seed if sample_seed is None else sample_seed
    rows = []
    with progress() as bar:
        task = bar.add_task("objects", total=len(ready))
        for object_id in ready:
            try:
                rows.append(evaluate_object(net, out, object_id, n, sampling_seed, discriminator=ranker,
                                            max_oversample=max_oversample))
            except GompDataError as e:
                raise usage_error(str(e))
            bar.advance(task)
    if not rows:
        raise usage_error("no object could be evaluated")
    from gomp_data.grasps.se3dif.checkpoints import checkpoint_params
    from gomp_data.grasps.se3dif.model import SAMPLING_FIELDS

    report = {"checkpoint": str(checkpoint), "checkpoint_sha256": checkpoint_params(checkpoint, check=False)["checkpoint_sha256"],
              "sampling": {f: getattr(net.config, f) for f in SAMPLING_FIELDS},
              "discriminator": str(discriminator) if discriminator else None,
              "split": "only" if only else split, "samples_per_object": n, "max_oversample": max_oversample,
              "seed": seed, "sample_seed": sampling_seed, **summarise(rows), "objects": rows}
    table = Table(title=f"{Path(checkpoint).name} on {len(rows)} objects ({report['split']})")
    for column in ("object", "success", "collision-free", "coverage", "EMD", "analytic", "analytic (FCL-clear)", "random"):
        table.add_column(column)
    for r in rows + [{"object_id": "mean", **report}]:
        table.add_row(r["object_id"], f"{r['success_rate']:.2f}", f"{r['collision_free_rate']:.2f}", f"{r['coverage']:.2f}",
                      f"{r['emd']:.3f}", f"{r['analytic_success_rate']:.2f}", f"{r['analytic_collision_free_success_rate']:.2f}",
                      f"{r['random_success_rate']:.2f}")
    console.print(table)
    console.print(f"{report['grasps_per_second']:.0f} grasps/s sampled")
    if json_out is not None:
        json_out.write_text(json.dumps(report, indent=2) + "\n")
