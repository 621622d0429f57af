"""The teacher's actor (`gomp.modules.point_model`): how it starts and what its encoder reads."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from gomp.modules.point_model import POINTS, PointCloudModel
from gomp.runners.teacher import TeacherConfig, runner_config

STATE = 40


def actor(seed: int) -> tuple[PointCloudModel, TensorDict]:
    torch.manual_seed(seed)
    obs = TensorDict({"policy": torch.randn(64, STATE), "cloud": 0.5 + 0.1 * torch.randn(64, 512, 3)}, batch_size=[64])
    cfg = {k: v for k, v in runner_config(TeacherConfig())["actor"].items() if k != "class_name"}
    return PointCloudModel(obs, {"actor": ["policy", "cloud"]}, "actor", 6, **cfg), obs


def test_a_fresh_actor_commands_almost_nothing_in_every_state():
    for seed in range(3):  # PyTorch's default init gave a fixed mean of ~0.1 with seed 0
        model, obs = actor(seed)
        mean = model(obs)
        assert mean.abs().max() < 0.01
        assert torch.allclose(model.distribution.std_param, torch.full((6,), TeacherConfig().init_std))
        mean.sum().backward()  # the gradient still reaches the encoder
        assert model.encoders["cloud"].mlp[0].weight.grad.abs().sum() > 0


def test_the_encoder_reads_the_first_points_and_not_where_the_cloud_is():
    model, obs = actor(0)
    encoder = model.encoders["cloud"]
    cloud = obs["cloud"]
    moved = cloud + torch.tensor([0.3, -0.2, 0.1])
    assert torch.allclose(encoder(cloud[:, :POINTS]), encoder(moved[:, :POINTS]), atol=1e-5)
    tail_changed = cloud.clone()
    tail_changed[:, POINTS:] = 0.0
    changed_obs = obs.clone()
    changed_obs["cloud"] = tail_changed
    assert torch.equal(model(obs), model(changed_obs))
