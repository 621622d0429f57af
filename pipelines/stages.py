"""The pipeline's stages: thin wrappers that call the library with the stage's parameters."""

from __future__ import annotations

from gomp_data.assets.build import AssetParams, build_assets
from gomp_data.assets.decompose import DecompositionParams

from .stage import Stage, StageContext


def asset_params(params: dict) -> AssetParams:
    """AssetParams from the JSON form the stage record keeps (so the key sees every field)."""
    decomposition = dict(params.get("decomposition", {}))
    if "thresholds" in decomposition:
        decomposition["thresholds"] = tuple(decomposition["thresholds"])
    decomposition.pop("target", None)
    return AssetParams(
        units=params.get("units", "auto"),
        density=params.get("density", AssetParams.density),
        sliver_faces=params.get("sliver_faces", AssetParams.sliver_faces),
        decomposition=DecompositionParams(**decomposition),
    )


def _run_assets(ctx: StageContext) -> dict:
    meta, timings = build_assets(
        ctx.spec.mesh_path,
        ctx.out_dir,
        object_id=ctx.spec.object_id,
        mass=ctx.spec.mass,
        provenance=ctx.spec.provenance,
        params=asset_params(ctx.params),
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
