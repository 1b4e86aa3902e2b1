"""A direct, unfused reference implementation of the paper's six loss terms, for benchmarks only.

Each term is written from the paper's equations on its own, in plain torch: it back-projects, normalises with
``F.normalize``, builds sampling grids and image gradients itself, sharing nothing with the other terms or with
the toolkit. ``bench_loss.py`` checks that it gives the toolkit's values (so the two compute the same thing)
and times both. Conventions as in docs/losses.md: depth = 1/(inv_depth + 1e-4), normals face the camera,
T_t_to_prev maps frame-t points into frame t-1, photometric error in Depth-VO-Feat's units (x1.02, summed over the colour channels), paper weights.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

EPS = 1e-4
WEIGHTS = {"photometric": 1.0, "depth_normal": 13.0, "normal_direction": 1.0, "normal_smoothness": 0.7,
           "depth_temporal": 1.0, "normal_temporal": 0.01}


def _rays(K, H, W):
    v, u = torch.meshgrid(torch.arange(H, dtype=K.dtype), torch.arange(W, dtype=K.dtype), indexing="ij")
    pix = torch.stack([u, v, torch.ones_like(u)]).reshape(3, -1)
    return (torch.linalg.inv(K) @ pix).reshape(-1, 3, H, W)


def _points(depth, K):
    return depth * _rays(K, *depth.shape[-2:])


def _to_pixels(points, T, K):
    B, _, H, W = points.shape
    p = T[:, :3, :3] @ points.reshape(B, 3, -1) + T[:, :3, 3:]
    z = p[:, 2:3]
    front = z > 1e-3
    p = torch.where(front, p, torch.tensor([0.0, 0.0, 1.0]).view(1, 3, 1))
    uv = (K @ (p / p[:, 2:3]))[:, :2]
    u, v = uv[:, 0], uv[:, 1]
    inside = (u >= -1e-3) & (u <= W - 1 + 1e-3) & (v >= -1e-3) & (v <= H - 1 + 1e-3)
    valid = (front[:, 0] & inside).reshape(B, 1, H, W)
    grid = torch.stack([u / (W - 1) * 2 - 1, v / (H - 1) * 2 - 1], -1).reshape(B, H, W, 2)
    return grid, valid


def _masked_mean(x, m):
    m = m.to(x.dtype)
    return (x * m).sum() / m.sum().clamp(min=1.0)


def _mean_cross_product_normals(depth, K):
    X = F.pad(_points(depth, K), (1, 1, 1, 1), mode="replicate")
    c = X[:, :, 1:-1, 1:-1]
    r, d, l, u = X[:, :, 1:-1, 2:] - c, X[:, :, 2:, 1:-1] - c, X[:, :, 1:-1, :-2] - c, X[:, :, :-2, 1:-1] - c
    n = sum(F.normalize(torch.linalg.cross(a, b, dim=1), dim=1, eps=1e-8) for a, b in ((r, d), (d, l), (l, u), (u, r)))
    n = F.normalize(n, dim=1, eps=1e-8)
    return torch.where((n * c).sum(1, keepdim=True) > 0, -n, n)


def photometric(b):
    depth = 1.0 / (b["inv_depth"] + EPS)
    total = 0
    for src, T in ((b["image_stereo"], b["T_stereo"]), (b["image_prev"], b["T_t_to_prev"])):
        grid, valid = _to_pixels(_points(depth, b["K"]), T, b["K"])
        warped = F.grid_sample(src, grid, align_corners=True)
        total = total + _masked_mean(1.02 * (b["image"] - warped).abs().sum(1, keepdim=True), valid)
    return total


def _sobel_weight(image):
    kx = torch.tensor([[-1.0, 0, 1], [-2, 0, 2], [-1, 0, 1]]) / 8
    k = torch.stack([kx, kx.T]).unsqueeze(1).repeat(3, 1, 1, 1)
    g = F.conv2d(F.pad(image, (1, 1, 1, 1), mode="replicate"), k, groups=3)
    mag = g.reshape(g.shape[0], 3, 2, *g.shape[-2:]).pow(2).sum(2).sqrt().mean(1, keepdim=True)
    return torch.exp(-mag)


def depth_normal(b):
    inv, n, K = b["inv_depth"] + EPS, b["normals"], b["K"]
    rays = _rays(K, *inv.shape[-2:])
    G = _sobel_weight(b["image"])
    c_pp = (n * rays).sum(1, keepdim=True)
    right = (inv[..., :-1] * (n[..., :-1] * rays[..., 1:]).sum(1, keepdim=True) - inv[..., 1:] * c_pp[..., :-1]).abs()
    below = (inv[..., :-1, :] * (n[..., :-1, :] * rays[..., 1:, :]).sum(1, keepdim=True)
             - inv[..., 1:, :] * c_pp[..., :-1, :]).abs()
    return (G[..., :-1] * right).mean() + (G[..., :-1, :] * below).mean()


def normal_direction(b):
    target = _mean_cross_product_normals(1.0 / (b["inv_depth"] + EPS), b["K"])
    return 0.5 * (b["normals"] - target).pow(2).sum(1).mean()


def normal_smoothness(b):
    n, img = b["normals"], b["image"]
    wx = torch.exp(-(img[..., 1:] - img[..., :-1]).abs().mean(1, keepdim=True))
    wy = torch.exp(-(img[..., 1:, :] - img[..., :-1, :]).abs().mean(1, keepdim=True))
    return ((n[..., 1:] - n[..., :-1]).abs().sum(1, keepdim=True) * wx).mean() + \
        ((n[..., 1:, :] - n[..., :-1, :]).abs().sum(1, keepdim=True) * wy).mean()


def _inverse(T):
    R, t = T[:, :3, :3], T[:, :3, 3:]
    out = torch.eye(4, dtype=T.dtype).repeat(T.shape[0], 1, 1)
    out[:, :3, :3], out[:, :3, 3:] = R.transpose(1, 2), -R.transpose(1, 2) @ t
    return out


def depth_temporal(b):
    K, T = b["K"], b["T_t_to_prev"]
    B, _, H, W = b["inv_depth"].shape
    prev_points = _points(1.0 / (b["inv_depth_prev"] + EPS), K).reshape(B, 3, -1)
    Ti = _inverse(T)
    z = (Ti[:, 2:3, :3] @ prev_points + Ti[:, 2:3, 3:]).reshape(B, 1, H, W)
    ahead = z > 1e-3
    inv_prev = torch.where(ahead, 1.0 / torch.where(ahead, z, torch.ones_like(z)), torch.zeros_like(z))
    grid, valid = _to_pixels(_points(1.0 / (b["inv_depth"] + EPS), K), T, K)
    warped = F.grid_sample(inv_prev, grid, align_corners=True)
    support = F.grid_sample(ahead.to(z.dtype), grid, align_corners=True)
    valid = valid & (support >= 1 - 1e-6)
    return _masked_mean((b["inv_depth"] + EPS - warped).abs(), valid)


def normal_temporal(b):
    K, T = b["K"], b["T_t_to_prev"]
    B, _, H, W = b["normals"].shape
    n_prev = (T[:, :3, :3].transpose(1, 2) @ b["normals_prev"].reshape(B, 3, -1)).reshape(B, 3, H, W)
    grid, valid = _to_pixels(_points(1.0 / (b["inv_depth"] + EPS), K), T, K)
    return _masked_mean((b["normals"] - F.grid_sample(n_prev, grid, align_corners=True)).abs().sum(1, keepdim=True),
                        valid)


TERMS = {"photometric": photometric, "depth_normal": depth_normal, "normal_direction": normal_direction,
         "normal_smoothness": normal_smoothness, "depth_temporal": depth_temporal, "normal_temporal": normal_temporal}


def full_loss(inputs) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The paper's total loss on one scale: (weighted sum, unweighted terms)."""
    raw = {name: fn(inputs) for name, fn in TERMS.items()}
    return sum(WEIGHTS[k] * v for k, v in raw.items()), raw
