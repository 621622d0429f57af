"""The SE(3)-DiffusionFields grasp sampler (Urain et al., ICRA 2023): model, training,
annealed Langevin sampling, evaluation, and the `grasps` stage that uses it."""
