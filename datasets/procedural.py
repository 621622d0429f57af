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
from collections.abc import Callable
from pathlib import Path

import numpy as np
from manifold3d import CrossSection, Error, Manifold

from gomp_data.errors import ConfigError, SourceError
from gomp_data.files import atomic_write_bytes, default_cache_dir

from . import primitives as p
from .base import ObjectEntry, ObjectSpec, Progress

Draw = Callable[[np.random.Generator], tuple[Manifold, dict[str, float]]]
SMALL, LARGE = 0.015, 0.25
"""The range of a solid's main dimensions (m): from a marker's width to a shoebox's length."""
TRIES = 8
"""Draws of one object's parameters before its generator is given up as broken."""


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
    d = {"radius": _size(rng, SMALL, 0.1), "top": float(rng.uniform(0.0, 0.8)), "height": _size(rng, 0.03, LARGE)}
    return Manifold.cylinder(d["height"], d["radius"], d["radius"] * d["top"], p.SEGMENTS), d


def torus(rng):
    d = {"ring": _size(rng, 0.02, 0.1), "tube": float(rng.uniform(0.15, 0.6))}
    r = d["ring"] * d["tube"]
    ring = CrossSection.circle(r, p.SEGMENTS // 2).translate((d["ring"], 0.0))
    return Manifold.revolve(ring, p.SEGMENTS), d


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


def union(rng):
    (a, da), (b, db) = (BASIC[k](rng) for k in rng.choice(sorted(BASIC), 2))
    lo, hi = np.asarray(a.bounding_box()).reshape(2, 3)
    offset = rng.uniform(lo, hi)  # b's origin inside a's box: the two overlap
    turn = rng.choice([0.0, 90.0], 3)
    d = {**{f"a_{k}": v for k, v in da.items()}, **{f"b_{k}": v for k, v in db.items()},
         **{f"offset_{c}": float(v) for c, v in zip("xyz", offset)}, **{f"turn_{c}": float(v) for c, v in zip("xyz", turn)}}
    return a + b.rotate(tuple(turn)).translate(tuple(offset)), d


def cut(rng):
    (a, da), (b, db) = BASIC[rng.choice(["box", "cylinder"])](rng), BASIC[rng.choice(sorted(BASIC))](rng)
    lo, hi = np.asarray(a.bounding_box()).reshape(2, 3)
    offset = rng.uniform(lo, hi)
    d = {**{f"a_{k}": v for k, v in da.items()}, **{f"b_{k}": v * 0.6 for k, v in db.items()},
         **{f"offset_{c}": float(v) for c, v in zip("xyz", offset)}}
    return a - b.scale((0.6, 0.6, 0.6)).translate(tuple(offset)), d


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


def make(seed: int, index: int) -> tuple[str, Manifold, dict[str, float]]:
    """Object `index` of `seed`: its kind, solid (standing, centred) and parameters. A draw whose
    solid is invalid, empty or in pieces is drawn again from the same generator."""
    rng, kind = _generator(seed, index)
    for _ in range(TRIES):
        solid, params = KINDS[kind](rng)
        if solid.status() == Error.NoError and not solid.is_empty() and solid.volume() > 0 and len(solid.decompose()) == 1:
            return kind, _stand(solid), params
    raise SourceError(f"{object_id(seed, index)}: {kind} gave no valid single solid in {TRIES} draws")


def object_id(seed: int, index: int) -> str:
    return f"proc{seed}-{index:05d}"


def parse(spec: str) -> tuple[int, int]:
    """"procedural:N[:SEED]" → (N, SEED); SEED defaults to 0."""
    parts = spec.split(":")
    try:
        count, seed = int(parts[1]), int(parts[2]) if len(parts) == 3 else 0
    except (IndexError, ValueError):
        count, seed = -1, -1
    if len(parts) > 3 or count < 1 or seed < 0:
        raise ConfigError(f"object source {spec!r}: write procedural:N or procedural:N:SEED (N ≥ 1, SEED ≥ 0)")
    return count, seed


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
        if not (path.is_file() and path.read_bytes() == data):
            atomic_write_bytes(path, data)
        provenance = {"source": "procedural", "seed": self.seed, "index": index, "kind": kind, "params": params}
        return ObjectSpec(object_id_, path, None, provenance)

    def _index(self, object_id_: str) -> int:
        prefix = f"proc{self.seed}-"
        tail = object_id_[len(prefix):]
        if not (object_id_.startswith(prefix) and tail.isdigit() and int(tail) < self.count):
            raise SourceError(f"{object_id_}: not one of procedural:{self.count}:{self.seed} "
                              f"({object_id(self.seed, 0)} … {object_id(self.seed, self.count - 1)})")
        return int(tail)
