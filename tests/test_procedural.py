"""The procedural object source: seeded, valid solids of every kind, through the assets stage."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import trimesh

from gomp_data.datasets import open_source
from gomp_data.datasets.procedural import CUT_KEEP, KINDS, LARGE, UNION_GAIN, kind_of, make
from gomp_data.errors import ConfigError, SourceError
from gomp_data.pipelines.executors import LocalExecutor
from gomp_data.pipelines.runner import BuildConfig, build, resolve_stages
from gomp_data.pipelines.stages import default_params


PINNED = "e4ace48c551c4c5bd3b3e2adffd2011b9848b35417ba0bb2ebb3fd10a6456d19"
"""sha256 of proc9-00000, a cup, at manifold3d 3.5.4 with 64 segments a turn."""


def first_of_each_kind(seed: int) -> list[str]:
    found: dict[str, int] = {}
    for i in range(400):
        found.setdefault(kind_of(seed, i), i)
    assert set(found) == set(KINDS), "400 draws should show every kind"
    return [f"proc{seed}-{i:05d}" for i in sorted(found.values())]


def test_the_same_seed_gives_the_same_bytes_and_the_count_changes_no_object(tmp_path):
    small = open_source("procedural:5:3", cache_dir=tmp_path / "a")
    large = open_source("procedural:40:3", cache_dir=tmp_path / "b")
    assert [e.object_id for e in small.entries()] == [e.object_id for e in large.entries()][:5]
    for entry in small.entries():
        one, other = small.fetch(entry.object_id), large.fetch(entry.object_id)
        assert one.mesh_path.read_bytes() == other.mesh_path.read_bytes() and one.provenance == other.provenance
        assert entry.family == f"procedural-{one.provenance['kind']}"
    other_seed = open_source("procedural:5:4", cache_dir=tmp_path / "c")
    assert small.fetch("proc3-00000").mesh_path.read_bytes() != other_seed.fetch("proc4-00000").mesh_path.read_bytes()


def test_every_kind_gives_one_watertight_solid_on_the_table_at_graspable_sizes():
    sizes = []
    for i in range(160):
        kind, solid, params = make(0, i)
        mesh = solid.to_mesh()
        tri = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts))
        assert tri.is_watertight and tri.volume > 0 and len(tri.split(only_watertight=False)) == 1, (i, kind)
        lo, hi = tri.bounds
        assert abs(lo[2]) < 1e-9 and np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)
        sizes.append(np.sort(hi - lo))
    sizes = np.array(sizes)
    assert (sizes[:, 2] <= 2 * LARGE).all()  # nothing bigger than a union of two of the largest parts
    assert 0.2 < (sizes[:, 0] < 0.08).mean() < 1.0  # many a Panda's 8 cm fingers can span, not all


def test_an_objects_bytes_are_pinned(tmp_path):
    """A change of manifold3d, the segment count or a generator shows here, not as a silently
    different dataset."""
    spec = open_source("procedural:1:9", cache_dir=tmp_path).fetch("proc9-00000")
    assert spec.provenance["kind"] == "cup"
    assert hashlib.sha256(spec.mesh_path.read_bytes()).hexdigest() == PINNED


def test_the_first_two_thousand_objects_build_and_unions_and_cuts_are_what_they_say():
    checked = 0
    for i in range(2000):
        kind, solid, params = make(0, i)  # raises SourceError after TRIES failed draws
        if kind in ("union", "cut") and params["a_kind"] == "box":  # a box's volume is exact: x·y·z
            box = params["a_x"] * params["a_y"] * params["a_z"]
            low, high = (UNION_GAIN * box, np.inf) if kind == "union" else (CUT_KEEP[0] * box, CUT_KEEP[1] * box)
            assert low < solid.volume() < high, (i, kind, solid.volume(), box)
            checked += 1
    assert checked > 50


def test_bad_specs_and_ids_are_named(tmp_path):
    for spec in ("procedural:", "procedural:0", "procedural:x", "procedural:3:-1", "procedural:3:1:2", "procedural:1_000",
                 "procedural: 3", "procedural:100001"):
        with pytest.raises(ConfigError, match="procedural:N"):
            open_source(spec, cache_dir=tmp_path)
    source = open_source("procedural:3", cache_dir=tmp_path)
    for wrong in ("proc0-00003", "proc0-2", "proc1-00000", "proc0-0000٣"):
        with pytest.raises(SourceError, match="not one of procedural:3:0"):
            source.fetch(wrong)


def test_one_object_of_every_kind_passes_the_assets_stage(tmp_path):
    ids = first_of_each_kind(0)
    config = BuildConfig(out=tmp_path / "out", stages=resolve_stages(["assets"]), params=default_params("analytic"), seed=0)
    outcomes = build(open_source(f"procedural:{int(ids[-1][-5:]) + 1}", cache_dir=tmp_path), config, LocalExecutor(2), only=ids)
    failed = {o.object_id: o for o in outcomes if not o.ok}
    assert len(outcomes) == len(KINDS) and not failed, failed
