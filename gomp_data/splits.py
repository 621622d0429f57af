"""The split of a build's objects into training, validation and test, drawn once per build.

The build writes it beside the manifest (`OUT/split.json`) and every trainer reads it from there
(the sampler, the field network, the policies), so that all of them hold out the same objects;
each model records the split it used. Objects are ordered by a hash of (seed, id), the first
`validation` share held out for validation, the next `test` share for test: the same ids and seed
give the same split on any machine, whatever order the source lists them in.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from gomp_data.errors import ConfigError

SPLIT_FILE = "split.json"
SIDES = ("training", "validation", "test")
VALIDATION, TEST = 0.15, 0.15
"""Default shares of the objects held out for validation and for test."""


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


def read_split(build: str | Path) -> Split:
    """The split a local build folder recorded; ConfigError when it has none."""
    path = Path(build) / SPLIT_FILE
    try:
        return Split.from_dict(json.loads(path.read_text()))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{build}: no readable {SPLIT_FILE} ({e}); run its gomp-data build command again "
                          "(with nothing to rebuild it only writes the split)") from e


def draw_split(object_ids: list[str], seed: int, validation: float = VALIDATION, test: float = TEST) -> Split:
    """Seeded and hash-ordered. With two or more objects at least one is held out for validation,
    with three or more at least one for test; a single object trains."""
    order = sorted(set(object_ids), key=lambda i: hashlib.sha256(f"{seed}:{i}".encode()).hexdigest())
    n = len(order)
    held_validation = max(1, round(validation * n)) if n >= 2 else 0
    held_test = max(1, round(test * n)) if n >= 3 else 0
    return Split(seed, sorted(order[held_validation + held_test:]), sorted(order[:held_validation]),
                 sorted(order[held_validation:held_validation + held_test]))
