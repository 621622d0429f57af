"""Procedural training shapes (`--objects procedural:N[:SEED]`): N seeded solids built with manifold3d.

The primitives source holds one object of each household shape; a grasp sampler that must
generalise needs thousands of shapes, at proportions and sizes from what a Panda can hold
(its fingers open to 8 cm) to beyond it. Each object is drawn from its own generator,
`numpy.random.default_rng((seed, index))`, so object i is the same whatever N is and the same on
any machine; its kind and parameters are its provenance. Kinds: boxes, cylinders, capsules,
cones, tori, cups, mugs, bowls, bottles, plates, tubes, bins, wedges, L-shapes, unions of two
solids and solids with a notch or hole cut out. An object's family (the split's unit) is its kind,
so a split of one build holds whole kinds out; a second seed gives unseen instances of every kind.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
from manifold3d import CrossSection, Manifold

from gomp_data.errors import ConfigError, SourceError
from gomp_data.files import default_cache_dir

from . import primitives as p
from .base import ObjectEntry, ObjectSpec, Progress

Draw = Callable[[np.random.Generator], tuple[Manifold | None, dict[str, float | str]]]
"""A kind's generator: its solid from the object's random generator, with the parameters that
describe it; None for a draw that does not make the kind (it is drawn again)."""
MAX_COUNT = 100_000
"""Ids carry five digits, so that they sort in index order."""
SMALL, LARGE = 0.015, 0.25
"""The range of a solid's main dimensions (m): from a marker's width to a shoebox's length."""
TRIES = 32
"""Draws of one object's parameters before its generator is given up as broken (every one of
the first 2,000 objects of seed 0 needs fewer, `tests/test_procedural.py`)."""
UNION_GAIN, CUT_KEEP = 1.05, (0.2, 0.95)
"""A union must add 5% to its first solid's volume, a cut keep 20–95% of it: otherwise the
result is one of the parts, not the kind."""


def _size(rng: np.random.Generator, low: float = SMALL, high: float = LARGE) -> float:
    """Log-uniform, so that small and large objects are equally common."""
    return float(np.exp(rng.uniform(math.log(low), math.log(high))))


def _stand(solid: Manifold) -> Manifold:
    """The solid moved onto z = 0, centred in x and y (the sources' convention)."""
    lo, hi = np.asarray(solid.bounding_box()).reshape(2, 3)
    return solid.translate((-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]))


def _cylinder(radius: float, height: float) -> Manifold:
    return Manifold.cylinder(height, radius, circular_segments=p.SEGMENTS)


def box(rng):
    d = {"x": _size(rng), "y": _size(rng), "z": _size(rng)}
    return p.box_solid(**d), d


def cylinder(rng):
    d = {"radius": _size(rng, SMALL / 2, LARGE / 3), "height": _size(rng)}
    return _cylinder(**d), d


def capsule(rng):
    d = {"radius": _size(rng, SMALL / 2, 0.05), "length": _size(rng, 0.01, 0.2)}
    r, n = d["radius"], p.SEGMENTS
    solid = _cylinder(r, d["length"]) + Manifold.sphere(r, n) + Manifold.sphere(r, n).translate((0, 0, d["length"]))
    return solid, d


def cone(rng):
    radius = _size(rng, SMALL, 0.1)
    d = {"radius": radius, "top_radius": float(rng.uniform(0.0, 0.8) * radius), "height": _size(rng, 0.03, LARGE)}
    return Manifold.cylinder(d["height"], d["radius"], d["top_radius"], p.SEGMENTS), d


def torus(rng):
    ring = _size(rng, 0.02, 0.1)
    d = {"ring_radius": ring, "tube_radius": float(rng.uniform(0.15, 0.6) * ring)}
    section = CrossSection.circle(d["tube_radius"], p.SEGMENTS // 2).translate((ring, 0.0))
    return Manifold.revolve(section, p.SEGMENTS), d


def cup(rng):
    radius = _size(rng, 0.02, 0.08)
    d = {"radius": radius, "height": _size(rng, 0.04, 0.2), "wall": float(rng.uniform(0.002, 0.2 * radius)),
         "bottom": float(rng.uniform(0.003, 0.01))}
    return p.cup(**d), d


def mug(rng):
    radius, height = _size(rng, 0.025, 0.07), _size(rng, 0.05, 0.16)
    wall = float(rng.uniform(0.003, 0.15 * radius))
    d = {"radius": radius, "height": height, "wall": wall, "bottom": float(rng.uniform(0.004, 0.01)),
         "handle_radius": float(rng.uniform(0.2, 0.4) * height), "handle_thickness": float(rng.uniform(0.006, 0.015))}
    return p.mug(**d), d


def bowl(rng):
    radius = _size(rng, 0.04, 0.15)
    d = {"radius": radius, "height": float(rng.uniform(0.3, 0.8) * radius), "wall": float(rng.uniform(0.003, 0.01)),
         "foot_radius": float(rng.uniform(0.3, 0.6) * radius)}
    return p.bowl(**d), d


def bottle(rng):
    radius = _size(rng, 0.02, 0.06)
    d = {"radius": radius, "body": _size(rng, 0.05, 0.25), "shoulder": float(rng.uniform(0.3, 1.2) * radius),
         "neck_radius": float(rng.uniform(0.25, 0.6) * radius), "neck": _size(rng, 0.01, 0.06)}
    return p.bottle(**d), d


def plate(rng):
    radius = _size(rng, 0.05, 0.15)
    d = {"radius": radius, "height": float(rng.uniform(0.012, 0.04)), "base": float(rng.uniform(0.003, 0.008)),
         "well_radius": float(rng.uniform(0.5, 0.8) * radius), "rim": float(rng.uniform(0.003, 0.006))}
    return p.plate(**d), d


def tube(rng):
    radius = _size(rng, 0.01, 0.06)
    d = {"radius": radius, "length": _size(rng, 0.05, LARGE), "wall": float(rng.uniform(0.0015, 0.25 * radius))}
    return p.tube(**d), d


def bin_(rng):
    d = {"x": _size(rng, 0.05, LARGE), "y": _size(rng, 0.05, LARGE), "z": _size(rng, 0.04, LARGE), "wall": float(rng.uniform(0.003, 0.01))}
    return p.dust_bin(**d), d


def wedge(rng):
    height = _size(rng, 0.02, 0.1)
    d = {"length": _size(rng, 0.05, 0.2), "width": _size(rng, 0.02, 0.12), "height": height, "tip": float(rng.uniform(0.05, 0.5) * height)}
    return p.wedge(**d), d


def l_shape(rng):
    thickness = _size(rng, 0.004, 0.03)
    d = {"width": _size(rng, 0.03, 0.2), "depth": _size(rng, 0.05, 0.2), "height": _size(rng, 0.05, 0.2), "thickness": thickness}
    return p.bookend(**d), d


BASIC: dict[str, Draw] = {"box": box, "cylinder": cylinder, "capsule": capsule}
"""The solids the unions and cuts are made of."""


def _two(rng, first: list[str]) -> tuple[Manifold, Manifold, dict, np.ndarray]:
    """Two basic solids (the first of a kind in `first`), their parameters and a point of the
    first one's bounding box to put the second at."""
    kind_a, kind_b = str(rng.choice(first)), str(rng.choice(sorted(BASIC)))
    (a, da), (b, db) = BASIC[kind_a](rng), BASIC[kind_b](rng)
    lo, hi = np.asarray(a.bounding_box()).reshape(2, 3)
    offset = rng.uniform(lo, hi)
    d = {"a_kind": kind_a, **{f"a_{k}": v for k, v in da.items()}, "b_kind": kind_b, **{f"b_{k}": v for k, v in db.items()},
         **{f"offset_{c}": float(v) for c, v in zip("xyz", offset)}}
    return a, b, d, offset


def union(rng):
    """Two basic solids joined, the second turned by quarter turns: T, L and cross shapes."""
    a, b, d, offset = _two(rng, sorted(BASIC))
    turn = rng.choice([0.0, 90.0], 3)
    d |= {f"turn_{c}": float(v) for c, v in zip("xyz", turn)}
    solid = a + b.rotate(tuple(turn)).translate(tuple(offset))
    return (solid if solid.volume() > UNION_GAIN * a.volume() else None), d


def cut(rng):
    """A box or cylinder with a basic solid taken out of it: notches, holes, steps."""
    a, b, d, offset = _two(rng, ["box", "cylinder"])
    solid = a - b.translate(tuple(offset))
    return (solid if CUT_KEEP[0] * a.volume() < solid.volume() < CUT_KEEP[1] * a.volume() else None), d


KINDS: dict[str, Draw] = {"box": box, "cylinder": cylinder, "capsule": capsule, "cone": cone, "torus": torus, "cup": cup,
                          "mug": mug, "bowl": bowl, "bottle": bottle, "plate": plate, "tube": tube, "bin": bin_,
                          "wedge": wedge, "l_shape": l_shape, "union": union, "cut": cut}


def _generator(seed: int, index: int) -> tuple[np.random.Generator, str]:
    """The object's own generator and its kind, the generator's first draw."""
    rng = np.random.default_rng((seed, index))
    return rng, sorted(KINDS)[int(rng.integers(len(KINDS)))]


def kind_of(seed: int, index: int) -> str:
    """The object's kind without building it (the catalogue lists families)."""
    return _generator(seed, index)[1]


def make(seed: int, index: int) -> tuple[str, Manifold, dict[str, float | str]]:
    """Object `index` of `seed`: its kind, solid (standing, centred) and parameters. A draw whose
    solid is invalid, empty or in pieces is drawn again from the same generator."""
    rng, kind = _generator(seed, index)
    for _ in range(TRIES):
        solid, params = KINDS[kind](rng)
        if solid is not None and p.valid(solid) and len(solid.decompose()) == 1:
            return kind, _stand(solid), params
    raise SourceError(f"{object_id(seed, index)}: {kind} gave no valid single solid in {TRIES} draws")


def object_id(seed: int, index: int) -> str:
    return f"proc{seed}-{index:05d}"


def parse(spec: str) -> tuple[int, int]:
    """"procedural:N[:SEED]" → (N, SEED); SEED defaults to 0."""
    match = re.fullmatch(r"procedural:([0-9]+)(?::([0-9]+))?", spec)
    if not match or not 1 <= int(match[1]) <= MAX_COUNT:
        raise ConfigError(f"object source {spec!r}: write procedural:N or procedural:N:SEED (1 ≤ N ≤ {MAX_COUNT:,}, SEED ≥ 0)")
    return int(match[1]), int(match[2] or 0)


class ProceduralSource:
    """N seeded procedural solids written as OBJ files under `<cache_dir>/procedural/`."""

    name = "procedural"

    def __init__(self, count: int, seed: int = 0, cache_dir: str | os.PathLike | None = None) -> None:
        self.count, self.seed = count, seed
        self.root = Path(cache_dir if cache_dir is not None else default_cache_dir()) / "procedural"

    def entries(self) -> list[ObjectEntry]:
        return [ObjectEntry(object_id(self.seed, i), True, None, family=f"procedural-{kind_of(self.seed, i)}")
                for i in range(self.count)]

    def fetch(self, object_id_: str, progress: Progress | None = None) -> ObjectSpec:
        index = self._index(object_id_)
        kind, solid, params = make(self.seed, index)
        data = p.obj_bytes(solid)
        path = self.root / f"{object_id_}.obj"
        p.write_obj(path, data)
        provenance = {"source": "procedural", "seed": self.seed, "index": index, "kind": kind, "params": params}
        return ObjectSpec(object_id_, path, None, provenance)

    def _index(self, object_id_: str) -> int:
        match = re.fullmatch(rf"proc{self.seed}-([0-9]{{5}})", object_id_)
        if not (match and int(match[1]) < self.count):
            raise SourceError(f"{object_id_}: not one of procedural:{self.count}:{self.seed} "
                              f"({object_id(self.seed, 0)} … {object_id(self.seed, self.count - 1)})")
        return int(match[1])
