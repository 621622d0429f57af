"""Seeds: every random choice takes one derived from (build seed, object id, purpose) (DESIGN.md)."""

from __future__ import annotations

import hashlib


def derive_seed(build_seed: int, object_id: str, purpose: str) -> int:
    """Seed for one (object, stage or purpose): independent of worker count and execution order."""
    digest = hashlib.sha256(f"{build_seed}:{object_id}:{purpose}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & 0x7FFFFFFF
