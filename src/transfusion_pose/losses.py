"""Training losses: the weighted joint-heatmap MSE and the GPE / epipolar-field loss.

L = sum over views and joints of MSE(pred*w, gt*w)            (JointsMSE with target weight)
    (or, with online hard keypoint mining, the hardest k joints of each view, scaled by C/k)
  + lambda * MSE(cos(gpe_a, gpe_b), S'_sym)                     (L_pos, paper Eq. 4-5)
where cos is the [La, Lb] cosine matrix of the two views' L2-normalised GPE outputs and S'_sym
the symmetrised epipolar field of the two views' world-frame token rays (official lib/core/function.py training loss).
"""
import torch.nn.functional as F

from transfusion_pose.epipolar_field import epipolar_field


def joints_mse(pred, target, weight, ohkm_topk=0):
    """Sum over joints (and views) of MSE(pred*w, target*w), each mean-reduced over batch x pixels.

    pred, target: [B, C, h, w] or [B, V, C, h, w]; weight: [B, C] or [B, V, C].
    Views are summed like joints, i.e. the official per-view loss summed over both views.
    ohkm_topk k > 0: online hard keypoint mining (CPN's OHKM, the official JointsOHKMMSELoss):
    per sample and view only its k largest joint terms count, times C/k so that equal terms give
    the plain loss; the gradient goes to the joints the network gets worst (wrists, hidden ones).
    """
    if pred.shape != target.shape:
        raise ValueError(f"target: shape {tuple(target.shape)} differs from pred {tuple(pred.shape)}")
    if pred.dim() not in (4, 5) or tuple(weight.shape) != tuple(pred.shape[:-2]):
        raise ValueError(f"weight: expected shape {tuple(pred.shape[:-2])}, got {tuple(weight.shape)}")
    channels = pred.shape[-3]
    if not 0 <= ohkm_topk <= channels:
        raise ValueError(f"ohkm_topk: expected 0 (off) to {channels} joints, got {ohkm_topk}")
    # [B, (V,) C]: each (sample, view, joint) term mean-reduced over its pixels
    per_term = ((pred - target) * weight[..., None, None]).pow(2).mean(dim=(-2, -1))
    if ohkm_topk:
        hardest = per_term.topk(ohkm_topk, dim=-1).values
        return hardest.sum(dim=-1).mean(dim=0).sum() * (channels / ohkm_topk)
    return per_term.mean(dim=0).sum()


def symmetric_epipolar_target(rays_a, centre_a, rays_b, centre_b, gamma=10):
    """[..., La, Lb] GT field 0.5*(S'_ab + S'_ba^T) from WORLD-frame rays (frame invariant).

    rays_*: [..., L, 3] unit directions in the world frame; centre_*: [..., 3] camera centres.
    The official code adds ef_ba without transposing it (rows of ef_ba index view-b tokens),
    i.e. it averages two fields indexed differently; we transpose so both index (a-token, b-token).
    """
    ef_ab = epipolar_field(rays_a, centre_a, rays_b, centre_b, gamma)
    ef_ba = epipolar_field(rays_b, centre_b, rays_a, centre_a, gamma)
    return 0.5 * (ef_ab + ef_ba.transpose(-1, -2))


def gpe_cosine(gpe_a, gpe_b):
    """[B, La, Lb] cosine similarity between the GPE outputs [B, L, D] of two views."""
    return F.normalize(gpe_a, dim=-1) @ F.normalize(gpe_b, dim=-1).transpose(-1, -2)


def epipolar_field_loss(gpe_a, gpe_b, field):
    """L_pos: mean squared error between the GPE cosine matrix and the target field [B, La, Lb]."""
    cos = gpe_cosine(gpe_a, gpe_b)
    if cos.shape != field.shape:
        raise ValueError(f"field: expected shape {tuple(cos.shape)}, got {tuple(field.shape)}")
    return F.mse_loss(cos, field.to(cos.dtype))


def transfusion_loss(heatmaps, target, weight, gpe_out=None, field=None, gpe_weight=1.0,
                     ohkm_topk=0):
    """-> (total, heatmap_loss, gpe_loss) for a batch of view pairs.

    heatmaps/target [B,2,C,h,w], weight [B,2,C]; gpe_out [B,2,L,D] or None; field [B,L,L].
    The GPE term is skipped (0) when the model has no GPE. ohkm_topk: see joints_mse.
    """
    hm_loss = joints_mse(heatmaps, target, weight, ohkm_topk)
    if gpe_out is None or field is None or gpe_weight == 0:
        gpe_loss = heatmaps.new_zeros(())
    else:
        if gpe_out.dim() != 4 or gpe_out.shape[1] != 2:
            raise ValueError(f"gpe_out: expected [B, 2, L, D], got {tuple(gpe_out.shape)}")
        gpe_loss = epipolar_field_loss(gpe_out[:, 0], gpe_out[:, 1], field)
    return hm_loss + gpe_weight * gpe_loss, hm_loss, gpe_loss
