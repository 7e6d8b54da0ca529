"""reponet: a torch re-implementation of RePoNet (Fu & Wang, NeurIPS 2022).

Modules (import what you need; nothing is imported here, so ``import reponet`` does no work):

- :mod:`reponet.config`: the ``paper`` and ``tiny`` presets, :class:`~reponet.config.LossWeights`.
- :mod:`reponet.backbone`, :mod:`reponet.psp`: ResNet-18-style encoder and PSPNet (RGB features).
- :mod:`reponet.gcn3d`: 3D-GCN with RGB fusion (point features).
- :mod:`reponet.pointnet`: PointNet over the category prior.
- :mod:`reponet.pose_net`: implicit NOCS function and pose heads; :mod:`reponet.shape_net`:
  implicit deformation.
- :mod:`reponet.model`: :class:`~reponet.model.RePoNet`, both networks assembled.
- :mod:`reponet.render`: differentiable soft silhouette renderer.
- :mod:`reponet.losses`: the objectives, the semi-supervised loss.
- :mod:`reponet.prior`: category priors in the NOCS-normalised frame; :mod:`reponet.toydata`:
  exact toy crops for tests.

See ``docs/reponet.md`` for the map from the paper to the code.
"""
