"""The photometric refinements (min reprojection, auto-masking, stereo occlusion) on scenes with exact answers.

The scene: a fronto-parallel wall at 5 m and, in front of it, a box face at 25/9.3 m covering pixel columns 20-29
of the reference view. f = 50 px and a 0.5 m baseline give disparities of exactly 5 px (wall) and 9.3 px (box). A
camera shifted to the right by 0.5 m sees the box 4.3 px further left than the wall, so the wall pixels just left
of the box, columns 16-19, are hidden from it (column 15 lands at u = 10, the box's edge is at 10.2); a camera
shifted to the left hides columns 30-33 the same way.
"""

from __future__ import annotations

import pytest
import torch

from selfsup_geo.geometry import project_to_source, stereo_transform
from selfsup_geo.losses import PhotometricLoss
from selfsup_geo.losses.reprojection import automask, min_reprojection, stereo_occlusion

H, W, F, CX, BASELINE = 3, 48, 50.0, 24.0, 0.5
Z_WALL, Z_BOX = 5.0, 25.0 / 9.3
BOX_X = ((19.5 - CX) * Z_BOX / F, (29.5 - CX) * Z_BOX / F)  # box extent in the reference camera's x, metres
HIDDEN_RIGHT_CAM = [16, 17, 18, 19]
HIDDEN_LEFT_CAM = [30, 31, 32, 33]


def _K(dtype=torch.float64) -> torch.Tensor:
    return torch.tensor([[[F, 0.0, CX], [0.0, F, 1.0], [0.0, 0.0, 1.0]]], dtype=dtype)


def _render(camera_x: float = 0.0, box_x: float = 0.0, dtype=torch.float64):
    """Image (1, 3, H, W) and depth (1, 1, H, W) seen by a camera at x = ``camera_x`` (reference frame), the box
    displaced by ``box_x``. The wall's grey is a ramp in its world x (so the
    bilinear warp reproduces it exactly and no shift leaves it unchanged), the box's a cosine of its own x."""
    u = torch.arange(W, dtype=dtype)
    x_box = camera_x + (u - CX) * Z_BOX / F
    on_box = (x_box >= BOX_X[0] + box_x) & (x_box <= BOX_X[1] + box_x)
    x_wall = camera_x + (u - CX) * Z_WALL / F
    grey = torch.where(on_box, 0.75 + 0.15 * torch.cos(3.0 * (x_box - box_x)), 0.35 + 0.05 * x_wall)
    depth = torch.where(on_box, torch.tensor(Z_BOX, dtype=dtype), torch.tensor(Z_WALL, dtype=dtype))
    image = torch.stack([grey, 0.9 * grey, 1.1 * grey - 0.05]).view(1, 3, 1, W).expand(1, 3, H, W)
    return image.contiguous(), depth.view(1, 1, 1, W).expand(1, 1, H, W).contiguous()


def _T_to_camera_at(x: float, dtype=torch.float64) -> torch.Tensor:
    """Reference-to-camera transform for a camera displaced by x along the reference x axis."""
    return stereo_transform(x, dtype=dtype)


def _columns(mask: torch.Tensor) -> list[int]:
    rows = mask[0, 0]
    assert (rows == rows[:1]).all(), "the scene is the same in every row, so must the mask be"
    return torch.nonzero(rows[0]).flatten().tolist()


@pytest.mark.parametrize("camera_x, hidden", [(BASELINE, HIDDEN_RIGHT_CAM), (-BASELINE, HIDDEN_LEFT_CAM)])
def test_stereo_occlusion_finds_exactly_the_hidden_wall_pixels(camera_x, hidden):
    _, depth = _render()
    T = _T_to_camera_at(camera_x)
    pixels, points, _ = project_to_source(depth, T, _K())
    occluded = stereo_occlusion(pixels, points[:, 2:3] > 0, T[:, 0, 3])
    assert _columns(occluded) == hidden


def test_stereo_occlusion_is_empty_for_a_plane_and_ignores_points_behind_the_camera():
    depth = torch.full((1, 1, H, W), Z_WALL, dtype=torch.float64)
    T = _T_to_camera_at(BASELINE)
    pixels, _, _ = project_to_source(depth, T, _K())
    assert not stereo_occlusion(pixels, torch.ones_like(depth, dtype=torch.bool), T[:, 0, 3]).any()
    # A nearer point that is behind the source camera must not hide anything.
    near = depth.clone()
    near[..., 30] = 1.0
    pixels, _, _ = project_to_source(near, T, _K())
    behind = torch.ones_like(depth, dtype=torch.bool)
    behind[..., 30] = False
    assert not stereo_occlusion(pixels, behind, T[:, 0, 3]).any()
    assert stereo_occlusion(pixels, torch.ones_like(behind), T[:, 0, 3]).any()


def test_occlusion_mask_drops_the_hidden_pixels_from_the_stereo_half():
    image, depth = _render()
    right, _ = _render(camera_x=BASELINE)
    inputs = {"image": image, "inv_depth": 1.0 / depth - 1e-4, "K": _K(), "image_stereo": right,
                  "T_stereo": _T_to_camera_at(BASELINE)}
    plain = PhotometricLoss(temporal=False).select(**inputs)
    masked = PhotometricLoss(temporal=False, occlusion_mask=True).select(**inputs)
    dropped = plain.masks[0] & ~masked.masks[0]
    assert _columns(dropped) == HIDDEN_RIGHT_CAM
    # Those pixels see the box in the right view: the largest errors of the pair.
    assert plain.errors[0][dropped].min() > 0.1
    assert PhotometricLoss(temporal=False, occlusion_mask=True)(**inputs).loss < \
        0.5 * PhotometricLoss(temporal=False)(**inputs).loss


def test_min_reprojection_explains_each_occluded_pixel_by_the_other_view():
    image, depth = _render()
    right, _ = _render(camera_x=BASELINE)
    left, _ = _render(camera_x=-BASELINE)  # "t-1" seen from the left: hides the other side of the box
    inputs = {"image": image, "inv_depth": 1.0 / depth - 1e-4, "K": _K(), "image_stereo": right,
                  "T_stereo": _T_to_camera_at(BASELINE), "image_prev": left, "T_t_to_prev": _T_to_camera_at(-BASELINE)}
    both = PhotometricLoss().select(**inputs)
    best = PhotometricLoss(min_reprojection=True).select(**inputs)
    assert len(best.errors) == 1
    for view, hidden in ((0, HIDDEN_RIGHT_CAM), (1, HIDDEN_LEFT_CAM)):
        assert both.errors[view][..., hidden].min() > 0.1  # the view that cannot see them
        assert best.errors[0][..., hidden].max() < 0.02  # explained by the one that can
    assert torch.equal(best.masks[0], both.masks[0] | both.masks[1])
    assert torch.equal(best.errors[0], torch.minimum(both.errors[0], both.errors[1]))


def test_min_reprojection_ignores_unusable_sources_and_routes_the_gradient_to_the_chosen_one():
    a = torch.tensor([1.0, 5.0, 2.0, 7.0]).view(1, 1, 1, 4).requires_grad_()
    b = torch.tensor([3.0, 4.0, 9.0, 8.0]).view(1, 1, 1, 4).requires_grad_()
    ma = torch.tensor([True, True, False, False]).view(1, 1, 1, 4)
    mb = torch.tensor([True, True, True, False]).view(1, 1, 1, 4)
    error, usable = min_reprojection([a, b], [ma, mb])
    assert error.flatten().tolist() == [1.0, 4.0, 9.0, 0.0]
    assert usable.flatten().tolist() == [True, True, True, False]
    error.sum().backward()
    assert a.grad.flatten().tolist() == [1.0, 0.0, 0.0, 0.0]
    assert b.grad.flatten().tolist() == [0.0, 1.0, 1.0, 0.0]


def test_automask_drops_a_static_frame_pair_entirely():
    image, depth = _render()
    inputs = {"image": image, "inv_depth": 1.0 / depth - 1e-4, "K": _K(), "image_prev": image.clone(),
                  "T_t_to_prev": torch.eye(4, dtype=torch.float64)[None]}
    assert PhotometricLoss(stereo=False).select(**inputs).masks[0].all()
    masked = PhotometricLoss(stereo=False, automask=True)
    assert not masked.select(**inputs).masks[0].any()
    assert masked(**inputs).loss == 0


def test_automask_drops_an_object_moving_with_the_camera_and_keeps_the_static_world():
    image, depth = _render()
    prev, _ = _render(camera_x=BASELINE, box_x=BASELINE)  # the camera moved, and the box with it
    inputs = {"image": image, "inv_depth": 1.0 / depth - 1e-4, "K": _K(), "image_prev": prev,
                  "T_t_to_prev": _T_to_camera_at(BASELINE)}
    sel = PhotometricLoss(stereo=False, automask=True).select(**inputs)
    box = list(range(20, 30))
    assert not sel.masks[0][..., box].any()  # warping the box with the ego motion is worse than not warping
    # The wall warps with the ego motion (u' = u - 5): kept wherever it lands in view (u >= 5) and not on the box
    # (which now covers t-1's columns 20-29, so wall columns 30-35 land on it or on its edge).
    wall = [*range(5, 20), *range(36, W)]
    assert sel.masks[0][..., wall].all()


def test_automask_of_the_temporal_view_only_leaves_the_stereo_half_whole():
    """The stereo pair is taken at one instant: a box moving with the camera is matched right by the stereo warp,
    and auto-masking the stereo view would drop nothing but pixels it learns from."""
    image, depth = _render()
    right, _ = _render(camera_x=BASELINE)
    prev, _ = _render(camera_x=BASELINE, box_x=BASELINE)  # the camera moved, and the box with it
    inputs = {"image": image, "inv_depth": 1.0 / depth - 1e-4, "K": _K(), "image_stereo": right,
              "T_stereo": _T_to_camera_at(BASELINE), "image_prev": prev, "T_t_to_prev": _T_to_camera_at(BASELINE)}
    plain = PhotometricLoss().select(**inputs)
    both = PhotometricLoss(automask=True).select(**inputs)
    temporal = PhotometricLoss(automask=True, automask_views=["temporal"]).select(**inputs)
    assert torch.equal(temporal.masks[0], plain.masks[0])  # stereo: only the in-view test
    assert torch.equal(temporal.masks[1], both.masks[1])  # temporal: auto-masked as with both views
    assert not temporal.masks[1][..., 20:30].any() and plain.masks[1][..., 20:30].all()
    assert not torch.equal(both.masks[0], plain.masks[0])  # the stereo view's auto-mask does drop pixels here
    with pytest.raises(ValueError, match="automask_views must name distinct views"):
        PhotometricLoss(automask=True, automask_views=["right"])
    with pytest.raises(ValueError, match="names no view this PhotometricLoss uses"):
        PhotometricLoss(temporal=False, automask=True, automask_views=["temporal"])


def test_automask_with_min_reprojection_compares_minimum_against_minimum():
    e = torch.tensor([0.2, 0.5, 0.3]).view(1, 1, 1, 3)
    identity = torch.tensor([0.3, 0.5, 0.1]).view(1, 1, 1, 3)
    assert automask(e, identity).flatten().tolist() == [True, False, False]
    image, depth = _render()
    right, _ = _render(camera_x=BASELINE)
    inputs = {"image": image, "inv_depth": 1.0 / depth - 1e-4, "K": _K(), "image_stereo": right,
                  "T_stereo": _T_to_camera_at(BASELINE), "image_prev": image.clone(),
                  "T_t_to_prev": torch.eye(4, dtype=torch.float64)[None]}
    # The unwarped t-1 image matches exactly, so no pixel beats the minimum identity error (0).
    assert not PhotometricLoss(min_reprojection=True, automask=True).select(**inputs).masks[0].any()


def test_refinements_are_off_by_default_and_occlusion_needs_stereo():
    term = PhotometricLoss()
    assert (term.min_reprojection, term.automask, term.occlusion_mask) == (False, False, False)
    with pytest.raises(ValueError, match="occlusion_mask"):
        PhotometricLoss(stereo=False, occlusion_mask=True)


@pytest.mark.parametrize("options", [{"min_reprojection": True}, {"automask": True}, {"occlusion_mask": True},
                                     {"automask": True, "automask_views": ["temporal"]},
                                     {"min_reprojection": True, "automask": True, "occlusion_mask": True}])
def test_refined_photometric_gradcheck_float64(options):
    image, depth = _render()
    right, _ = _render(camera_x=BASELINE)
    prev, _ = _render(camera_x=-0.2)
    inv = (1.0 / depth - 1e-4 + 0.003 * torch.rand_like(depth)).requires_grad_()
    term = PhotometricLoss(**options)
    fixed = {"image": image, "K": _K(), "image_stereo": right, "T_stereo": _T_to_camera_at(BASELINE), "image_prev": prev,
                 "T_t_to_prev": _T_to_camera_at(-0.2)}
    assert torch.autograd.gradcheck(lambda d: term(inv_depth=d, **fixed).loss, (inv,), eps=1e-7, atol=1e-5)
