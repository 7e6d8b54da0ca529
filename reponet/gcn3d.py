"""3D graph convolution network (3D-GCN, Lin et al., CVPR 2020) with RGB fusion.

Paper: Sec. 3.1 "Pose Network" and the supplementary "Architecture Details": the per-point RGB
feature is concatenated to a geometry feature and fed to a 3D-GCN; five GCN layers, and the output
of every layer is concatenated into the 1792-dim point feature ``f_rgbd``.

3D-GCN, as implemented here (written from the 3D-GCN paper):

* The graph: each point's ``k`` nearest neighbours (itself excluded), recomputed at every level.
* Deformable kernels: a kernel has ``S`` learnable *support directions* ``k_s``. The response of a
  neighbour ``p_m`` of ``p_n`` to support ``s`` is ``relu(cos(p_m - p_n, k_s))``: only directions
  matter, so the network is invariant to translations and uniform scalings of the point cloud.
* Surface convolution (first layer, geometry only): for each of ``C`` kernels,
  ``f_c(p_n) = sum_s max_m relu(cos(p_m - p_n, k_{c,s}))``.
* Graph convolution (feature layers): with a centre weight ``w_0`` and support weights ``w_s``,
  ``f(p_n) = w_0 f(p_n) + b_0 + sum_s max_m relu(cos(p_m - p_n, k_s)) (w_s f(p_m) + b_s)``
  (separately for every output channel).
* Pooling: max of the features over each point and its neighbours, then sub-sampling by the
  pooling rate; pooled features are brought back to all points through each point's nearest
  surviving point.

RGB fusion (RePoNet's modification): the first graph convolution takes the surface feature
concatenated with the gathered RGB feature of each point. Layer order (as FS-Net / GPV-Pose):
surface conv, graph conv 1, pool, graph conv 2, graph conv 3, pool, graph conv 4. The paper
preset's channels (128, 128, 256, 256, 1024) give 1792.

Sub-sampling is deterministic (every ``rate``-th point); 3D-GCN draws a random subset. The input
points are already a random sample of the depth pixels, so the two are alike in distribution, and
the deterministic choice keeps inference reproducible and exportable.

Shapes: points ``(B, N, 3)``, features ``(B, N, C)``, neighbour indices ``(B, N, k)`` long.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["knn", "neighbor_directions", "gather_neighbors", "SurfaceConv", "GraphConv",
           "GraphPool", "GCN3D"]


def knn(points: torch.Tensor, k: int) -> torch.Tensor:
    """Indices ``(B, N, k)`` of each point's ``k`` nearest neighbours, itself excluded, nearest
    first. ``points (B, N, 3)``, ``k < N``."""
    B, N, _ = points.shape
    if not (0 < k < N):
        raise ValueError(f"knn needs 0 < k < N, got k={k}, N={N}")
    d = torch.cdist(points, points)
    ar = torch.arange(N, device=points.device)
    eye = ar[:, None] == ar[None, :]          # (not torch.eye(bool): onnxruntime lacks it)
    d = d.masked_fill(eye, float("inf"))
    return d.topk(k, dim=-1, largest=False).indices


def gather_neighbors(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """``x (B, N, C)``, ``idx (B, M, k)`` -> ``(B, M, k, C)`` with ``out[b, m, j] = x[b, idx[b, m, j]]``."""
    B, M, k = idx.shape
    C = x.shape[-1]
    flat = idx.reshape(B, M * k, 1).expand(B, M * k, C)
    return x.gather(1, flat).view(B, M, k, C)


def neighbor_directions(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Unit vectors ``(B, N, k, 3)`` from each point to its neighbours (zero for coincident points)."""
    rel = gather_neighbors(points, idx) - points.unsqueeze(2)
    return F.normalize(rel, dim=-1, eps=1e-12)


class SurfaceConv(nn.Module):
    """3D-GCN surface convolution (geometry only): ``(B, N, 3) -> (B, N, kernels)``."""

    def __init__(self, kernels: int, support: int):
        super().__init__()
        self.kernels, self.support = int(kernels), int(support)
        self.directions = nn.Parameter(torch.empty(3, self.support * self.kernels))
        nn.init.uniform_(self.directions, -1.0, 1.0)

    def forward(self, idx: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        B, N, _ = idx.shape
        dirs = neighbor_directions(points, idx)                         # (B, N, k, 3)
        # max_m relu(x_m) = relu(max_m x_m): take the max first, on the larger tensor only
        theta = F.relu((dirs @ F.normalize(self.directions, dim=0)).max(dim=2).values)   # (B, N, S*K)
        return theta.view(B, N, self.support, self.kernels).sum(dim=2)


class GraphConv(nn.Module):
    """3D-GCN graph convolution: ``(B, N, c_in) -> (B, N, c_out)`` (see the module docstring)."""

    def __init__(self, c_in: int, c_out: int, support: int):
        super().__init__()
        self.c_in, self.c_out, self.support = int(c_in), int(c_out), int(support)
        self.weights = nn.Parameter(torch.empty(self.c_in, (self.support + 1) * self.c_out))
        self.bias = nn.Parameter(torch.empty((self.support + 1) * self.c_out))
        self.directions = nn.Parameter(torch.empty(3, self.support * self.c_out))
        bound = 1.0 / math.sqrt(self.c_out * (self.support + 1))
        nn.init.uniform_(self.weights, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)
        nn.init.uniform_(self.directions, -1.0, 1.0)

    def forward(self, idx: torch.Tensor, points: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        B, N, _ = idx.shape
        out = feat @ self.weights + self.bias                           # (B, N, (S+1)*C)
        center = out[..., : self.c_out]
        support = out[..., self.c_out:].contiguous()                    # (B, N, S*C)
        dirs = neighbor_directions(points, idx)                         # (B, N, k, 3)
        theta = F.relu(dirs @ F.normalize(self.directions, dim=0))      # (B, N, k, S*C)
        act = (theta * gather_neighbors(support, idx)).max(dim=2).values
        return center + act.view(B, N, self.support, self.c_out).sum(dim=2)


class GraphPool(nn.Module):
    """Max over each point and its ``k`` neighbours, then keep every ``rate``-th point.

    ``points (B, N, 3), feat (B, N, C) -> (B, N // rate, 3), (B, N // rate, C)``.
    """

    def __init__(self, rate: int, neighbors: int):
        super().__init__()
        self.rate, self.neighbors = int(rate), int(neighbors)

    def forward(self, points: torch.Tensor, feat: torch.Tensor, idx: torch.Tensor | None = None):
        if idx is None:
            idx = knn(points, self.neighbors)
        pooled = torch.maximum(feat, gather_neighbors(feat, idx).max(dim=2).values)
        keep = torch.arange(0, points.shape[1] - self.rate + 1, self.rate, device=points.device)
        return points[:, keep], pooled[:, keep]


def nearest_index(target: torch.Tensor, source: torch.Tensor) -> torch.Tensor:
    """For each target point ``(B, N, 3)``, the index ``(B, N)`` of its nearest source point ``(B, M, 3)``."""
    return torch.cdist(target, source).argmin(dim=-1)


class GCN3D(nn.Module):
    """The 3D-GCN point encoder with RGB fusion.

    Args:
        rgb_channels: channels of the per-point RGB feature fused before graph conv 1.
        channels: the five layers' output channels (surface conv, graph convs 1-4).
        support: support directions per kernel.
        neighbors: kNN size.
        pool_rate: sub-sampling rate of each pooling layer.
        pool_after: pool after these layers (1-3; default after graph convs 1 and 3).

    Shapes: ``points (B, N, 3)``, ``rgb (B, N, rgb_channels)`` -> ``(B, N, sum(channels))``.
    """

    def __init__(self, rgb_channels=32, channels=(128, 128, 256, 256, 1024), support=7, neighbors=10,
                 pool_rate=4, pool_after=(1, 3)):
        super().__init__()
        if len(channels) != 5:
            raise ValueError(f"GCN3D has 5 layers, got channels={channels}")
        self.neighbors = int(neighbors)
        self.pool_after = tuple(int(i) for i in pool_after)
        self.out_channels = int(sum(channels))
        self.surface = SurfaceConv(channels[0], support)
        self.bn0 = nn.BatchNorm1d(channels[0])
        convs, bns = [], []
        c_in = channels[0] + int(rgb_channels)
        for c in channels[1:]:
            convs.append(GraphConv(c_in, c, support))
            bns.append(nn.BatchNorm1d(c))
            c_in = c
        self.convs = nn.ModuleList(convs)
        self.bns = nn.ModuleList(bns)
        self.pool = GraphPool(pool_rate, neighbors)

    @staticmethod
    def _bn_relu(bn: nn.BatchNorm1d, x: torch.Tensor) -> torch.Tensor:
        return F.relu(bn(x.transpose(1, 2)).transpose(1, 2))

    def forward(self, points: torch.Tensor, rgb: torch.Tensor) -> torch.Tensor:
        idx = knn(points, self.neighbors)
        f0 = self._bn_relu(self.bn0, self.surface(idx, points))
        outs = [f0]
        feat = torch.cat([f0, rgb], dim=-1)
        pts, near = points, None      # near: (B, N) index of each input point's nearest in pts
        for i, (conv, bn) in enumerate(zip(self.convs, self.bns), start=1):
            feat = self._bn_relu(bn, conv(idx, pts, feat))
            if near is None:
                outs.append(feat)
            else:  # bring this layer's output back to all N points
                outs.append(feat.gather(1, near.unsqueeze(-1).expand(-1, -1, feat.shape[-1])))
            if i in self.pool_after:
                pts, feat = self.pool(pts, feat, idx)
                idx = knn(pts, self.neighbors)
                near = nearest_index(points, pts)
        return torch.cat(outs, dim=-1)
