"""RePoNet: the Pose Network and the Shape Network, bridged by the differentiable renderer.

Paper: Sec. 3 (overview, Fig. 2) and Sec. 3.1. Data flow of :meth:`RePoNet.forward`:

1. ``f_x = PSPNet(rgb)`` gathered at the points' pixels (:mod:`reponet.psp`);
2. ``f_rgbd = GCN3D(points, f_x)`` (:mod:`reponet.gcn3d`), 1792 channels in the paper preset;
3. ``f_cate = PointNet(prior)`` (:mod:`reponet.pointnet`), 1024 channels;
4. Pose Network (:mod:`reponet.pose_net`): NOCS ``Phi_nocs([f_rgbd, max f_cate, xyz])`` and the
   pose heads over ``[f_rgbd, E(sg(nocs))]`` -> ``R, T, S`` (``R`` from a 6D output by
   Gram-Schmidt, or a quaternion: ``config.rotation_repr``), with ``sg`` a stop-gradient and ``E``
   a per-point MLP 3 -> 64 -> 64 -> 128, as the authors' release (``config.nocs_detach``,
   ``config.nocs_embed``; part 1's ``[f_rgbd, nocs]`` is ``nocs_detach=False, nocs_embed=()``);
5. Shape Network (:mod:`reponet.shape_net`): ``M_deform = M + Phi_deform([f_cate, max f_rgbd, M])``;
6. camera-frame vertices ``S R M_deform + T``, rendered by :meth:`RePoNet.render` with
   :func:`reponet.render.soft_silhouette` into the crop.

The Pose Network consists of the PSPNet, the 3D-GCN, the NOCS MLP and the pose heads; the Shape
Network of the prior PointNet and the deformation MLP (the paper puts ``f_cate`` "on the Shape
Network branch"). :meth:`RePoNet.networks` returns both groups.

Point coordinates: the 3D-GCN sees the points centred on their mean (it is translation and scale
invariant anyway); the implicit NOCS MLP sees them centred and divided by ``s_ref``
(:func:`reponet.pose_net.reference_scale`), i.e. in units comparable to NOCS.
"""
from __future__ import annotations

import torch
from torch import nn

from reponet.config import RePoNetConfig, get_config
from reponet.gcn3d import GCN3D
from reponet.pointnet import PointNetEncoder, max_pool
from reponet.pose_net import ImplicitNOCS, PoseHeads, assemble_pose, reference_depth, reference_scale
from reponet.psp import PSPNet, gather_pixels
from reponet.render import crop_intrinsics, soft_silhouette
from reponet.shape_net import ImplicitDeformation

__all__ = ["RePoNet", "OUTPUT_KEYS", "count_parameters"]

#: Keys of the dict returned by :meth:`RePoNet.forward` (B = batch, N = points, M = prior vertices).
OUTPUT_KEYS = {
    "nocs": "(B, N, 3) predicted NOCS coordinates of the input points (Eq. 1)",
    "quat": "(B, 4) unit quaternion (w, x, y, z), object to camera (the quaternion of R)",
    "R": "(B, 3, 3) rotation, object to camera",
    "center_offset": "(B, 2) box-normalised offset of the projected centre from the box centre",
    "center": "(B, 2) projected object centre (o_x, o_y), pixels of the original image",
    "depth_offset": "(B,) raw depth head output d_z (t_z = z_ref + s_ref d_z)",
    "t_z": "(B,) object centre depth, metres",
    "T": "(B, 3) translation T = t_z K^-1 [o_x, o_y, 1] (Eq. 3), metres",
    "log_scale": "(B,) raw scale head output d_s (S = s_ref exp(d_s))",
    "scale": "(B,) NOCS scale S (tight box diagonal), metres",
    "z_ref": "(B,) mean depth of the observed points",
    "s_ref": "(B,) spread of the observed points (reference scale)",
    "deltas": "(B, M, 3) per-vertex deformation M_delta (Eq. 2), prior frame",
    "shape": "(B, M, 3) deformed prior M + M_delta, NOCS-normalised object frame",
    "verts_cam": "(B, M, 3) S R shape + T, camera frame, metres (what gets rendered)",
}


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


class RePoNet(nn.Module):
    """The RePoNet model (category-specific: one model per category).

    Args:
        config: a preset name (``"paper"``, ``"tiny"``) or a :class:`RePoNetConfig`.
        **overrides: config fields to override (e.g. ``nocs_to_pose=False``, ``implicit=False``).
    """

    def __init__(self, config: RePoNetConfig | str = "tiny", **overrides):
        super().__init__()
        cfg = get_config(config, **overrides)
        self.config = cfg
        # Pose Network
        self.psp = PSPNet(cfg.rgb_channels, cfg.backbone_widths, cfg.backbone_blocks, cfg.output_stride,
                          cfg.psp_bins, cfg.psp_channels, cfg.psp_up_channels, cfg.psp_dropout)
        self.gcn = GCN3D(cfg.rgb_channels, cfg.gcn_channels, cfg.gcn_support, cfg.gcn_neighbors,
                         cfg.gcn_pool_rate, cfg.gcn_pool_after)
        self.nocs_head = ImplicitNOCS(cfg.rgbd_channels, cfg.prior_feature_channels, cfg.nocs_mlp, cfg.implicit)
        self.nocs_embed = None
        if cfg.nocs_to_pose and cfg.nocs_embed:
            layers, c = [], 3
            for h in cfg.nocs_embed:
                layers += [nn.Conv1d(c, int(h), 1), nn.ReLU(inplace=True)]
                c = int(h)
            self.nocs_embed = nn.Sequential(*layers)
        self.pose_heads = PoseHeads(cfg.rgbd_channels + cfg.nocs_pose_channels, cfg.pose_mlp, cfg.rotation_repr)
        # Shape Network
        self.prior_encoder = PointNetEncoder(cfg.prior_channels)
        self.deform_head = ImplicitDeformation(cfg.prior_feature_channels, cfg.rgbd_channels, cfg.deform_mlp,
                                               cfg.implicit, cfg.deform_init_scale)

    def networks(self) -> dict[str, list[nn.Module]]:
        """The modules of the Pose Network and of the Shape Network."""
        pose = [self.psp, self.gcn, self.nocs_head] + ([self.nocs_embed] if self.nocs_embed is not None else [])
        return {"pose": pose + [self.pose_heads],
                "shape": [self.prior_encoder, self.deform_head]}

    def _check(self, rgb, points, choose, prior, K, box):
        cfg = self.config
        if rgb.dim() != 4 or rgb.shape[1] != 3:
            raise ValueError(f"rgb must have shape (B, 3, S, S), got {tuple(rgb.shape)}")
        B, _, H, W = rgb.shape
        if H % cfg.output_stride or W % cfg.output_stride:
            raise ValueError(f"rgb side must be a multiple of {cfg.output_stride}, got {(H, W)}")
        if points.dim() != 3 or points.shape[0] != B or points.shape[2] != 3:
            raise ValueError(f"points must have shape ({B}, N, 3), got {tuple(points.shape)}")
        N = points.shape[1]
        pool = cfg.gcn_pool_rate ** len(cfg.gcn_pool_after)
        if N % pool or N // pool <= cfg.gcn_neighbors:
            raise ValueError(f"N = {N} points: need a multiple of {pool} with more than "
                             f"{cfg.gcn_neighbors * pool} points")
        if choose.shape != (B, N):
            raise ValueError(f"choose must have shape ({B}, {N}), got {tuple(choose.shape)}")
        if choose.dtype not in (torch.int64, torch.int32):
            raise ValueError(f"choose must be an integer tensor, got {choose.dtype}")
        if prior.dim() == 2:
            prior = prior.unsqueeze(0)
        if prior.dim() != 3 or prior.shape[-1] != 3 or prior.shape[0] not in (1, B):
            raise ValueError(f"prior must have shape (M, 3) or ({B}, M, 3), got {tuple(prior.shape)}")
        K = torch.as_tensor(K, dtype=points.dtype, device=points.device)
        if K.shape == (3, 3):
            K = K.expand(B, 3, 3)
        if K.shape != (B, 3, 3):
            raise ValueError(f"K must have shape (3, 3) or ({B}, 3, 3), got {tuple(K.shape)}")
        box = torch.as_tensor(box, dtype=points.dtype, device=points.device)
        if box.shape != (B, 4):
            raise ValueError(f"box must have shape ({B}, 4), got {tuple(box.shape)}")
        return prior, K, box

    def forward(self, rgb: torch.Tensor, points: torch.Tensor, choose: torch.Tensor, prior: torch.Tensor,
                K: torch.Tensor, box: torch.Tensor) -> dict:
        """Run both networks.

        Args:
            rgb: ``(B, 3, S, S)`` RGB crop in ``[0, 1]`` (``S = config.image_size`` normally).
            points: ``(B, N, 3)`` observed points (masked depth back-projected with ``K``), camera
                frame, metres.
            choose: ``(B, N)`` long flat indices ``row * S + col`` of the points' pixels in the crop.
            prior: ``(M, 3)`` or ``(B, M, 3)`` category prior vertices, NOCS-normalised object frame
                (centred, unit box diagonal).
            K: ``(3, 3)`` or ``(B, 3, 3)`` pixel intrinsics of the original image.
            box: ``(B, 4)`` the detection box ``[x1, y1, x2, y2]`` (pixels of the original image)
                whose centre approximates the projected object centre (Eq. 3).

        Returns:
            A dict with the keys of :data:`OUTPUT_KEYS`.
        """
        prior, K, box = self._check(rgb, points, choose, prior, K, box)
        B, N, _ = points.shape
        M = prior.shape[1]
        z_ref = reference_depth(points)
        s_ref = reference_scale(points)
        centred = points - points.mean(dim=1, keepdim=True)

        f_x = gather_pixels(self.psp(rgb), choose)                      # (B, N, C_rgb)
        f_rgbd = self.gcn(centred, f_x)                                 # (B, N, C_rgbd)
        f_cate = self.prior_encoder(prior)                              # (1|B, M, C_prior)
        g_prior = max_pool(f_cate).expand(B, -1)                        # (B, C_prior)

        nocs = self.nocs_head(f_rgbd, g_prior, centred / s_ref[:, None, None])
        f_pose = f_rgbd
        if self.config.nocs_to_pose:
            n_in = nocs.detach() if self.config.nocs_detach else nocs
            if self.nocs_embed is not None:
                n_in = self.nocs_embed(n_in.transpose(1, 2)).transpose(1, 2)
            f_pose = torch.cat([f_rgbd, n_in], dim=-1)
        heads = self.pose_heads(f_pose)
        pose = assemble_pose(heads, box, K, z_ref, s_ref)

        prior_b = prior.expand(B, M, 3)
        deltas = self.deform_head(f_cate.expand(B, M, f_cate.shape[-1]), max_pool(f_rgbd), prior_b)
        shape = prior_b + deltas
        verts_cam = pose["scale"][:, None, None] * shape @ pose["R"].transpose(1, 2) + pose["T"][:, None, :]
        out = {"nocs": nocs, "z_ref": z_ref, "s_ref": s_ref, "deltas": deltas, "shape": shape,
               "verts_cam": verts_cam}
        out.update(heads)
        out.update(pose)
        return out

    def render(self, out: dict, faces: torch.Tensor, K: torch.Tensor, box: torch.Tensor,
               size: int | None = None, sigma: float | None = None, **kwargs) -> torch.Tensor:
        """Soft silhouette ``(B, size, size)`` of ``out["verts_cam"]`` in the crop ``box`` resized to
        ``size`` (default ``config.render_size``), with the prior's ``faces (F, 3)``. ``K`` and
        ``box`` as in :meth:`forward`; extra keyword arguments go to
        :func:`reponet.render.soft_silhouette`."""
        size = int(self.config.render_size if size is None else size)
        sigma = float(self.config.sigma if sigma is None else sigma)
        verts = out["verts_cam"]
        K = torch.as_tensor(K, dtype=verts.dtype, device=verts.device)
        if K.shape == (3, 3):
            K = K.expand(verts.shape[0], 3, 3)
        Kc = crop_intrinsics(K, torch.as_tensor(box, dtype=verts.dtype, device=verts.device), (size, size))
        return soft_silhouette(verts, faces, Kc, (size, size), sigma=sigma, **kwargs)
