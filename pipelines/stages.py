"""The pipeline's stages: thin wrappers that call the library with the stage's parameters."""

from __future__ import annotations

from gomp_data.assets.build import AssetParams, build_assets
from gomp_data.errors import ConfigError
from gomp_data.grasps.annotate import AnnotationParams, annotate
from gomp_data.references.build import ReferenceParams, build_references
from gomp_data.shards.reader import table_records
from gomp_data.shards.row import object_row, write_row

from .stage import Stage, StageContext


def _run_assets(ctx: StageContext) -> dict:
    meta, timings = build_assets(
        ctx.spec.mesh_path,
        ctx.out_dir,
        object_id=ctx.spec.object_id,
        mass=ctx.spec.mass,
        provenance=ctx.spec.provenance,
        params=AssetParams.from_dict(ctx.params),
        seed=ctx.seed,
    )
    return {
        "mass": meta["mass"],
        "hull_count": meta["hull_count"],
        "fidelity": meta["fidelity"],
        "warnings": meta["warnings"],
        "timings": timings,
    }


def _run_grasps(ctx: StageContext) -> dict:
    params = dict(ctx.params)
    sampler = params.pop("sampler", "analytic")
    if sampler == "se3dif":
        from gomp_data.grasps.se3dif.synthesize import SynthesisParams, synthesize

        synthesis = {"samples": params.pop("candidates"), "trial": params.pop("trial"), **params.pop("se3dif", {})}
        return synthesize(ctx.inputs["assets"], ctx.out_dir, SynthesisParams.from_dict(synthesis), seed=ctx.seed)
    if sampler != "analytic":
        raise ConfigError(f"grasp sampler {sampler!r} is not available; use 'analytic' or 'se3dif'")
    params.pop("se3dif", None)
    return annotate(ctx.inputs["assets"], ctx.out_dir, AnnotationParams.from_dict(params), seed=ctx.seed)


def _run_references(ctx: StageContext) -> dict:
    params = ReferenceParams.from_dict(ctx.params)
    return build_references(ctx.inputs["assets"], ctx.inputs["grasps"], ctx.out_dir, params, seed=ctx.seed)


def _run_shards(ctx: StageContext) -> dict:
    row = object_row(ctx.inputs["assets"], ctx.inputs["grasps"], ctx.inputs["references"], f"objects/{ctx.spec.object_id}", ctx.seed)
    write_row(row, ctx.out_dir)
    record = next(table_records(row))
    return {"grasps": len(record["grasp_success"]), "references": len(record["ref_T_world_obj"])}


ASSETS = Stage(name="assets", version=5, requires=(), run=_run_assets)
GRASPS = Stage(name="grasps", version=2, requires=("assets",), run=_run_grasps)
REFERENCES = Stage(name="references", version=2, requires=("assets", "grasps"), run=_run_references)
SHARDS = Stage(name="shards", version=2, requires=("assets", "grasps", "references"), run=_run_shards)
"""The object's shard row; the driver then writes the shards and the manifest from the rows."""

STAGES: dict[str, Stage] = {s.name: s for s in (ASSETS, GRASPS, REFERENCES, SHARDS)}
"""Every stage in pipeline order."""


def default_params() -> dict[str, dict]:
    return {"assets": AssetParams().to_dict(), "grasps": {"sampler": "analytic"} | AnnotationParams().to_dict(),
            "references": ReferenceParams().to_dict(), "shards": {}}
