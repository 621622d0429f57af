"""The build's last step, in the driver: shards from the objects' rows, then the manifest."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from gomp_data import __version__
from gomp_data.grasps.artifacts import GraspSummary
from gomp_data.shards.writer import Row, write_manifest, write_shards


def object_status(outcome) -> dict:
    """What the manifest says of one object: its counts, or the stage that failed and why."""
    summaries = {s.stage: s.summary or {} for s in outcome.stages}
    stopped = outcome.stopped_at
    status: dict = {"status": "ok" if stopped is None else stopped.status}
    if summaries.get("grasps"):
        g = GraspSummary.from_dict(summaries["grasps"])
        status |= {"grasp_sampler": g.sampler, "grasps": g.collision_free, "successes": g.successes,
                   "success_rate": g.success_rate_collision_free}
    if summaries.get("references"):
        status["references"] = summaries["references"]["kept"]
    if stopped is not None:
        status |= {"stage": stopped.stage, "error": {"type": stopped.error["type"], "message": stopped.error["message"]}}
    return status


def write_graspsets(out: Path, build: dict, outcomes: Iterable, unavailable: dict[str, str], rows: list[Row],
                    objects_per_shard: int, library_versions: dict[str, str]) -> dict:
    """Write shards from `rows` (the objects whose stages all succeeded) and the manifest for every
    object of the build; `unavailable` maps the ids the source could not provide to the reason."""
    shards = write_shards(out, rows, objects_per_shard)
    objects = {o.object_id: object_status(o) for o in outcomes}
    objects |= {i: {"status": "unavailable", "reason": r} for i, r in unavailable.items()}
    for index, shard in enumerate(shards):
        for object_id in shard["objects"]:
            objects[object_id]["shard"] = index
    return write_manifest(out, build | {"objects_per_shard": objects_per_shard}, shards, objects, __version__, library_versions)
