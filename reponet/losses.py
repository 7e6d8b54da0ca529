"""RePoNet's learning objectives (paper: Sec. 3.2, Eqs. 3-9, and the supplementary regulariser).

Per-sample terms (each returns ``(B,)``):

* :func:`rotation_loss` -- the point-matching rotation loss ``L_R = avg_x ||R x - R* x||_2`` over
  the object's model points (Eq. 5), symmetry aware: for objects with a continuous symmetry about
  their y axis (bottle, bowl, can) ``R*`` is replaced by the member of ``{R* R_y(theta)}`` closest
  to ``R`` (:func:`closest_symmetric_rotation`, closed form), so the loss ignores the rotation
  about y exactly (the PoseCNN / GDR-Net strategy of a minimum over the symmetry group, taken in
  the continuum limit). An up/down flip is not forgiven.
* :func:`pose_loss` -- Eq. (4), ``L_pose = L_R + L_center + L_z + L_S`` with L1 on the image-plane
  centre (in box-normalised units, i.e. on the head's offset ``(d_x, d_y)``), on ``t_z`` (metres)
  and on the scale ``S`` (metres).
* :func:`nocs_loss` -- Eq. (6), smooth-L1 between predicted and ground-truth NOCS coordinates.
* :func:`chamfer_loss` -- Eq. (7), the symmetric Chamfer distance (squared distances) between the
  deformed prior and the ground-truth model, averaged over each point set.
* :func:`neg_iou_loss` -- the silhouette matching loss ``1 - IoU`` of the soft rendered mask and
  the observed mask.
* :func:`deformation_regulariser` -- ``L_reg = 1/N_v sum_i ||m_delta^i||`` (supplementary).

:func:`reponet_loss` combines them as Eq. (9) (the semi-supervised objective) with a per-sample
labelled indicator (the supervised terms averaged over the labelled samples, the silhouette and
regulariser over all of them, as the authors' release; ``normalise="batch"`` averages everything
over the batch); Eq. (8)'s fully supervised objective is the special case where every sample is
labelled.

Conventions: rotations object-to-camera ``(B, 3, 3)``; model points, NOCS and shapes in the
NOCS-normalised object frame (centred, unit box diagonal; NOCS coordinates are ``x / S + 0.5``);
translations and scales in metres; masks ``(B, H, W)`` in ``[0, 1]``.
"""
from __future__ import annotations

import math

import torch

from posebench.categories import Y_SYMMETRIC_CATEGORIES
from reponet.config import LossWeights
from reponet.pose_net import box_center_size, project_center

__all__ = [
    "SYMMETRIC_CATEGORIES",
    "CHAMFER_NOCS_CATEGORIES",
    "quaternion_loss",
    "symmetric_flags",
    "rotation_y",
    "closest_symmetric_rotation",
    "rotation_loss",
    "pose_targets",
    "pose_loss",
    "nocs_loss",
    "chamfer_loss",
    "neg_iou_loss",
    "deformation_regulariser",
    "reponet_loss",
    "WARMUP_MODES",
    "NORMALISATIONS",
]

#: Categories whose rotation loss ignores the rotation about the object's y axis (the
#: always-symmetric ones of :data:`posebench.categories.SYMMETRY`; mugs are not, their handle
#: visibility is not known here).
SYMMETRIC_CATEGORIES = Y_SYMMETRIC_CATEGORIES


def _safe_norm(x: torch.Tensor) -> torch.Tensor:
    """Euclidean norm over the last axis, exactly 0 with a zero (not NaN) gradient at 0."""
    sq = x.square().sum(-1)
    pos = sq > 0
    return torch.where(pos, torch.where(pos, sq, torch.ones_like(sq)).sqrt(), torch.zeros_like(sq))


def symmetric_flags(categories, device=None) -> torch.Tensor:
    """``(B,)`` bool: which category names (a sequence of str) are symmetric about y."""
    return torch.tensor([str(c) in SYMMETRIC_CATEGORIES for c in categories], dtype=torch.bool, device=device)


def rotation_y(theta: torch.Tensor) -> torch.Tensor:
    """Rotations about y ``(..., 3, 3)`` by angles ``theta (...)`` (radians)."""
    c, s = torch.cos(theta), torch.sin(theta)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).view(theta.shape + (3, 3))


def _orbit_objective(theta: torch.Tensor, a: torch.Tensor, b: torch.Tensor, floor: torch.Tensor):
    """``f(theta) = avg_x ||a_x - R_y(theta) b_x||`` and its first two derivatives.

    ``theta (B, C)`` candidate angles, ``a, b (B, P, 3)``, ``floor (B, 1, 1)`` -> three ``(B, C)``.
    """
    c, s = torch.cos(theta)[..., None], torch.sin(theta)[..., None]      # (B, C, 1)
    bx, by, bz = (v[:, None, :] for v in b.unbind(-1))                   # (B, 1, P)
    ax, ay, az = (v[:, None, :] for v in a.unbind(-1))
    qx, qz = c * bx + s * bz, -s * bx + c * bz                # R_y(theta) b
    rx, ry, rz = ax - qx, ay - by, az - qz
    r1x, r1z = -qz, qx                                        # dr/dtheta = -(dq/dtheta) = (-q_z, 0, q_x)
    r2x, r2z = qx, qz                                         # d2r/dtheta2 = (q_x, 0, q_z)
    n = torch.maximum((rx * rx + ry * ry + rz * rz).sqrt(), floor)
    rr1 = rx * r1x + rz * r1z
    f = n.mean(-1)
    g = (rr1 / n).mean(-1)
    h = ((r1x * r1x + r1z * r1z + rx * r2x + rz * r2z) / n - rr1 * rr1 / n**3).mean(-1)
    return f, g, h


def closest_symmetric_rotation(R: torch.Tensor, R_gt: torch.Tensor, points: torch.Tensor,
                               iters: int = 8) -> torch.Tensor:
    """The member ``R_gt R_y(theta*)`` of the ground truth's symmetry orbit closest to ``R`` in the
    sense of Eq. (5): ``theta*`` minimises ``f(theta) = avg_x ||R x - R_gt R_y(theta) x||``.

    Start: the minimiser of the *squared* distances, in closed form: with ``N = R_gt^T R C`` and
    ``C = sum_x x x^T`` the sum is ``const - 2 tr(R_y(theta)^T N)``, and
    ``tr(R_y^T N) = cos(theta)(N_00 + N_22) + sin(theta)(N_02 - N_20) + N_11``, so
    ``theta = atan2(N_02 - N_20, N_00 + N_22)``. ``f`` can have several local minima, so the best of
    that and a 10-degree grid of offsets is the start of ``iters`` safeguarded Newton steps on ``f``
    (analytic derivatives; of the steps ``2^-k``, ``k = 0..11``, and 0 the best is kept, so ``f`` never
    increases). Everything is equivariant, so the result ignores any rotation of ``R_gt`` about y
    exactly. ``theta*`` is detached (a choice of target, not a function to differentiate).

    Args:
        R: ``(B, 3, 3)`` predicted rotations.
        R_gt: ``(B, 3, 3)`` ground-truth rotations.
        points: ``(B, P, 3)`` or ``(P, 3)`` model points (object frame).
        iters: Newton steps.

    Returns:
        ``(B, 3, 3)``.
    """
    with torch.no_grad():
        pts = points if points.dim() == 3 else points.unsqueeze(0).expand(R.shape[0], -1, -1)
        # ||R x - R_gt R_y x|| = ||a - R_y x|| with a = R_gt^T R x
        a = pts @ (R_gt.transpose(1, 2) @ R).transpose(1, 2)
        C = pts.transpose(1, 2) @ pts
        Nm = R_gt.transpose(1, 2) @ R @ C
        theta = torch.atan2(Nm[:, 0, 2] - Nm[:, 2, 0], Nm[:, 0, 0] + Nm[:, 2, 2])
        floor = 1e-12 * pts.square().sum(-1).mean(-1).sqrt().clamp_min(1e-30)[:, None, None]
        # f may have several local minima: start from the best of the closed form and a 10-degree grid
        grid = torch.linspace(-math.pi, math.pi, 37, dtype=theta.dtype, device=theta.device)[:-1]
        cand = torch.cat([theta[:, None], theta[:, None] + grid], dim=1)
        theta = cand.gather(1, _orbit_objective(cand, a, pts, floor)[0].argmin(dim=1, keepdim=True))[:, 0]
        fracs = torch.tensor([0.5 ** k for k in range(12)] + [0.0], dtype=theta.dtype, device=theta.device)
        for _ in range(int(iters)):
            _, g, h = _orbit_objective(theta[:, None], a, pts, floor)
            g, h = g[:, 0], h[:, 0]
            step = torch.where(h > 0, -g / h.clamp_min(1e-30), -torch.sign(g) * 0.1).clamp(-0.5, 0.5)
            cand = theta[:, None] + step[:, None] * fracs                  # (B, 13); the last is theta
            fc = _orbit_objective(cand, a, pts, floor)[0]
            theta = cand.gather(1, fc.argmin(dim=1, keepdim=True))[:, 0]
    return R_gt @ rotation_y(theta.to(R_gt.dtype))


def rotation_loss(R: torch.Tensor, R_gt: torch.Tensor, points: torch.Tensor, symmetric=None) -> torch.Tensor:
    """Point-matching rotation loss ``avg_x ||R x - R* x||_2`` (Eq. 5), ``(B,)``.

    Args:
        R, R_gt: ``(B, 3, 3)``.
        points: ``(B, P, 3)`` or ``(P, 3)`` model points (NOCS-normalised object frame).
        symmetric: ``(B,)`` bool or None; where True, ``R*`` is the closest member of the y-orbit
            of ``R_gt`` (:func:`closest_symmetric_rotation`).
    """
    if symmetric is not None:
        symmetric = torch.as_tensor(symmetric, dtype=torch.bool, device=R.device)
        if bool(symmetric.any()):
            R_sym = closest_symmetric_rotation(R, R_gt, points)
            R_gt = torch.where(symmetric[:, None, None], R_sym, R_gt)
    pts = points if points.dim() == 3 else points.unsqueeze(0).expand(R.shape[0], -1, -1)
    diff = pts @ (R - R_gt).transpose(1, 2)                             # (B, P, 3) rows (R - R*) x
    return _safe_norm(diff).mean(-1)


def pose_targets(R: torch.Tensor, t: torch.Tensor, scale: torch.Tensor, K: torch.Tensor, box: torch.Tensor,
                 z_ref: torch.Tensor, s_ref: torch.Tensor) -> dict:
    """Ground-truth values of the heads' quantities (inverting Eq. 3 and the parameterisation of
    :mod:`reponet.pose_net`).

    Args:
        R: ``(B, 3, 3)``; t: ``(B, 3)`` metres; scale: ``(B,)`` the NOCS scale ``||size||``;
        K: ``(B, 3, 3)`` or ``(3, 3)``; box: ``(B, 4)``; z_ref, s_ref: ``(B,)`` from the model output.

    Returns:
        dict with ``R``, ``T``, ``scale``, ``center (B, 2)`` pixels, ``center_offset (B, 2)``,
        ``t_z (B,)``, ``depth_offset (B,)``, ``log_scale (B,)``.
    """
    o, t_z = project_center(t, K)
    c, wh = box_center_size(box.to(t.dtype))
    return {
        "R": R, "T": t, "scale": scale, "center": o, "t_z": t_z,
        "center_offset": (o - c) / wh,
        "depth_offset": (t_z - z_ref) / s_ref,
        "log_scale": torch.log(scale / s_ref),
    }


def pose_loss(out: dict, target: dict, points: torch.Tensor, symmetric=None) -> dict:
    """The disentangled pose loss (Eq. 4), per sample.

    Args:
        out: model output (uses ``R``, ``center_offset``, ``t_z``, ``scale``).
        target: :func:`pose_targets` of the ground truth (uses the same keys).
        points: ``(B, P, 3)`` / ``(P, 3)`` ground-truth model points, NOCS-normalised frame.
        symmetric: ``(B,)`` bool or None.

    Returns:
        dict of ``(B,)``: ``rot``, ``center`` (L1 over the two box-normalised coordinates), ``z``,
        ``scale`` and their sum ``pose``.
    """
    l_r = rotation_loss(out["R"], target["R"], points, symmetric)
    l_c = (out["center_offset"] - target["center_offset"]).abs().sum(-1)
    l_z = (out["t_z"] - target["t_z"]).abs()
    l_s = (out["scale"] - target["scale"]).abs()
    return {"rot": l_r, "center": l_c, "z": l_z, "scale": l_s, "pose": l_r + l_c + l_z + l_s}


def nocs_loss(pred: torch.Tensor, gt: torch.Tensor, beta: float = 0.1) -> torch.Tensor:
    """Smooth-L1 NOCS loss (Eq. 6): ``(B, N, 3)`` each -> ``(B,)``, the mean over points of the sum
    over the three coordinates of ``0.5 d^2 / beta`` if ``|d| < beta`` else ``|d| - 0.5 beta``."""
    d = (pred - gt).abs()
    per = torch.where(d < beta, 0.5 * d * d / beta, d - 0.5 * beta)
    return per.sum(-1).mean(-1)


def chamfer_loss(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric Chamfer distance (Eq. 7, with means instead of sums): ``a (B, M, 3)``, ``b (B, P, 3)``
    (or ``(P, 3)``) -> ``(B,)`` ``mean_x min_y ||x - y||^2 + mean_y min_x ||x - y||^2``."""
    if b.dim() == 2:
        b = b.unsqueeze(0).expand(a.shape[0], -1, -1)
    d = (a.square().sum(-1)[:, :, None] + b.square().sum(-1)[:, None, :]
         - 2.0 * a @ b.transpose(1, 2)).clamp_min(0.0)                 # (B, M, P)
    return d.min(dim=2).values.mean(-1) + d.min(dim=1).values.mean(-1)


def neg_iou_loss(pred: torch.Tensor, mask: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Negative IoU silhouette loss ``1 - sum(p m) / sum(p + m - p m)`` per sample.

    ``pred``, ``mask``: ``(B, H, W)`` in ``[0, 1]`` (soft render, observed mask) -> ``(B,)``.
    """
    if pred.shape != mask.shape:
        raise ValueError(f"silhouette {tuple(pred.shape)} and mask {tuple(mask.shape)} differ in shape")
    mask = mask.to(pred.dtype)
    inter = (pred * mask).flatten(1).sum(-1)
    union = (pred + mask - pred * mask).flatten(1).sum(-1)
    return 1.0 - inter / (union + eps)


def deformation_regulariser(deltas: torch.Tensor) -> torch.Tensor:
    """Mean per-vertex offset magnitude ``(B, M, 3) -> (B,)`` (supplementary ``L_reg``)."""
    return _safe_norm(deltas).mean(-1)


def quaternion_loss(q: torch.Tensor, R_gt: torch.Tensor) -> torch.Tensor:
    """The release's rotation term ``1 - |<q, q*>|`` ``(B,)`` (``q (B, 4)`` unit, ``q*`` the
    quaternion of ``R_gt (B, 3, 3)``; 0 for equal rotations, sign-invariant)."""
    from reponet.pose_net import matrix_to_quaternion

    q_gt = matrix_to_quaternion(R_gt.to(q.dtype))
    return 1.0 - (q * q_gt).sum(-1).abs()


#: Categories whose NOCS term gets the Chamfer distance (the release: symmetric ones and mug).
CHAMFER_NOCS_CATEGORIES = tuple(SYMMETRIC_CATEGORIES) + ("mug",)


#: What a warm-up step leaves out (:func:`reponet_loss`'s ``warmup``): ``"silhouette"`` (the
#: default of ``reponet train``: the pose heads train from the first step) or ``"silhouette+pose"``
#: (the release's ``deform_epoch``: no silhouette, pose nor quaternion term).
WARMUP_MODES = ("silhouette", "silhouette+pose")
#: How :func:`reponet_loss` averages: ``"labelled"`` (the release: supervised terms over the
#: labelled rows, silhouette and regulariser over all rows) or ``"batch"`` (everything over the
#: whole batch, the normalisation before the release's).
NORMALISATIONS = ("labelled", "batch")


def _warmup_mode(warmup) -> str | None:
    if warmup is None or warmup is False:
        return None
    if warmup is True:
        return "silhouette+pose"
    if warmup in WARMUP_MODES:
        return str(warmup)
    raise ValueError(f"warmup must be False, True or one of {WARMUP_MODES}, got {warmup!r}")


def reponet_loss(out: dict, target: dict, silhouette: torch.Tensor, mask: torch.Tensor, labelled,
                 symmetric=None, weights: LossWeights = LossWeights(), *, chamfer_nocs=None,
                 warmup=False, normalise: str = "labelled") -> tuple[torch.Tensor, dict]:
    """The semi-supervised objective (Eq. 9).

    With ``L_sup = l_pose L_pose + l_nocs L_nocs + l_recon L_recon`` (per labelled sample) and
    ``L_all = l_mask L_mask + l_reg L_reg`` (per sample), ``normalise="labelled"`` (default, the
    authors' release) gives ``L = mean_{b labelled} L_sup + mean_b L_all`` and
    ``normalise="batch"`` ``L = mean_b [1[b labelled] L_sup + L_all]`` (the supervised sum over
    the whole batch). Both are the same when every sample is labelled (Eq. 8), and exactly so
    (computed as the latter). The labelled terms are computed on the labelled samples only, so
    the targets of unlabelled samples may hold anything (zeros, NaN).

    Args:
        out: :meth:`reponet.model.RePoNet.forward` output.
        target: ground truth, rows of unlabelled samples ignored: ``R (B, 3, 3)``, ``t (B, 3)``,
            ``scale (B,)`` NOCS scale in metres, ``nocs (B, N, 3)``, ``model (B, P, 3)`` model points
            in the NOCS-normalised frame, ``K (B, 3, 3)`` or ``(3, 3)``, ``box (B, 4)``.
        silhouette: ``(B, H, W)`` rendered soft mask of ``out``.
        mask: ``(B, H, W)`` observed mask (all samples).
        labelled: ``(B,)`` bool indicator ``1[d in D_syn]``.
        symmetric: ``(B,)`` bool or None (see :func:`rotation_loss`).
        weights: the lambdas.
        chamfer_nocs: ``(B,)`` bool or None: samples whose NOCS term adds the Chamfer distance
            between predicted and GT NOCS points (with ``weights.nocs_chamfer``; the release does
            it for the symmetric categories and mug: :data:`CHAMFER_NOCS_CATEGORIES`).
        warmup: a warm-up step: ``False`` (none), ``"silhouette"`` (no silhouette term) or
            ``"silhouette+pose"`` / ``True`` (the release's first epochs: no silhouette and no
            pose nor quaternion terms). Every term is still computed and reported.
        normalise: ``"labelled"`` or ``"batch"`` (above).

    Returns:
        ``(total, parts)``: the scalar loss and a dict of detached batch means of every term
        (``rot``, ``center``, ``z``, ``scale``, ``pose``, ``nocs``, ``recon`` over the labelled
        samples, NaN when there is none; ``mask``, ``reg`` over all samples; ``total``; and
        ``objective``, the loss with every weight on, i.e. ``total`` without the warm-up, the
        quantity comparable across a warm-up boundary).
    """
    mode = _warmup_mode(warmup)
    if normalise not in NORMALISATIONS:
        raise ValueError(f"normalise must be one of {NORMALISATIONS}, got {normalise!r}")
    B = silhouette.shape[0]
    labelled = torch.as_tensor(labelled, dtype=torch.bool, device=silhouette.device).reshape(-1)
    if labelled.shape[0] != B:
        raise ValueError(f"labelled must have {B} entries, got {labelled.shape[0]}")
    l_mask = neg_iou_loss(silhouette, mask)
    l_reg = deformation_regulariser(out["deltas"])
    w_mask = 0.0 if mode else weights.mask
    pose_on = mode != "silhouette+pose"
    w_pose = weights.pose if pose_on else 0.0
    all_sum = (w_mask * l_mask + weights.reg * l_reg).sum()
    all_full = (weights.mask * l_mask + weights.reg * l_reg).detach().sum()
    lab_sum = torch.zeros((), dtype=all_sum.dtype, device=all_sum.device)
    lab_full = torch.zeros((), dtype=all_sum.dtype, device=all_sum.device)
    parts = {"mask": l_mask.mean().detach(), "reg": l_reg.mean().detach()}
    idx = torch.nonzero(labelled, as_tuple=False)[:, 0]
    n_lab = int(idx.numel())
    nan = torch.tensor(float("nan"), dtype=all_sum.dtype, device=all_sum.device)
    if n_lab:
        def sel(x):
            return x.index_select(0, idx)

        o = {k: sel(out[k]) for k in ("R", "center_offset", "t_z", "scale", "nocs", "shape", "z_ref", "s_ref")}
        K = torch.as_tensor(target["K"], dtype=o["R"].dtype, device=o["R"].device)
        K = K.expand(B, 3, 3) if K.shape == (3, 3) else K
        tgt = pose_targets(sel(target["R"]), sel(target["t"]), sel(target["scale"]), sel(K), sel(target["box"]),
                           o["z_ref"], o["s_ref"])
        model = target["model"]
        model = sel(model) if model.dim() == 3 else model
        sym = None if symmetric is None else sel(torch.as_tensor(symmetric, dtype=torch.bool, device=idx.device))
        lp = pose_loss(o, tgt, model, sym)
        l_nocs = nocs_loss(o["nocs"], sel(target["nocs"]), weights.nocs_beta)
        if weights.nocs_chamfer and chamfer_nocs is not None:
            flag = sel(torch.as_tensor(chamfer_nocs, dtype=torch.bool, device=idx.device)).to(l_nocs.dtype)
            if bool(flag.any()):
                l_nocs = l_nocs + flag * chamfer_loss(o["nocs"], sel(target["nocs"]).to(l_nocs.dtype))
        l_recon = chamfer_loss(o["shape"], model)
        base = weights.nocs * l_nocs + weights.recon * l_recon
        lab_total = w_pose * lp["pose"] + base
        full = weights.pose * lp["pose"].detach() + base.detach()
        if weights.quat:
            l_quat = quaternion_loss(sel(out["quat"]), sel(target["R"]))
            if pose_on:
                lab_total = lab_total + weights.quat * l_quat
            full = full + weights.quat * l_quat.detach()
            parts["quat"] = l_quat.mean().detach()
        lab_sum = lab_total.sum()
        lab_full = full.sum()
        parts.update({k: v.mean().detach() for k, v in lp.items()})
        parts["nocs"] = l_nocs.mean().detach()
        parts["recon"] = l_recon.mean().detach()
    else:
        parts.update({k: nan for k in ("rot", "center", "z", "scale", "pose", "nocs", "recon")})
    if normalise == "batch" or n_lab == B:
        total = (all_sum + lab_sum) / B
        objective = (all_full + lab_full) / B
    else:
        total = all_sum / B + (lab_sum / n_lab if n_lab else 0.0)
        objective = all_full / B + (lab_full / n_lab if n_lab else 0.0)
    parts["total"] = total.detach()
    parts["objective"] = torch.as_tensor(objective, dtype=total.dtype, device=total.device).detach()
    return total, parts
