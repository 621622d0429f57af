"""The assets stage on real meshes: repair of bad inputs, mass properties, hull fidelity, MJCF/USD."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import trimesh
from pxr import Usd, UsdPhysics
from scipy.spatial import ConvexHull

from gomp_data.assets.build import AssetParams, build_assets
from gomp_data.assets.decompose import DecompositionParams, decompose, limit_vertices, merge_hulls
from gomp_data.assets.fidelity import FidelityTarget, SurfaceDistance, measure, union_solid
from gomp_data.assets.repair import load_mesh, manifold_to_trimesh, repair, trimesh_to_manifold
from gomp_data.assets.trim import TrimParams, best_slab, sample_in_hull, trim_hull, trim_hulls
from gomp_data.datasets import primitives
from gomp_data.errors import MeshError
from gomp_data.seeds import derive_seed


def write(tmp_path, name, data: bytes):
    path = tmp_path / name
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    "name,data,message",
    [
        ("empty.obj", b"", "empty"),
        ("garbage.stl", bytes(range(256)) * 7, "could not parse|no triangles"),
        ("nothing.obj", b"# only a comment\n", "no triangles|could not parse"),
    ],
)
def test_unreadable_files_are_named(tmp_path, name, data, message):
    with pytest.raises(MeshError, match=message):
        load_mesh(write(tmp_path, name, data))


def test_nan_vertices_are_rejected(tmp_path):
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    box.vertices[3] = np.nan
    path = tmp_path / "nan.obj"
    path.write_text(trimesh.exchange.obj.export_obj(box))
    with pytest.raises(MeshError, match="NaN or infinite"):
        repair(load_mesh(path))


def test_flat_mesh_is_rejected():
    flat = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2]])
    with pytest.raises(MeshError, match="flat"):
        repair(flat)


def test_open_shell_is_named():
    cup = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    cup.update_faces(cup.triangles_center[:, 2] < 0.03)  # cut the cap off: a hole fill_holes cannot close
    with pytest.raises(MeshError, match="open"):
        repair(cup)


def test_millimetre_mesh_is_rescaled_with_a_warning():
    box = trimesh.creation.box((60.0, 120.0, 50.0))  # mm
    mesh, report = repair(box)
    assert report.units_scale == 0.001
    assert "millimetres" in report.warnings[0]
    np.testing.assert_allclose(mesh.extents, [0.06, 0.12, 0.05], rtol=1e-6)
    mesh_m, report_m = repair(box, units="mm")
    assert report_m.units_scale == 0.001 and not report_m.warnings


def test_triangle_soup_and_overlapping_parts_become_one_solid():
    """STL-like duplicated vertices are merged; two interpenetrating boxes are united."""
    a = trimesh.creation.box((0.1, 0.04, 0.04))
    b = trimesh.creation.box((0.04, 0.1, 0.04))
    soup = trimesh.util.concatenate([a, b])
    soup = trimesh.Trimesh(soup.triangles.reshape(-1, 3), np.arange(len(soup.faces) * 3).reshape(-1, 3), process=False)
    mesh, _ = repair(soup)
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(2 * 0.1 * 0.04 * 0.04 - 0.04**3, rel=1e-5)


def test_closed_slivers_are_dropped_and_open_meshes_still_mended(monkeypatch):
    """Closed meshes go to manifold3d as they are, which would keep a tiny closed tetrahedron: it
    is dropped as a sliver. A box missing a triangle is refused there and mended on trimesh's path."""
    from gomp_data.assets import repair as repair_module

    trimesh_path, calls = repair_module._solid_components, []

    def counted(*args):
        calls.append(args)
        return trimesh_path(*args)

    monkeypatch.setattr(repair_module, "_solid_components", counted)
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    speck = trimesh.creation.box((0.002, 0.002, 0.002)).apply_translation([0.2, 0, 0])
    speck = trimesh.convex.convex_hull(speck.vertices[[0, 1, 2, 4]])  # a tetrahedron: 4 faces
    mesh, report = repair(trimesh.util.concatenate([box, speck]))
    assert not calls  # manifold3d's path
    assert (report.dropped_components, report.dropped_faces, report.filled_holes) == (1, 4, False)
    assert mesh.volume == pytest.approx(1e-3, rel=1e-5)
    holed = trimesh.Trimesh(box.vertices, box.faces[1:])
    mesh, report = repair(holed)
    assert len(calls) == 1  # trimesh's path
    assert mesh.is_watertight and mesh.volume == pytest.approx(1e-3, rel=1e-5)


def test_ycb_slivers_are_dropped(ycb_mesh):
    """025_mug ships with detached two-triangle slivers (see shared/ycb/README.md)."""
    raw = load_mesh(ycb_mesh("025_mug"))
    mesh, report = repair(raw)
    assert mesh.is_watertight and report.dropped_components >= 1
    assert len(mesh.split(only_watertight=False)) == 1


def test_merge_respects_budget_and_limit_vertices_keeps_volume():
    rng = np.random.default_rng(0)
    parts = [rng.normal(size=(40, 3)) * 0.01 + [0.03 * i, 0, 0] for i in range(10)]
    merged = merge_hulls(parts, max_hulls=4, free_volume=0.0)
    assert len(merged) == 4
    assert sum(len(p) for p in parts) >= sum(len(m) for m in merged)
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    reduced = limit_vertices(sphere.vertices, 64)
    hull = trimesh.convex.convex_hull(reduced)
    assert len(reduced) == 64
    assert hull.volume == pytest.approx(sphere.convex_hull.volume, rel=1e-9)
    assert np.abs(np.linalg.norm(reduced, axis=1) - 0.05).max() < 0.003


def test_fidelity_of_an_exact_and_a_bloated_decomposition():
    box = trimesh.creation.box((0.1, 0.06, 0.04))
    halves = [trimesh.creation.box((0.05, 0.06, 0.04)).apply_translation([s * 0.025, 0, 0]) for s in (-1, 1)]
    exact = measure(box, halves)
    assert exact.volume_ratio == pytest.approx(1.0, abs=1e-6)
    assert exact.surface_p95 <= 1e-3  # below 1 mm the distance is a k-d tree upper bound
    assert exact.meets(FidelityTarget())
    bloated = measure(box, [trimesh.creation.box((0.12, 0.08, 0.06))])
    assert bloated.volume_ratio > 1.25 and bloated.surface_p95 > 0.005
    assert not bloated.meets(FidelityTarget())


@pytest.mark.parametrize(
    "mesh",
    [
        trimesh.creation.icosphere(subdivisions=3, radius=0.05),
        # long thin cap triangles beside the sides' shorter ones
        trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64),
    ],
    ids=["sphere", "cylinder"],
)
def test_surface_distance_is_exact_where_it_matters_and_never_low(mesh):
    rng = np.random.default_rng(1)
    points = mesh.sample(1000, seed=2) * rng.uniform(0.7, 1.3, size=(1000, 1))
    # Brute force over every triangle (trimesh.proximity.closest_point misses the nearest
    # triangle by about 1e-6 m for a few of the sphere's points).
    pairs = np.repeat(points, len(mesh.faces), axis=0)
    closest = trimesh.triangles.closest_point(np.tile(mesh.triangles, (len(points), 1, 1)), pairs)
    exact = np.linalg.norm(pairs - closest, axis=1).reshape(len(points), -1).min(axis=1)
    distance = SurfaceDistance(mesh)
    fast = distance(points)
    assert (fast >= exact - 1e-12).all()
    far = exact > 1e-3
    np.testing.assert_allclose(fast[far], exact[far], rtol=1e-9)
    assert (fast[~far] <= 1e-3 + 1e-12).all()
    assert len(distance.groups) >= 2  # so the search across size groups is what is checked


def test_points_sampled_in_a_hull_are_uniform():
    """Against rejection sampling in a lopsided hull: the same mean and covariance (a sampler
    that picks tetrahedra by count instead of volume, or leans to the centre, fails)."""
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(30, 3)) * [0.03, 0.02, 0.01] + [0.1, 0.0, -0.05]
    cloud[0] = [0.2, 0.05, -0.05]  # one far vertex makes the hull's fan tetrahedra very unequal
    planes = ConvexHull(cloud).equations
    points = sample_in_hull(cloud, 80000, rng)
    assert (points @ planes[:, :3].T + planes[:, 3] <= 1e-12).all()
    box = rng.uniform(cloud.min(axis=0), cloud.max(axis=0), size=(600000, 3))
    reference = box[(box @ planes[:, :3].T + planes[:, 3] <= 0).all(axis=1)]
    np.testing.assert_allclose(points.mean(axis=0), reference.mean(axis=0), atol=5e-4)
    np.testing.assert_allclose(np.cov(points.T), np.cov(reference.T), rtol=0.05, atol=1e-6)


def test_best_slab_keeps_the_heaviest_run():
    weight = np.array([-1.0, -1.0, 2.0, -1.0, 3.0, -1.0, -5.0, 1.0])
    projection = np.arange(8.0)[::-1]  # the order is the projection's, not the array's
    assert best_slab(projection, weight) == (4.0, 3.0, 5.0)


def test_trimming_drops_empty_hulls_and_leaves_full_ones():
    box = trimesh.creation.box((0.1, 0.06, 0.04))
    away = box.vertices + [0.3, 0.0, 0.0]
    trimmed = trim_hulls(box, [box.vertices, away])
    assert len(trimmed) == 1
    assert trimesh.convex.convex_hull(trimmed[0]).volume == pytest.approx(box.volume, rel=1e-6)
    # A hull whose only mesh sample is a single point would be cut to a slab of no thickness
    # (065-c_cups met this): it is dropped, not turned into a hull without points.
    cube = trimesh.creation.box((1.0, 1.0, 1.0)).vertices
    points = sample_in_hull(cube, 500, np.random.default_rng(0))
    one = np.zeros(len(points), dtype=bool)
    one[7] = True
    assert trim_hull(cube, points, one, 1.0, TrimParams()) is None


def test_a_thin_curved_wall_is_trimmed_to_the_fidelity_target():
    """A bowl with a 1 mm wall, as YCB's 024_bowl: CoACD's hulls fill 2.5 times its volume."""
    bowl = manifold_to_trimesh(primitives.bowl(radius=0.08, height=0.06, wall=0.001, foot_radius=0.04))
    result = decompose(bowl, seed=0)
    plain = [a for a in result.attempts if a["threshold"] is not None and not a["trimmed"]]
    assert plain[0]["volume_ratio"] > 2.0
    assert result.trimmed and result.meets_target, result.attempts
    assert len(result.hulls) <= 64 and all(len(h.vertices) <= 64 for h in result.hulls)
    assert result.fidelity.surface_p95 < 0.0025
    # Neither bound sees wall left outside every hull; here 0.57 of the bowl stays covered, the
    # price of trimming CoACD's coarsest result (0.69 from CoACD at 0.1, 0.82 at 0.05).
    solid = trimesh_to_manifold(bowl)
    assert (union_solid([h.vertices for h in result.hulls]) ^ solid).volume() / solid.volume() > 0.5


def test_plain_hulls_that_meet_the_target_are_kept():
    """An L-shaped bookend: two CoACD pieces fit it, so they are neither kept apart nor trimmed."""
    bookend = manifold_to_trimesh(primitives.bookend(width=0.14, depth=0.12, height=0.16, thickness=0.02))
    result = decompose(bookend, seed=0)
    assert result.meets_target and not result.trimmed
    assert [(a["threshold"], a["hulls"]) for a in result.attempts] == [(None, 1), (0.15, 2)]
    # The single hull holds far more than 1.25 times the bookend, so its surface was never measured.
    single = result.attempts[0]
    assert single["volume_ratio"] > 1.25 and single["surface_p95"] is None and single["samples"] == 0


def test_the_single_hull_is_measured_when_coacd_finds_no_pieces():
    """At a concavity threshold no bookend reaches, CoACD keeps it whole: the single hull, which
    its volume alone had ruled out, is then measured after all and kept as the closest result."""
    bookend = manifold_to_trimesh(primitives.bookend(width=0.14, depth=0.12, height=0.16, thickness=0.02))
    result = decompose(bookend, DecompositionParams(thresholds=(0.9,)), seed=0)
    assert len(result.hulls) == 1 and result.threshold is None and not result.meets_target
    assert [a["samples"] > 0 for a in result.attempts] == [True]
    # The screen's qhull volume is the one the measured union has.
    assert ConvexHull(bookend.vertices).volume / bookend.volume == pytest.approx(result.fidelity.volume_ratio, rel=1e-4)
    assert result.fidelity.volume_ratio > 1.25 and result.fidelity.surface_p95 > 0.005


def test_pieces_are_kept_apart_when_merged_hulls_reach_too_far(ycb_mesh):
    """070-a_colored_wood_blocks at CoACD 0.15 (the build's seed): its 24 pieces merged to 6 hulls
    reach 5.1 mm from its surface at the 95th percentile, kept apart 3.7 mm, so no finer threshold runs."""
    mesh, _ = repair(load_mesh(ycb_mesh("070-a_colored_wood_blocks")))
    mesh.apply_translation(-mesh.center_mass)
    result = decompose(mesh, seed=derive_seed(0, "070-a_colored_wood_blocks", "assets"))
    assert result.apart and not result.trimmed and result.meets_target and result.threshold == 0.15
    merged = result.attempts[1]
    assert (merged["threshold"], merged["apart"], merged["meets_target"]) == (0.15, False, False)
    assert merged["volume_ratio"] <= 1.25 and merged["surface_p95"] > 0.005  # it missed on distance alone
    assert merged["hulls"] < len(result.hulls) <= 64


@pytest.fixture(scope="module")
def mug_assets(ycb_mesh, tmp_path_factory):
    out = tmp_path_factory.mktemp("mug_assets")
    meta, _ = build_assets(ycb_mesh("025_mug"), out, object_id="025_mug", mass=0.118, provenance={"source": "test"}, seed=3)
    return out, meta


def test_mug_assets_meet_budget_and_fidelity(mug_assets):
    out, meta = mug_assets
    assert 1 <= meta["hull_count"] <= 64 and meta["hull_max_vertices"] <= 64
    assert meta["fidelity"]["meets_target"], meta["decomposition"]
    hulls = [trimesh.load(out / f, force="mesh") for f in meta["hull_files"]]
    assert all(len(h.vertices) <= 64 for h in hulls)
    assert json.loads((out / "meta.json").read_text()) == meta
    assert set(meta) >= {"mass", "com", "inertia", "volume", "bbox_min", "bbox_max", "keypoints", "hull_count",
                         "mesh_sha256", "units_scale", "source"}


def test_mug_mjcf_mass_and_inertia_match_the_mesh(mug_assets):
    out, meta = mug_assets
    model = mujoco.MjModel.from_xml_path(str(out / "object.xml"))
    assert model.body_mass[1] == pytest.approx(meta["mass"], rel=1e-2)
    mesh = trimesh.load(out / "mesh.obj", force="mesh")
    expected = np.sort(np.linalg.eigvalsh(mesh.moment_inertia * meta["mass"] / mesh.volume))
    np.testing.assert_allclose(np.sort(model.body_inertia[1]), expected, rtol=0.05)
    np.testing.assert_allclose(mesh.center_mass, 0.0, atol=1e-6)


def test_mug_usd_has_the_physics_schemas(mug_assets):
    out, meta = mug_assets
    stage = Usd.Stage.Open(str(out / "object.usd"))
    root = stage.GetDefaultPrim()
    assert root.HasAPI(UsdPhysics.RigidBodyAPI) and root.HasAPI(UsdPhysics.MassAPI)
    assert UsdPhysics.MassAPI(root).GetMassAttr().Get() == pytest.approx(meta["mass"], rel=1e-6)
    hulls = [p for p in stage.Traverse() if p.HasAPI(UsdPhysics.CollisionAPI)]
    assert len(hulls) == meta["hull_count"]
    assert all(UsdPhysics.MeshCollisionAPI(p).GetApproximationAttr().Get() == "convexHull" for p in hulls)


def test_asset_params_round_trip_through_json():
    params = AssetParams(density=321.0)
    params = AssetParams.from_dict(json.loads(json.dumps(params.to_dict())))
    assert params == AssetParams(density=321.0)


def test_density_gives_the_mass_when_unknown(tmp_path):
    box = trimesh.creation.box((0.1, 0.05, 0.02))
    path = tmp_path / "brick.stl"
    box.export(path)
    meta, _ = build_assets(path, tmp_path / "out", object_id="brick", mass=None, provenance={}, params=AssetParams(density=800.0))
    assert meta["mass"] == pytest.approx(800.0 * 0.1 * 0.05 * 0.02, rel=1e-6)
    assert meta["mass_source"] == "density"
    np.testing.assert_allclose(np.array(meta["keypoints"]).max(0), [0.05, 0.025, 0.01], atol=1e-9)
