"""The paper's uncertainty-aware multi-scale loss (Eq. 1) and the end-point error.

Per level l, per flow component c in {x, y}, averaged over the pixels with known flow:

    |P_l,c - R_l(Q)_c| / sigma_l,c + softplus(U_l,c),   sigma = softplus(U) + 1e-3

summed over the five levels. The paper writes softplus(U + eps) in the denominator; softplus(U)
+ eps is the same up to eps and cannot reach zero. For a fixed error e the term is minimised at
sigma = sqrt(|e|), so sigma^2 estimates the expected absolute error in pixels of that level.

R_l(Q), the ground truth at level l, is the mean of the known flow vectors in each f x f block
(f = 16, 8, 4, 2, 1) divided by f; a block counts as known when at least half its pixels are.
Unknown flow (Middlebury convention: a component over 1e9 in magnitude, or not finite) is masked.
Optional per-pixel weights make it a weighted mean (train.py's --moving-weight: pixels on
objects that move on their own count more).

`moving_sigma_loss` (train.py's --moving-sigma-px) is a hinge on the finest level's sigma at the
pixels of objects that move on their own: the mean of max(0, log(target) - log(sigma)) over them,
so that a thrown object is more uncertain than the scene's static pixels, whose sigma the
likelihood term keeps near the square root of their error.
"""

import math

import torch
import torch.nn.functional as F

from model import SIGMA_EPS

UNKNOWN_FLOW = 1e9


def valid_mask(flow):
    """flow: N x 2 x H x W -> N x 1 x H x W float mask of pixels with known flow."""
    ok = torch.isfinite(flow).all(dim=1, keepdim=True) & (flow.abs() < UNKNOWN_FLOW).all(dim=1, keepdim=True)
    return ok.float()


def downsample_gt(flow, mask, factor):
    """Flow (in full-resolution pixels) and mask at 1/factor resolution, flow in that level's pixels."""
    if factor == 1:
        return flow, mask
    clean = torch.where(mask > 0, flow, torch.zeros_like(flow))
    num = F.avg_pool2d(clean * mask, factor)
    den = F.avg_pool2d(mask, factor)
    q = num / den.clamp(min=1e-6) / factor
    return q, (den >= 0.5).float()


def level_loss(pred, q, m, w=None):
    err = (pred[:, :2] - q).abs()
    u = pred[:, 2:]
    sigma = F.softplus(u) + SIGMA_EPS
    term = err / sigma + F.softplus(u)
    if w is not None:
        m = m * w
    term = torch.where(m > 0, term * m, torch.zeros_like(term))
    return term.sum() / (2.0 * m.sum()).clamp(min=1.0)


def multiscale_loss(preds, flow, weight=None):
    """preds: list of N x 4 x h x w, coarsest first; flow: N x 2 x H x W ground truth;
    weight: None, or N x 1 x H x W per-pixel weights (each level's is the mean over its
    blocks), so the loss is a weighted mean over known pixels. Returns (total loss, list of
    per-level losses as floats)."""
    mask = valid_mask(flow)
    full_h = flow.shape[-2]
    total = 0.0
    per_level = []
    for p in preds:
        factor = full_h // p.shape[-2]
        q, m = downsample_gt(flow, mask, factor)
        w = None if weight is None else (weight if factor == 1 else F.avg_pool2d(weight, factor))
        ll = level_loss(p, q, m, w)
        total = total + ll
        per_level.append(float(ll.detach()))
    return total, per_level


def moving_sigma_loss(pred, moving, flow, target_px):
    """pred: N x 4 x H x W (the finest level); moving: N x 1 x H x W, 1 on pixels of objects that
    move on their own; flow: the ground truth (pixels with unknown flow are left out). Mean over
    those pixels and both components of max(0, log(target_px) - log(sigma)); 0 where none."""
    sigma = F.softplus(pred[:, 2:]) + SIGMA_EPS
    m = moving * valid_mask(flow)
    short = F.relu(math.log(target_px) - torch.log(sigma))
    return torch.where(m > 0, short * m, torch.zeros_like(short)).sum() / (2.0 * m.sum()).clamp(min=1.0)


def epe_sums(pred_flow, flow):
    """Sum of end-point errors over known pixels and the number of known pixels."""
    mask = valid_mask(flow)[:, 0] > 0
    clean = torch.where(mask.unsqueeze(1), flow, torch.zeros_like(flow))
    e = torch.linalg.vector_norm(pred_flow - clean, dim=1)
    return float(e[mask].sum()), int(mask.sum())


def motion_loss(logit, moving, pos_weight):
    """The motion head's loss (train.py --motion): binary cross-entropy of `logit` (N x 1 x H x
    W) against `moving` (N x 1 x H x W, 1 on pixels of objects that move on their own), the
    moving pixels weighted `pos_weight` times (they are few), averaged over all pixels."""
    pw = torch.tensor(float(pos_weight), device=logit.device)
    return F.binary_cross_entropy_with_logits(logit, moving, pos_weight=pw)


@torch.no_grad()
def motion_counts(logit, moving, threshold=0.0):
    """Pixel counts (true positives, false positives, false negatives) of `logit` > `threshold`
    against `moving` (both N x 1 x H x W)."""
    pred = logit > threshold
    truth = moving > 0.5
    return int((pred & truth).sum()), int((pred & ~truth).sum()), int((~pred & truth).sum())
