"""The pipeline's stages: thin wrappers that call the library with the stage's parameters."""

from __future__ import annotations

from gomp_data.assets.build import AssetParams, build_assets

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


ASSETS = Stage(name="assets", version=1, requires=(), run=_run_assets)

STAGES: dict[str, Stage] = {s.name: s for s in (ASSETS,)}
"""Every stage in pipeline order."""


def default_params() -> dict[str, dict]:
    return {"assets": AssetParams().to_dict()}
