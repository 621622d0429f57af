"""The pipeline's stages: thin wrappers that call the library with the stage's parameters."""

from __future__ import annotations

from gomp_data.assets.build import AssetParams, build_assets
from gomp_data.errors import ConfigError
from gomp_data.grasps.annotate import AnnotationParams, annotate
from gomp_data.grasps.artifacts import SAMPLERS
from gomp_data.grasps.se3dif.checkpoints import DEFAULT, MAX_OVERSAMPLE, checkpoint_params, resolve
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


def grasp_params(sampler: str = "se3dif", candidates: int = 2000, checkpoint: str = DEFAULT, check: bool = False,
                 discriminator: str | None = None, max_oversample: int = MAX_OVERSAMPLE) -> dict:
    """The grasps stage's parameters: the sampler, the grasps per object, the trial, and only
    what the chosen sampler reads (for se3dif the checkpoint, the discriminator ranking its
    samples when one is given and the most draws a grasp; the friction cone for analytic), so
    that the cache key changes with nothing else. `check` loads the checkpoint and the
    discriminator first."""
    if sampler not in SAMPLERS:
        raise ConfigError(f"grasp sampler {sampler!r}: expected one of {', '.join(SAMPLERS)}")
    annotation = AnnotationParams(candidates=candidates).to_dict()
    if sampler == "analytic":
        if discriminator is not None:
            raise ConfigError("a grasp discriminator ranks the se3dif sampler's samples; the analytic annotator reads none")
        return {"sampler": "analytic", **annotation}
    if max_oversample < 1:
        raise ConfigError(f"max_oversample {max_oversample}: expected at least 1 draw a grasp")
    se3dif = checkpoint_params(checkpoint, check=check) | {"max_oversample": max_oversample}
    if discriminator is not None:
        from gomp_data.grasps.se3dif.discriminator import discriminator_params  # torch, only here

        se3dif |= discriminator_params(discriminator, check=check)
        if check:
            from gomp_data.grasps.se3dif.train import load

            if load(resolve(checkpoint))[0].config.oversample < 2:
                raise ConfigError(f"grasp checkpoint {checkpoint} draws one sample per grasp (oversample 1): "
                                  "there is nothing for a discriminator to rank")
    return {"sampler": "se3dif", "candidates": candidates, "trial": annotation["trial"], "se3dif": se3dif}


def _run_grasps(ctx: StageContext) -> dict:
    params = dict(ctx.params)
    if params.pop("sampler") == "se3dif":
        from gomp_data.grasps.se3dif.synthesize import SynthesisParams, synthesize  # torch, only here

        synthesis = SynthesisParams.from_dict({"samples": params["candidates"], "trial": params["trial"], **params["se3dif"]})
        return synthesize(ctx.inputs["assets"], ctx.out_dir, synthesis, seed=ctx.seed)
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
GRASPS = Stage(name="grasps", version=3, requires=("assets",), run=_run_grasps)
"""3: one artifact set and summary for both samplers (the sampler's colliding and failed samples kept)."""
REFERENCES = Stage(name="references", version=4, requires=("assets", "grasps"), run=_run_references)
"""3: the rejection's reason as a sentence; drift angles by `poses.rotation_angle`. 4: a settled
pose whose mesh reaches into the table (where trimmed hulls do not cover it) is not a reference."""
SHARDS = Stage(name="shards", version=2, requires=("assets", "grasps", "references"), run=_run_shards)
"""The object's shard row; the driver then writes the shards and the manifest from the rows."""

STAGES: dict[str, Stage] = {s.name: s for s in (ASSETS, GRASPS, REFERENCES, SHARDS)}
"""Every stage in pipeline order."""


def default_params(sampler: str = "se3dif", candidates: int = 2000, checkpoint: str = DEFAULT, check: bool = False,
                   discriminator: str | None = None, max_oversample: int = MAX_OVERSAMPLE) -> dict[str, dict]:
    """Every stage's defaults, the grasps from `grasp_params(sampler, candidates, checkpoint, check,
    discriminator, max_oversample)`: by default the design card's build, grasps from the shipped
    SE(3)-diffusion checkpoint ranked by energy."""
    return {"assets": AssetParams().to_dict(),
            "grasps": grasp_params(sampler, candidates, checkpoint, check, discriminator, max_oversample),
            "references": ReferenceParams().to_dict(), "shards": {}}
