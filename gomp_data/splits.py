"""The split of a build's objects into training, validation and test, drawn once per build.

The build writes it beside the manifest (`OUT/split.json`) and every trainer reads it from there
(the sampler, the field network, the policies), so that all of them hold out the same objects;
each model records the split it used. Objects go to a side by family, not one by one: YCB has
many variants of one shape (ten cups, thirteen duplos), and a cup held out beside nine trained
on is not an unseen shape. A source names each object's family (`ObjectEntry.family`; an
object without one is its own). Each family's side follows from a hash of (seed, family) alone:
the first `VALIDATION` of [0, 1) is validation, the next `TEST` test, the rest training. So the
same family and seed give the same side on any machine, whatever order a source lists the
objects in and whatever other objects the build has: a later build command that adds objects
to OUT adds them to the split (beside their family when it is there already) and moves no
object already in it. Only a tiny split is evened out, a whole family at a time (a build of one
family trains on it, of two or more holds one out for validation, of three or more one for test).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gomp_data.errors import ConfigError
from gomp_data.files import atomic_write_json

SPLIT_FILE = "split.json"
SIDES = ("training", "validation", "test")
VALIDATION, TEST = 0.15, 0.15
"""The shares of [0, 1) whose objects are held out for validation and for test."""


@dataclass(frozen=True)
class Split:
    seed: int
    training: list[str]
    validation: list[str]
    test: list[str]
    families: dict[str, str] = field(default_factory=dict)
    """Each object's family where it has one (the others are their own)."""

    def side(self, name: str) -> list[str]:
        """The ids of one side, or of all of them ("all"), sorted."""
        if name == "all":
            return sorted(self.training + self.validation + self.test)
        if name not in SIDES:
            raise ConfigError(f"split {name!r}: expected one of {', '.join(SIDES)} or all")
        return list(getattr(self, name))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Split":
        return cls(int(d["seed"]), list(d["training"]), list(d["validation"]), list(d["test"]), dict(d.get("families", {})))


def _position(seed: int, family: str) -> float:
    """Where the family (an object's id when it has none) falls in [0, 1): the first 8 bytes of
    sha256("seed:family")."""
    return int.from_bytes(hashlib.sha256(f"{seed}:{family}".encode()).digest()[:8], "big") / 2**64


FILLED_FROM = {"training": 1, "validation": 2, "test": 3}
"""A side is never empty in a split of at least this many families."""


def draw_split(object_ids: list[str], seed: int, previous: Split | None = None, families: dict[str, str] | None = None) -> Split:
    """Every family's side by its hash, the objects of `previous` (same seed) kept where they
    were and a new object put beside its family when the family is there; then a side left
    empty in a split of enough families (`FILLED_FROM`) takes one family from the side that
    can best spare one."""
    families = dict(previous.families if previous is not None else {}) | dict(families or {})
    family = {i: families.get(i, i) for i in object_ids}
    sides: dict[str, str] = {}
    if previous is not None and previous.seed == seed:
        sides = {i: name for name in SIDES for i in previous.side(name)}
        family |= {i: families.get(i, i) for i in sides}
    placed = {family[i]: s for i, s in sides.items()}
    for object_id in sorted(set(object_ids) - set(sides)):
        u = _position(seed, family[object_id])
        sides[object_id] = placed.setdefault(family[object_id], "validation" if u < VALIDATION else "test"
                                             if u < VALIDATION + TEST else "training")
    for name in SIDES:
        on = {s: {family[i] for i, side in sides.items() if side == s} for s in SIDES}
        if len(set(family.values())) < FILLED_FROM[name] or on[name]:
            continue
        spare = {s: len(on[s]) - (len(set(family.values())) >= FILLED_FROM[s]) for s in SIDES if s != name}
        donor = max(spare, key=lambda s: (spare[s], -SIDES.index(s)))
        moved = min(on[donor], key=lambda f: _position(seed, f))
        sides |= {i: name for i in sides if family[i] == moved}
    return Split(seed, *(sorted(i for i, s in sides.items() if s == name) for name in SIDES),
                 {i: f for i, f in family.items() if f != i and i in sides})


def parse_split(data: bytes, where: str) -> Split:
    """A split file's contents; ConfigError naming `where` when it is not one."""
    try:
        return Split.from_dict(json.loads(data))
    except (ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{where}/{SPLIT_FILE} is not a split ({e})") from e


def read_split(build: str | Path) -> Split:
    """The split a local build folder recorded; ConfigError when it has none."""
    path = Path(build) / SPLIT_FILE
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"{build} has no {SPLIT_FILE}: it was built before builds recorded their split; run its "
                          "gomp-data build command with this version") from e
    return parse_split(data, str(build))


def update_split(build: str | Path, object_ids: list[str], seed: int, families: dict[str, str] | None = None) -> Split:
    """Add `object_ids` (of `families`) to the build's split (drawn afresh when it has none, or
    one of another seed) and write it; no object already in it changes side."""
    path = Path(build) / SPLIT_FILE
    previous = read_split(build) if path.is_file() else None
    split = draw_split(object_ids, seed, previous, families)
    atomic_write_json(path, split.to_dict())
    return split
