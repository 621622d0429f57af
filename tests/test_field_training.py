"""The field network trains on a small build: its losses fall and the checkpoint reloads."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from gomp.field_net import FieldNet, canonical_grasps, loss
from gomp.train_field import TrainConfig, load, samples, split, train
from gomp_data import shards


@pytest.fixture(scope="module")
def sets(primitives_build):
    return shards.open(str(primitives_build(["cracker_box", "small_cube", "soda_can"], seed=2)))


def test_split_is_by_object_and_seeded():
    ids = [f"o{i}" for i in range(10)]
    training, validation = split(ids, 0.2, seed=4)
    assert len(validation) == 2 and not set(training) & set(validation) and sorted(training + validation) == ids
    assert split(ids, 0.2, seed=4) == (training, validation) and split(ids, 0.2, seed=5) != (training, validation)


def test_canonical_grasp_is_the_same_grasp_turned_half_about_its_approach():
    T = np.tile(np.eye(4), (4, 1, 1))
    c, s = np.cos(0.5), np.sin(0.5)
    T[2:, :2, :2] = [[c, -s], [s, c]]  # a grasp turned 0.5 rad about the vertical
    T[[1, 3], :3, :2] *= -1  # each also turned by π about its approach axis
    canon = canonical_grasps(T)
    np.testing.assert_array_equal(canon[0], canon[1])
    np.testing.assert_array_equal(canon[2], canon[3])
    assert canon[2, 1, 0] > 0 and canon[0, 0, 0] > 0


def test_training_lowers_both_losses_and_the_checkpoint_reloads(sets, tmp_path):
    out = tmp_path / "field.pt"
    config = TrainConfig(states=24, epochs=12, batch_size=16, validation_fraction=0.34, seed=0)
    history = train(sets, out, config)
    assert history["train"][-1] < 0.7 * history["train"][0]
    assert min(history["validation"]) < history["validation"][0]
    assert out.is_file() and out.with_suffix(".png").stat().st_size > 5000
    net, meta = load(out)
    assert meta["validation_objects"] and not set(meta["validation_objects"]) & set(meta["training_objects"])
    assert meta["shards"] == {s["path"]: s["sha256"] for s in sets.shards}
    clouds, target = samples(sets, meta["training_objects"], 24, seed=0)
    with torch.no_grad():
        trained, _ = loss(net(clouds), target)
        untrained, _ = loss(FieldNet().eval()(clouds), target)
    assert float(trained) < 0.7 * float(untrained)


def test_cli_refuses_an_unknown_task(tmp_path):
    exe = Path(sys.executable).with_name("gomp")
    result = subprocess.run([str(exe), "train", "--graspsets", str(tmp_path), "--task", "teacher", "--out",
                             str(tmp_path / "x.pt")], capture_output=True, text=True)
    assert result.returncode == 2 and "only 'field'" in result.stderr
