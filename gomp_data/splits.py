"""The split of a build's objects into training, validation and test, drawn once per build.

The build writes it beside the manifest (`OUT/split.json`) and every trainer reads it from there
(the sampler, the field network, the policies), so that all of them hold out the same objects;
each model records the split it used. Each object's side follows from a hash of (seed, id)
alone: the first `VALIDATION` of [0, 1) is validation, the next `TEST` test, the rest training.
So the same id and seed give the same side on any machine, whatever order a source lists the
objects in and whatever other objects the build has: a later build command that adds objects
to OUT adds them to the split and moves no object already in it. Only a tiny split is evened
out (a build of one object trains on it, of two or more holds one out for validation, of three
or more one for test).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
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
        return cls(int(d["seed"]), list(d["training"]), list(d["validation"]), list(d["test"]))


def _position(seed: int, object_id: str) -> float:
    """Where the object falls in [0, 1): the first 8 bytes of sha256("seed:id")."""
    return int.from_bytes(hashlib.sha256(f"{seed}:{object_id}".encode()).digest()[:8], "big") / 2**64


FILLED_FROM = {"training": 1, "validation": 2, "test": 3}
"""A side is never empty in a split of at least this many objects."""


def draw_split(object_ids: list[str], seed: int, previous: Split | None = None) -> Split:
    """Every id's side by its hash, those of `previous` (same seed) kept as they were; then a side
    left empty in a split large enough to fill it (`FILLED_FROM`) takes one object from the side
    that can best spare one."""
    sides: dict[str, str] = {}
    if previous is not None and previous.seed == seed:
        sides = {i: name for name in SIDES for i in previous.side(name)}
    for object_id in sorted(set(object_ids) - set(sides)):
        u = _position(seed, object_id)
        sides[object_id] = "validation" if u < VALIDATION else "test" if u < VALIDATION + TEST else "training"
    for name in SIDES:
        if len(sides) < FILLED_FROM[name] or name in sides.values():
            continue
        spare = {s: list(sides.values()).count(s) - (len(sides) >= FILLED_FROM[s]) for s in SIDES if s != name}
        donor = max(spare, key=lambda s: (spare[s], -SIDES.index(s)))
        moved = min((i for i, s in sides.items() if s == donor), key=lambda i: _position(seed, i))
        sides[moved] = name
    return Split(seed, *(sorted(i for i, s in sides.items() if s == name) for name in SIDES))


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


def update_split(build: str | Path, object_ids: list[str], seed: int) -> Split:
    """Add `object_ids` to the build's split (drawn afresh when it has none, or one of another
    seed) and write it; no object already in it changes side."""
    path = Path(build) / SPLIT_FILE
    previous = read_split(build) if path.is_file() else None
    split = draw_split(object_ids, seed, previous)
    atomic_write_json(path, split.to_dict())
    return split
