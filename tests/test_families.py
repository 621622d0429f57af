"""Splits by shape family: the YCB family table covers the catalogue with a reason for each
family, and no family straddles a split, however the objects arrive."""

from __future__ import annotations

from collections import defaultdict

import pytest

from gomp_data.datasets.ycb import load_catalogue, load_families
from gomp_data.splits import SIDES, draw_split


def ycb_families() -> dict[str, str]:
    return {e.object_id: e.family for e in load_catalogue()}


def sides_of_families(split) -> dict[str, set[str]]:
    sides = defaultdict(set)
    for side in SIDES:
        for object_id in split.side(side):
            sides[split.families.get(object_id, object_id)].add(side)
    return sides


def test_the_family_table_covers_every_catalogue_id_with_a_reason():
    families, reasons = ycb_families(), load_families()
    assert len(families) == 103 and set(families.values()) == set(reasons)
    assert all(len(reason) > 20 for reason in reasons.values())
    same = [[f"065-{c}_cups" for c in "abcdefghij"] + ["025_mug"], [f"073-{c}_lego_duplo" for c in "abcdefghijklm"],
            ["070-a_colored_wood_blocks", "070-b_colored_wood_blocks"], ["002_master_chef_can", "005_tomato_soup_can"],
            ["003_cracker_box", "004_sugar_box", "008_pudding_box"], [f"063-{c}_marbles" for c in "abcdef"]]
    for group in same:
        assert len({families[i] for i in group}) == 1, group


@pytest.mark.parametrize("seed", range(8))
def test_no_family_straddles_the_split(seed):
    families = ycb_families()
    ids = sorted(families)
    split = draw_split(ids, seed, families=families)
    assert split.side("all") == ids and split.families == families
    assert all(len(sides) == 1 for sides in sides_of_families(split).values())
    assert all(split.side(side) for side in SIDES)
    held_out = {families[i] for i in split.validation + split.test}
    assert 2 <= len(held_out) <= 12  # whole families, about 30% of the 20


def test_objects_added_later_join_their_familys_side():
    families = ycb_families()
    ids = sorted(families)
    first = draw_split(ids[::3], 1, families=families)
    later = draw_split(ids, 1, previous=first, families=families)
    assert all(set(first.side(s)) <= set(later.side(s)) for s in SIDES)
    assert all(len(sides) == 1 for sides in sides_of_families(later).values())
    assert later.families == families and first.families.items() <= later.families.items()


def test_a_tiny_split_is_evened_out_a_family_at_a_time():
    families = {"a1": "a", "a2": "a", "a3": "a", "b1": "b", "b2": "b"}
    for seed in range(20):
        split = draw_split(sorted(families), seed, families=families)
        assert all(len(sides) == 1 for sides in sides_of_families(split).values())
        assert split.training and split.validation and not split.test  # two families: one trains, one validates
