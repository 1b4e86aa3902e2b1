"""Per-pixel selection of the photometric error: the refinements the field added after the paper.

Three masks and one reduction, each an option of :class:`~selfsup_geo.losses.PhotometricLoss` (docs/losses.md,
"Photometric refinements"); all off in the paper's configs.

- **Minimum reprojection** (Godard et al., "Digging Into Self-Supervised Monocular Depth Estimation", ICCV 2019):
  ``e(p) = min_s e_s(p)`` over the source views instead of their sum, so a pixel occluded or out of view in one
  source is explained by another.
- **Auto-masking** (same paper): keep a pixel only where warping explains it better than not warping,
  ``e_s(p) < |I(p) - I_s(p)|``; drops a static camera, objects moving with the camera and textureless sky.
- **Stereo occlusion**: a target pixel has no match in a rectified source view when a nearer pixel of its row lands
  at or beyond its position there (the ordering test of z-buffering along an epipolar line).

Shapes: errors and masks are (B, 1, H, W); source pixel coordinates (B, H, W, 2) as ``project_to_source`` gives.
"""

from __future__ import annotations

import torch

__all__ = ["automask", "min_reprojection", "stereo_occlusion"]


def stereo_occlusion(pixels: torch.Tensor, valid: torch.Tensor, baseline_x: torch.Tensor) -> torch.Tensor:
    """Target pixels whose surface point is hidden in a rectified source view (or faces away from it).

    For a source camera displaced along x, ``u_s(x) = x + f t_x / Z(x)`` along each row. With ``t_x < 0`` (the
    source to the right, as ``T_left_to_right``) nearer points move further left, so p is occluded iff some q to
    its right lands left of it: ``min_{q > p} u_s(q) < u_s(p)``. With ``t_x > 0`` the mirror image. A point that
    only touches (``u_s(q) = u_s(p)``) stays visible.

    Args:
        pixels: (B, H, W, 2) where each target pixel lands in the source, (u, v).
        valid: (B, 1, H, W) bool, in front of the source camera (points behind it occlude nothing).
        baseline_x: (B,) x translation of ``T_tgt_to_src``; its sign says which side the source camera is on.

    Returns:
        (B, 1, H, W) bool, true where occluded.
    """
    u = pixels[..., 0].detach()
    # Mirror the rows of a source on the left, so that occluders always lie to the right (larger x).
    mirrored = (baseline_x > 0).view(-1, 1, 1)
    u = torch.where(mirrored, -u.flip(-1), u)
    candidate = torch.where(torch.where(mirrored, valid[:, 0].flip(-1), valid[:, 0]), u, torch.inf)
    # min over q > p: a cumulative minimum from the right, shifted by one pixel (p itself excluded).
    from_right = candidate.flip(-1).cummin(-1).values.flip(-1)
    beyond = torch.cat([from_right[..., 1:], torch.full_like(from_right[..., :1], torch.inf)], dim=-1)
    occluded = beyond < u
    return torch.where(mirrored, occluded.flip(-1), occluded).unsqueeze(1)


def automask(reprojection: torch.Tensor, identity: torch.Tensor) -> torch.Tensor:
    """Where warping explains the target strictly better than the unwarped source: ``e_s(p) < e_id(p)``.

    Ties (a static frame pair, where both are equal) are masked out: such a pixel carries no depth information.

    Args:
        reprojection: (B, 1, H, W) error of the warped source.
        identity: (B, 1, H, W) error of the unwarped source.

    Returns:
        (B, 1, H, W) bool.
    """
    return reprojection.detach() < identity.detach()


def min_reprojection(errors: list[torch.Tensor], masks: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-pixel minimum of the errors over the sources where each is usable.

    Args:
        errors: per source (B, 1, H, W) error.
        masks: per source (B, 1, H, W) bool, where that source's error counts.

    Returns:
        error (B, 1, H, W), the minimum over the usable sources (0 where none is), and usable (B, 1, H, W) bool,
        where at least one is. The gradient flows into the chosen source only.
    """
    stacked = torch.stack([torch.where(m, e, torch.inf) for e, m in zip(errors, masks, strict=True)])
    best = stacked.min(0).values
    usable = torch.stack(masks).any(0)
    return torch.where(usable, best, torch.zeros_like(best)), usable
